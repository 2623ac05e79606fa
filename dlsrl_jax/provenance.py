"""Which software and host made a result: what decides its numbers bit for bit.

A result is bitwise reproducible only on the same package versions and host.
MJX's contact dynamics in particular carry a rounding difference into a grasp
that holds or slips a few steps later: on one host, Lift's base-policy rows on
the same 300 seeded episodes read 69 / 69 / 71 % under mujoco 4.0.1 /
mujoco-mjx 3.17.0 and 69 / 73 / 68 % under 4.1.0 / 4.1.0, and the same code
and mujoco 4.0.1 had given 72 / 77 / 71 % on another host
(docs/RESULTS.md, "Which software made which run"; XLA:CPU compiles for the
host's instruction set). So every run folder records the versions, the CPU and
the device kind beside its config, and a resumed run says when they changed.
"""

from __future__ import annotations

import pathlib
import platform
from importlib import metadata

import jax

# the distributions whose versions change what a run computes (physics, compiler, networks, optimiser)
PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "numpy", "dlsrl-jax")
NOT_INSTALLED = "not installed"
# the instruction-set extensions that change how XLA:CPU vectorises (and so rounds) a program
CPU_FEATURES = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "amx_tile")


def package_versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """{distribution: version} as Python's import machinery finds them now (PYTHONPATH first)."""
    out = {}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = NOT_INSTALLED
    return out


def version_changes(before: dict[str, str], now: dict[str, str]) -> list[str]:
    """'name a -> b' for every entry (package, cpu, ...) that differs between two records."""
    return [
        f"{name} {before.get(name, NOT_INSTALLED)} -> {now.get(name, NOT_INSTALLED)}"
        for name in sorted(set(before) | set(now))
        if before.get(name, NOT_INSTALLED) != now.get(name, NOT_INSTALLED)
    ]


def host_cpu(cpuinfo: str | None = None) -> dict[str, str]:
    """{'cpu': model name, 'cpu_features': the CPU_FEATURES it has}, from /proc/cpuinfo on Linux
    (`platform.processor()` elsewhere, features then 'unknown')."""
    if cpuinfo is None:
        path = pathlib.Path("/proc/cpuinfo")
        cpuinfo = path.read_text() if path.exists() else ""
    fields = dict(line.split(":", 1) for line in cpuinfo.splitlines() if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    if "flags" not in fields:
        return {"cpu": platform.processor() or platform.machine(), "cpu_features": "unknown"}
    flags = set(fields["flags"].split())
    return {
        "cpu": fields.get("model name", platform.machine()),
        "cpu_features": " ".join(f for f in CPU_FEATURES if f in flags),
    }


def record() -> dict[str, str]:
    """What a run folder's config.json keeps under 'versions': package versions, host CPU and
    the kind of device the programs run on (a GPU's name; 'cpu')."""
    return {**package_versions(), **host_cpu(), "device_kind": jax.devices()[0].device_kind}


def software_of(rec: dict[str, str]) -> dict[str, str]:
    """The package versions of a `record()` (what a run summary calls its software)."""
    return {k: v for k, v in rec.items() if k in PACKAGES}


def machine_of(rec: dict[str, str]) -> dict[str, str]:
    """The host CPU and device kind of a `record()` (what a run summary calls its machine)."""
    return {k: v for k, v in rec.items() if k not in PACKAGES}


def describe(part: dict[str, str]) -> str:
    """A record's part on one line: 'jax 0.10.2, jaxlib 0.10.2, ...'."""
    return ", ".join(f"{k} {v}" for k, v in part.items())
