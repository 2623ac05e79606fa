"""The same training runs on two physics engines: learning curves side by side, paired by episode.

Both sides are train.py run folders made with the same config and seeds, one with MJX and one
with `--physics=mujoco`. Each seed's evaluations read the same reporting episodes (resets and
acting noise) on both engines, so at every evaluation the difference is paired by episode, the
seeds of the two sides drawn independently (dlsrl_jax/stats.py). Prints and writes, per
evaluation, each engine's success per seed and its mean with a 95 % bootstrap interval, the
mujoco - MJX difference, the same for the area under the curve, each side's wall time, and
draws both curves in one figure:

    python benchmarks/analyses/engine_curves.py \
        --mjx results/fig4-cpu/lift_mjx/dlsrl/seeds=0-0 results/fig4-cpu/lift_mjx/dlsrl/seeds=1-1 \
              results/fig4-cpu/lift_mjx/dlsrl/seeds=2-2 \
        --mujoco results/main-lift-cpu-mujoco \
        --json results/main-lift-cpu-mujoco/engines.json --figure results/main-lift-cpu-mujoco/engines.png
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from run_vs_base import load_seeds  # noqa: E402

from dlsrl_jax import io as io_lib  # noqa: E402
from dlsrl_jax import report, stats  # noqa: E402


def side(folders: list[str]) -> tuple[list[int], np.ndarray, np.ndarray, float]:
    """(evaluation env steps, reporting success (seeds, evaluations, episodes), seeds, wall s)."""
    by_seed: dict[int, list[dict]] = {}
    for f in folders:
        folder = pathlib.Path(f)
        if not folder.is_dir():
            raise SystemExit(f"{folder} is not a run folder")
        seeds_rows = load_seeds(folder)
        if not any(folder.glob("seed=*")):  # a one-seed run: its seed is in its config
            seeds_rows = {
                int(io_lib.read_json(folder / "config.json")["config"]["seed"]): rows for rows in seeds_rows.values()
            }
        for seed, rows in seeds_rows.items():
            if seed in by_seed:
                raise SystemExit(f"seed {seed} appears twice on one side ({folder})")
            by_seed[seed] = [r for r in rows if "reporting_success" in r]
    seeds = sorted(by_seed)
    points = min(len(by_seed[s]) for s in seeds)
    steps = [int(by_seed[seeds[0]][p]["env_steps"]) for p in range(points)]
    success = np.asarray([[by_seed[s][p]["reporting_success"] for p in range(points)] for s in seeds], np.float64)
    wall = max(float(by_seed[s][points - 1]["wall_time"]) for s in seeds)
    return steps, success, np.asarray(seeds), wall


def compare_engines(mjx: tuple, mujoco: tuple) -> dict:
    """Per evaluation each side's estimate and the paired difference; the AUC's likewise."""
    steps = mjx[0]
    if mujoco[0][: len(steps)] != steps[: len(mujoco[0])]:
        raise SystemExit(f"the two sides evaluate at different env steps: {mjx[0]} and {mujoco[0]}")
    points = min(len(steps), len(mujoco[0]))
    steps = steps[:points]
    a, b = mujoco[1][:, :points], mjx[1][:, :points]
    rows = []
    for p, step in enumerate(steps):
        rows.append(
            dict(
                env_steps=step,
                mjx=stats.estimate(stats.mean_of, (b[:, p],)).to_json(),
                mujoco=stats.estimate(stats.mean_of, (a[:, p],)).to_json(),
                mujoco_minus_mjx=list(stats.difference(stats.mean_of, (a[:, p],), (b[:, p],))),
            )
        )
    auc = stats.curve_auc(steps, steps[-1])
    return dict(
        seeds=dict(mjx=mjx[2].tolist(), mujoco=mujoco[2].tolist()),
        wall_seconds=dict(mjx=mjx[3], mujoco=mujoco[3]),
        evaluations=rows,
        auc=dict(
            mjx=stats.estimate(auc, (b,)).to_json(),
            mujoco=stats.estimate(auc, (a,)).to_json(),
            mujoco_minus_mjx=list(stats.difference(auc, (a,), (b,))),
        ),
    )


def draw(result: dict, path: str, title: str) -> None:
    curves, ev = [], result["evaluations"]
    for engine in ("mjx", "mujoco"):
        curves.append(
            dict(
                label=engine,
                steps=[r["env_steps"] for r in ev],
                mean=[r[engine]["value"] for r in ev],
                low=[r[engine]["low"] for r in ev],
                high=[r[engine]["high"] for r in ev],
                seeds=len(result["seeds"][engine]),
            )
        )
    report.plot_experiment([dict(title=title, base=None, curves=curves)], path)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mjx", nargs="+", required=True, help="the MJX side's run folders")
    p.add_argument("--mujoco", nargs="+", required=True, help="the mujoco engine's run folders")
    p.add_argument("--json", default=None, help="write the numbers here")
    p.add_argument("--figure", default=None, help="draw both curves here (PNG)")
    p.add_argument("--title", default="the same runs on MJX and on the mujoco engine", help="the figure's title")
    a = p.parse_args(argv)
    result = compare_engines(side(a.mjx), side(a.mujoco))
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    for r in result["evaluations"]:
        x, y, d = r["mjx"], r["mujoco"], r["mujoco_minus_mjx"]
        print(
            f"{r['env_steps']:>7}: MJX {pct(x['value'])} ({' / '.join(pct(v) for v in x['per_seed'])}), "
            f"mujoco {pct(y['value'])} ({' / '.join(pct(v) for v in y['per_seed'])}), "
            f"difference {pct(d[0])} [{pct(d[1])}, {pct(d[2])}]"
        )
    d = result["auc"]["mujoco_minus_mjx"]
    print(f"AUC difference {pct(d[0])} [{pct(d[1])}, {pct(d[2])}]; wall s {result['wall_seconds']}")
    if a.json:
        io_lib.write_json(a.json, result)
    if a.figure:
        draw(result, a.figure, a.title)
    return result


if __name__ == "__main__":
    main()
