"""A train.py run over several seeds against its own base policy, on the reporting episodes.

Each seed's first metrics row is the frozen base policy on that seed's reporting episodes, so
the gain at every later evaluation is measured on the same episodes (the bootstrap pairs them by
episode and draws the seeds of the two sides independently, as stats.difference does). Prints, per evaluation,
each seed's success, the mean with a 95 % bootstrap interval over seeds and episodes, the
same for the selection episodes, and the gain over the base policy with its interval
(dlsrl_jax/stats.py); `--json` writes the same numbers. Used for the main command's check:

    python benchmarks/analyses/run_vs_base.py runs/item8_lam0005_cpu --json results/main-lift-cpu/summary.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root

from dlsrl_jax import io as io_lib  # noqa: E402
from dlsrl_jax import stats  # noqa: E402


def load_seeds(run_dir: pathlib.Path) -> dict[int, list[dict]]:
    """{seed: metrics rows} of the seed=<k> folders of a run (a run of one seed has none)."""
    folders = sorted(run_dir.glob("seed=*")) or [run_dir]
    out = {}
    for f in folders:
        seed = int(f.name.split("=")[1]) if f.name.startswith("seed=") else 0
        out[seed] = io_lib.read_metrics(f / "metrics.jsonl")
    n = min(len(r) for r in out.values())
    return {s: r[:n] for s, r in out.items()}


def summarise(rows_by_seed: dict[int, list[dict]]) -> list[dict]:
    seeds = sorted(rows_by_seed)
    table = []
    for p in range(len(rows_by_seed[seeds[0]])):
        rep = np.asarray([rows_by_seed[s][p]["reporting_success"] for s in seeds], np.float64)
        sel = np.asarray([rows_by_seed[s][p]["selection_success"] for s in seeds], np.float64)
        base = np.asarray([rows_by_seed[s][0]["reporting_success"] for s in seeds], np.float64)
        r, q = stats.estimate(stats.mean_of, (rep,)), stats.estimate(stats.mean_of, (sel,))
        gain = stats.difference(stats.mean_of, (rep,), (base,))
        table.append(
            dict(
                env_steps=int(rows_by_seed[seeds[0]][p]["env_steps"]),
                seeds=seeds,
                reporting=r.to_json(),
                selection=q.to_json(),
                gain_over_base=list(gain),
            )
        )
    return table


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", help="a train.py run folder (with seed=<k>/metrics.jsonl inside)")
    p.add_argument("--json", default=None, help="also write the table here")
    a = p.parse_args(argv)
    run_dir = pathlib.Path(a.run_dir)
    if not run_dir.is_dir():
        p.error(f"{run_dir} is not a folder")
    table = summarise(load_seeds(run_dir))
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    for row in table:
        r, q, g = row["reporting"], row["selection"], row["gain_over_base"]
        print(
            f"{row['env_steps']:>7} env steps: reporting {pct(r['value'])} % [{pct(r['low'])}, "
            f"{pct(r['high'])}] per seed {' / '.join(pct(v) for v in r['per_seed'])}; selection "
            f"{pct(q['value'])} % ({' / '.join(pct(v) for v in q['per_seed'])}); gain over base "
            f"{pct(g[0])} points [{pct(g[1])}, {pct(g[2])}]"
        )
    if a.json:
        pathlib.Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(a.json).write_text(json.dumps(table, indent=1))
    return table


if __name__ == "__main__":
    main()
