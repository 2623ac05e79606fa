"""Where a training run's time goes on the CPU, and how many cores each phase keeps busy (run by hand).

Runs one `train.py` command (everything after `--`, with --no-progress and --out added) as a
child process, samples the child's CPU time (all its threads) every --sample seconds, and splits
the run's wall time into its phases from the run folder's own records and its phase lines:

  setup          from the start to the base policy's evaluation: imports, flags, the policy and the
                 MJX model, the initial states
  base eval      the frozen policy's evaluation, its compilation included
  first interval the first training interval: the training program's compilation and one interval
  intervals      the other training intervals (collection and updates)
  evaluations    the interval evaluations (timings.jsonl's eval_seconds)

Each phase: its seconds, its share of the wall time, and its cores busy (the child's CPU seconds
over the phase's wall seconds: 2.0 is both cores of a 2-core machine).

    python benchmarks/cpu_profile.py --json=docs/data/cpu/profile_lift.json -- --env=lift_mjx --steps=4000 --eval-every=2000
    taskset -c 0 python benchmarks/cpu_profile.py ...     # the same run on one core
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, ".")  # run from the repository root

from dlsrl_jax import io as io_lib  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sample", type=float, default=0.5, help="seconds between CPU-time samples (0.05-10)")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write the phases here")
    p.add_argument("train_args", nargs=argparse.REMAINDER, help="-- then train.py's flags")
    args = p.parse_args(argv)
    if not 0.05 <= args.sample <= 10:
        p.error(f"--sample={args.sample}: allowed 0.05-10")
    args.train_args = [a for a in args.train_args if a != "--"]
    return args


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of process `pid`, all its threads (None once it has gone)."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_sampled(command: list[str], every: float) -> tuple[list[tuple[float, float]], list[tuple[float, str]], int]:
    """Run `command`; (time, CPU seconds) samples, (time, stderr line) pairs and its exit status."""
    child = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    samples, lines = [(time.time(), 0.0)], []

    def read():
        for line in child.stderr:
            lines.append((time.time(), line.rstrip()))
            print(line, end="", file=sys.stderr, flush=True)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    while child.poll() is None:
        used = cpu_seconds(child.pid)
        if used is not None:
            samples.append((time.time(), used))
        time.sleep(every)
    reader.join()
    return samples, lines, child.returncode


def busy(samples, start: float, end: float) -> float:
    """Cores busy over [start, end]: CPU seconds used in it over its length (samples interpolated)."""

    def at(t):
        before = [s for s in samples if s[0] <= t] or samples[:1]
        after = [s for s in samples if s[0] >= t] or samples[-1:]
        (t0, c0), (t1, c1) = before[-1], after[0]
        return c0 if t1 == t0 else c0 + (c1 - c0) * (t - t0) / (t1 - t0)

    return (at(end) - at(start)) / max(end - start, 1e-9)


def phases(out: pathlib.Path, lines, started: float, ended: float) -> list[tuple[str, float, float]]:
    """(name, start, end) of each phase, from the phase lines and the run folder's timings.jsonl."""
    base_start = next(t for t, line in lines if line.startswith("evaluating the frozen base policy"))
    base_end = next(t for t, line in lines if line.startswith("base policy:"))
    timings = [json.loads(x) for x in (out / "timings.jsonl").read_text().splitlines()]
    spans = [("setup", started, base_start), ("base eval", base_start, base_end)]
    for i, t in enumerate(timings):
        train_start = t["time"] - t["eval_seconds"] - t["train_seconds"]
        spans.append(("first interval" if i == 0 else "intervals", train_start, train_start + t["train_seconds"]))
        spans.append(("evaluations", t["time"] - t["eval_seconds"], t["time"]))
    spans.append(("closing", timings[-1]["time"], ended))
    return spans


def main(argv=None) -> dict:
    args = parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "run"
        command = [sys.executable, "train.py", *args.train_args, "--no-progress", f"--out={out}"]
        started = time.time()
        samples, lines, status = run_sampled(command, args.sample)
        ended = time.time()
        if status != 0:
            raise SystemExit(f"train.py exited with status {status}")
        spans = phases(out, lines, started, ended)
    total = ended - started
    table = {}
    for name, a, b in spans:
        row = table.setdefault(name, {"seconds": 0.0, "cpu_seconds": 0.0})
        row["seconds"] += b - a
        row["cpu_seconds"] += busy(samples, a, b) * (b - a)
    for row in table.values():
        row.update(
            share=round(row["seconds"] / total, 3), cores_busy=round(row["cpu_seconds"] / max(row["seconds"], 1e-9), 2)
        )
        row["seconds"], row["cpu_seconds"] = round(row["seconds"], 1), round(row["cpu_seconds"], 1)
    result = dict(
        command=" ".join(["python train.py", *args.train_args]),
        wall_seconds=round(total, 1),
        cores=len(os.sched_getaffinity(0)),
        phases=table,
    )
    print(json.dumps(result, indent=1))
    if args.json:
        io_lib.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
