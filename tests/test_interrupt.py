"""Ctrl-C during a run (dlsrl_jax/interrupt.py): it stops where the folder is whole, says how to
continue, shows no traceback, and works while the programs compile; --resume then gives the
uninterrupted run's rows.

Each test runs train.py on the toy task in a subprocess (tests/toy_train.py) without a compile
cache, so that its programs compile while the signals arrive.
"""

from __future__ import annotations

import pathlib
import signal
import subprocess
import sys
import threading
import time

from test_train import TINY_FLAGS, finished_run, strip, toy_main  # noqa: F401 (finished_run: a fixture)

from dlsrl_jax import interrupt
from dlsrl_jax import io as io_lib

HERE = pathlib.Path(__file__).parent
NOTICE = "Ctrl-C: the run stops after the current evaluation and its checkpoint"


class ToyRun:
    """train.py on the toy task in a subprocess, its stderr read line by line as it comes."""

    def __init__(self, out: pathlib.Path):
        self.out = out
        self.argv = TINY_FLAGS + [f"--out={out}", "--compile-cache=none"]
        self.proc = subprocess.Popen(
            [sys.executable, str(HERE / "toy_train.py"), *self.argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=HERE.parent,
        )
        self.err: list[str] = []
        self._reader = threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True)
        self._reader.start()

    def wait_for(self, condition, timeout: float = 600.0) -> None:
        t0 = time.time()
        while not condition():
            assert self.proc.poll() is None, "".join(self.err)[-3000:]
            assert time.time() - t0 < timeout, "timed out"
            time.sleep(0.05)

    def interrupt(self) -> None:
        self.proc.send_signal(signal.SIGINT)

    def finish(self, timeout: float = 600.0) -> tuple[int, str]:
        self.proc.wait(timeout=timeout)
        self._reader.join(timeout=10)
        return self.proc.returncode, "".join(self.err)


def _assert_clean_stop(rc: int, err: str, out: pathlib.Path, held: str) -> None:
    """Exit 130, the notice, one closing line with the command that continues the run, no traceback."""
    assert rc == interrupt.EXIT_STATUS, err[-3000:]
    assert "Traceback" not in err and "Exception ignored" not in err and "KeyboardInterrupt" not in err
    assert NOTICE in err
    assert f"stopped: {out} holds {held}; continue the run with: python train.py --preset=cpu" in err
    assert err.rstrip().endswith(f"--resume --out={out}")


def test_ctrl_c_while_compiling_stops_after_the_interval_and_resumes(tmp_path, finished_run):  # noqa: F811
    """Pressed while the first interval compiles, Ctrl-C is not lost: the run stops after that
    interval's evaluation and checkpoint, and --resume continues it to the uninterrupted rows."""
    run = ToyRun(tmp_path / "run")
    run.wait_for(lambda: (run.out / "summary.json").exists())  # written after the base policy's evaluation
    time.sleep(0.5)  # the first interval is tracing or compiling now
    run.interrupt()
    rc, err = run.finish()
    _assert_clean_stop(rc, err, run.out, "32 env steps per agent")
    assert [r["env_steps"] for r in io_lib.read_metrics(run.out / "metrics.jsonl")] == [0, 32]
    assert io_lib.read_checkpoint_meta(run.out / "checkpoints" / "latest")["env_steps"] == 32
    assert toy_main(f"--out={run.out}", "--resume") == 0
    assert strip(io_lib.read_metrics(run.out / "metrics.jsonl")) == strip(finished_run[1])


def test_second_ctrl_c_stops_at_once(tmp_path, finished_run):  # noqa: F811
    """A second Ctrl-C does not wait for the interval: the process ends at once, the folder as the
    last safe point left it (here the base policy's rows), and --resume continues it."""
    run = ToyRun(tmp_path / "run")
    run.wait_for(lambda: (run.out / "summary.json").exists())
    time.sleep(0.5)
    run.interrupt()
    run.wait_for(lambda: any(NOTICE in line for line in run.err))
    run.interrupt()
    rc, err = run.finish()
    _assert_clean_stop(rc, err, run.out, "what it saved last (its last checkpoint, or none yet)")
    assert [r["env_steps"] for r in io_lib.read_metrics(run.out / "metrics.jsonl")] == [0]
    assert not io_lib.checkpoint_exists(run.out / "checkpoints" / "latest")
    assert toy_main(f"--out={run.out}", "--resume") == 0
    assert strip(io_lib.read_metrics(run.out / "metrics.jsonl")) == strip(finished_run[1])
