"""The follow-the-config walk: how often reading the code from `driver.run_training` returns to a module.

A reader who follows a run's code from `driver.run_training` reads each function once, in
the order the run first calls it, and moves between modules ("rooms") as the calls do. This
tool records that walk on a tiny real training (tracing, not timing) and counts its moves:

    python benchmarks/analyses/module_walk.py                         # toy task, dlsrl
    python benchmarks/analyses/module_walk.py --algo=dsrl --json=walk.json --walk

The run is tests/test_loop_toyenv.py's toy task and tiny generator under its `tiny_config`
(a few seconds of compiling, no MJX); `sys.setprofile` sees every Python call while
`run_training` runs, and only calls of functions in this repository's library (dlsrl_jax/,
configs/, envs/, train.py; not tests/ or benchmarks/) count. A call's caller is the nearest
library frame above it (jax's own frames in between, e.g. `lax.scan` calling a body, are
passed over). Lambdas, comprehensions and module bodies are read with the code around them:
they are no step of the walk (nor are class bodies), but a call one of them makes counts from
its module.

The walk keeps the first call of each function (code object); a later call of a function
already read is not followed again. The reader is in the module of the function read last;
each kept call goes from its caller's module c to the callee's module f:
  climb back up     the reader is not in c: it goes back up to the caller's module first
  stay              f == c: the call stays within its module
  return to a room  f != c, entered before: a module already left, not the caller's
  new room          f entered for the first time
(a call may be a climb and then one of the other three), and `entries` counts, per module,
the calls that enter it from another (returns and new rooms). `returns_by_attribute_read`
counts the returns whose callee is a property getter (`policy.horizon`): the reader sees an
attribute, which its name explains, rather than a call to follow.
"""

from __future__ import annotations

import argparse
import collections
import importlib
import inspect
import json
import pathlib
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[2]
LIBRARY = tuple(str(ROOT / d) + "/" for d in ("dlsrl_jax", "configs", "envs")) + (str(ROOT / "train.py"),)
START = "dlsrl_jax/driver.py"  # where the walk starts: run_training


def module_of(filename: str) -> str | None:
    """The repository-relative path of a library file, or None for anything else."""
    if not filename.startswith(LIBRARY):
        return None
    return str(pathlib.Path(filename).relative_to(ROOT))


def is_property(module: str, qualname: str) -> bool:
    """Whether `qualname` in the library file `module` names a property getter (Class.attr)."""
    owner, _, attr = qualname.rpartition(".")
    if not owner or "<" in owner:
        return False
    try:
        obj = importlib.import_module(module.removesuffix(".py").replace("/", "."))
        for part in owner.split("."):
            obj = getattr(obj, part)
        return isinstance(inspect.getattr_static(obj, attr), property)
    except (AttributeError, ImportError):
        return False


def _library_caller(frame):
    """The nearest library frame above `frame`, or None."""
    frame = frame.f_back
    while frame is not None and module_of(frame.f_code.co_filename) is None:
        frame = frame.f_back
    return frame


class WalkRecorder:
    """A sys.setprofile hook that keeps the first call of each library function, with its callers."""

    def __init__(self):
        self.seen: set = set()
        self.calls: list[dict] = []  # caller_module, caller, callee_module, callee

    def __call__(self, frame, event, arg):
        if event != "call":
            return
        code = frame.f_code
        if code in self.seen:
            return
        module = module_of(code.co_filename)
        if module is None or not code.co_flags & inspect.CO_OPTIMIZED or code.co_name.startswith("<"):
            return  # not the library's; a module or class body; part of the function around it (a lambda)
        self.seen.add(code)
        caller = _library_caller(frame)
        if caller is None:
            return  # the root (run_training itself)
        self.calls.append(
            dict(
                caller_module=module_of(caller.f_code.co_filename),
                caller=caller.f_code.co_qualname,
                callee_module=module,
                callee=code.co_qualname,
            )
        )


def count_moves(calls: list[dict], start: str = START) -> dict:
    """The walk's moves (module docstring) from the first-call list, the reader starting in `start`."""
    counts = collections.Counter()
    entries = collections.Counter()
    visited, here = {start}, start
    for call in calls:
        caller, callee = call["caller_module"], call["callee_module"]
        if caller != here:
            counts["climbs_back_up"] += 1
        if callee == caller:
            counts["stays"] += 1
        else:
            kind = "returns_to_a_room" if callee in visited else "new_rooms"
            counts[kind] += 1
            counts["returns_by_attribute_read"] += kind == "returns_to_a_room" and call.get("attribute", False)
            entries[callee] += 1
            visited.add(callee)
        here = callee
    return dict(
        functions_read=len(calls) + 1,
        stays=counts["stays"],
        climbs_back_up=counts["climbs_back_up"],
        returns_to_a_room=counts["returns_to_a_room"],
        returns_by_attribute_read=counts["returns_by_attribute_read"],
        new_rooms=counts["new_rooms"],
        entries=dict(entries.most_common()),
    )


def tiny_training(algo: str, out: pathlib.Path) -> list[dict]:
    """run_training of the toy task at tiny_config(algo=...), under the recorder; returns its calls,
    each marked whether its callee is a property getter."""
    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT))
    from test_loop_toyenv import shared_env, shared_policy, tiny_config

    from dlsrl_jax import driver

    cfg, env, policy = tiny_config(algo=algo, checkpoints=False), shared_env(), shared_policy()
    recorder = WalkRecorder()
    sys.setprofile(recorder)
    try:
        driver.run_training(cfg, env, policy, out, progress=False)
    finally:
        sys.setprofile(None)
    for call in recorder.calls:  # classified after the run, outside the profile hook
        call["attribute"] = is_property(call["callee_module"], call["callee"])
    return recorder.calls


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", default="dlsrl", help="the tiny run's algorithm (configs.train.ALGOS)")
    p.add_argument("--json", default=None, help="write the counts (and with --walk the walk) here")
    p.add_argument("--walk", action="store_true", help="print every kept call: caller -> callee")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as out:
        calls = tiny_training(args.algo, pathlib.Path(out))
    result = count_moves(calls)
    if args.walk:
        for c in calls:
            print(f"{c['caller_module']}:{c['caller']} -> {c['callee_module']}:{c['callee']}")
    print(json.dumps(result, indent=1))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({**result, **({"walk": calls} if args.walk else {})}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
