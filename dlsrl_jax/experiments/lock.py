"""One process at a time per run: a lock file beside the run's folder.

Two experiment commands on the same folder (say, two `table1 --scale=cpu`
side by side, so that two of its one-seed programs run at once) would
otherwise both start the first unfinished run and overwrite each other's
checkpoints and metrics. A command takes `<run folder>.lock` before it looks
at the run and skips a run whose lock another live process holds, so a
second command moves on to the next run instead. The lock sits beside the
folder, not in it, because a fresh run clears its folder first.

A lock names its holder's pid and that process's start time, so a lock left by
a killed command (or by a pid since reused) is stale and taken over.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import socket

from dlsrl_jax import io as io_lib

SUFFIX = ".lock"


def lock_path(directory: pathlib.Path) -> pathlib.Path:
    return directory.with_name(directory.name + SUFFIX)


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (/proc), None when there is no such process."""
    try:
        stat = pathlib.Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # field 22 of proc(5), counted after the comm field


def record_of(pid: int) -> dict:
    """What a lock says of its holder: {"pid", "host", "start_time"}."""
    return {"pid": pid, "host": socket.gethostname(), "start_time": _start_time(pid)}


def _alive(holder: dict) -> bool:
    if holder.get("host") != socket.gethostname():
        return True  # another machine's process cannot be checked from here: assume it runs
    return _start_time(int(holder.get("pid", -1))) == holder.get("start_time")


def holder(directory: pathlib.Path) -> dict | None:
    """The live process holding the run's lock (its record_of), None if none does."""
    try:
        held = io_lib.read_json(lock_path(directory))
    except (OSError, ValueError):
        return None
    return held if _alive(held) else None


def acquire(directory: pathlib.Path) -> bool:
    """Take the run's lock for this process: False when another live process holds it."""
    path = lock_path(directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):  # a stale lock is removed once, then taken
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if holder(directory) is not None:
                return False
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(record_of(os.getpid()), f)
        return True
    return False


def release(directory: pathlib.Path) -> None:
    """Drop the lock if this process holds it."""
    if holder(directory) == record_of(os.getpid()):
        lock_path(directory).unlink(missing_ok=True)


@contextlib.contextmanager
def held(directory: pathlib.Path):
    """`with held(d) as ok:` ok is False (and nothing is held) when another process runs d."""
    ok = acquire(directory)
    try:
        yield ok
    finally:
        if ok:
            release(directory)
