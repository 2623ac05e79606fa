"""Print each agent's evaluations of the runs under a folder: (env steps, reporting, selection).

Used at the end of the GPU training calls, so that a call's log already shows what its metrics
say before the tar comes back: `python3 benchmarks/gpu/summarise_runs.py $OUT`.
"""

from __future__ import annotations

import pathlib
import sys

sys.path.insert(0, ".")  # run from the repository root

from dlsrl_jax import io as io_lib  # noqa: E402


def main(root: str) -> None:
    base = pathlib.Path(root)
    for path in sorted(base.glob("lift_*/**/metrics.jsonl")):
        rows = io_lib.read_metrics(path)
        print(path.relative_to(base), [(r["env_steps"], round(r["success_rate"], 2),
                                        round(r.get("selection_success_rate", -1), 2)) for r in rows])


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: summarise_runs.py RUNS_ROOT (the folder holding lift_*/ run folders)")
    main(sys.argv[1])
