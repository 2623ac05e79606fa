"""The throughput row of one device call: each run folder's intervals timed since the call began.

Reads the `timings.jsonl` that the driver appends after every training interval (training and
evaluation seconds, apart) in every run folder under DIR, keeps the lines written after
`--since` (the call's start, seconds since the epoch), and prints and writes per run: intervals
done, env steps per second per agent (training alone, and with the evaluations), seconds per
evaluation, and the card. benchmarks/gpu/call_experiment.sh runs it at the end of every call.

    python benchmarks/gpu/throughput.py DIR --since=1767000000 --card="NVIDIA H100 80GB HBM3" --json=out.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))

from dlsrl_jax.driver import TIMINGS_FILE  # noqa: E402
from dlsrl_jax.io import read_metrics  # noqa: E402


def run_throughput(folder: pathlib.Path, since: float) -> dict | None:
    """The run's intervals timed after `since`; None if it timed none."""
    lines = [t for t in read_metrics(folder / TIMINGS_FILE) if t["time"] >= since]
    if not lines:
        return None
    done = sum(t["interval_env_steps"] for t in lines)
    train = sum(t["train_seconds"] for t in lines)
    evals = sum(t["eval_seconds"] for t in lines)
    return {
        "run": str(folder),
        "agents": lines[-1]["agents"],
        "intervals": [t["interval"] for t in lines],
        "env_steps_reached": lines[-1]["env_steps"],
        "env_steps_per_second_per_agent_training": done / train if train else None,
        "env_steps_per_second_per_agent_with_evaluation": done / (train + evals) if train + evals else None,
        "eval_seconds_each": evals / len(lines),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", type=pathlib.Path, help="folder holding run folders (searched recursively)")
    p.add_argument("--since", type=float, default=0.0, help="count timings written after this epoch time")
    p.add_argument("--card", default="unknown", help="the accelerator's name, recorded with each row")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write the rows here")
    args = p.parse_args(argv)
    rows = []
    for timings in sorted(args.dir.rglob(TIMINGS_FILE)):
        row = run_throughput(timings.parent, args.since)
        if row is not None:
            rows.append({**row, "card": args.card})
    for r in rows:
        print(
            f"{r['run']}: intervals {r['intervals']} to {r['env_steps_reached']:,} env steps; "
            f"{r['env_steps_per_second_per_agent_training']:.0f} env steps/s per agent training, "
            f"{r['env_steps_per_second_per_agent_with_evaluation']:.0f} with evaluations; "
            f"{r['eval_seconds_each']:.1f} s per evaluation ({r['card']})"
        )
    if not rows:
        print(f"no interval timed under {args.dir} since {args.since}")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
