"""Running a script of tests/ in a subprocess with forced CPU devices.

The number of CPU devices is fixed when JAX starts
(XLA_FLAGS=--xla_force_host_platform_device_count), so the checks that need several run in a
child process; each such script prints one JSON object as its last line.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).parent


def run_with_cpu_devices(script: str, devices: int, *args: str, timeout: float = 1500) -> dict:
    """The JSON object `tests/<script>` prints last, run with `devices` CPU devices."""
    # the repo root on the path too, so the subprocess imports this checkout (installed or not)
    path = os.pathsep.join(p for p in (str(HERE.parent), os.environ.get("PYTHONPATH", "")) if p)
    # the suite's own flags (tests/conftest.py: the compile level) stay; any device count is replaced
    kept = [f for f in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in f]
    flags = " ".join([*kept, f"--xla_force_host_platform_device_count={devices}"])
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu", PYTHONPATH=path)
    proc = subprocess.run(
        [sys.executable, str(HERE / script), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=HERE.parent,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])
