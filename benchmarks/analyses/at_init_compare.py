"""An arm's agents at every evaluation against the same agents before any update.

`benchmarks/analyses/agent_at_init.py` scores a run's agents with no update on the run's own reporting
episodes. An arm whose untrained agents already beat the frozen base (DSRL's squashed-Gaussian
noise head at init is narrower than N(0, I)) has learned only what it gains over that level.
This script reads each run folder's agent_at_init.json and its agents' metrics.jsonl and prints,
over all seeds (bootstrap over seeds and episodes, as docs/RESULTS.md's protocol): the untrained
agents' success, the trained agents' success at each evaluation, and their paired difference.

    python benchmarks/analyses/at_init_compare.py results/fig4-cpu_plain/can_mjx/dsrl/seeds=0-0 \\
        results/fig4-cpu_plain/can_mjx/dsrl/seeds=1-1 results/fig4-cpu_plain/can_mjx/dsrl/seeds=2-2 \\
        --json=results/fig4-cpu_plain/can_mjx/dsrl/at_init_compare.json
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root

from dlsrl_jax import io as io_lib  # noqa: E402
from dlsrl_jax import stats  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "run_dirs", type=pathlib.Path, nargs="+", help="run folders of one arm, each with agent_at_init.json"
    )
    p.add_argument("--mode", default="sample", help="the agent_at_init.py eval mode to read (default: sample)")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    for d in args.run_dirs:
        if not (d / "agent_at_init.json").exists():
            p.error(f"{d}: no agent_at_init.json (run benchmarks/analyses/agent_at_init.py {d} first)")
    return args


def load_arm(run_dirs: list[pathlib.Path], mode: str) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """(seeds, steps (P,), untrained success (S, E), trained success (S, P, E)) over the folders."""
    seeds, init, trained, steps = [], [], [], None
    for d in run_dirs:
        at_init = io_lib.read_json(d / "agent_at_init.json")
        if mode not in at_init["modes"]:
            raise ValueError(f"{d}: agent_at_init.json has modes {sorted(at_init['modes'])}, not {mode!r}")
        for agent in io_lib.read_json(d / "config.json")["agents"]:
            rows = [
                r
                for r in io_lib.read_metrics(pathlib.Path(agent["dir"]) / "metrics.jsonl")
                if r.get("policy") == "agent"
            ]
            s = np.asarray([r["env_steps"] for r in rows], np.float64)
            if steps is not None and not np.array_equal(s, steps):
                raise ValueError(f"{agent['dir']}: evaluated at {s.tolist()}, the others at {steps.tolist()}")
            steps = s
            seeds.append(int(agent["seed"]))
            init.append(at_init["modes"][mode]["per_seed"][str(agent["seed"])]["reporting_success"])
            trained.append([r["reporting_success"] for r in rows])
    return seeds, steps, np.asarray(init, np.float64), np.asarray(trained, np.float64)


def main(argv=None) -> dict:
    args = parse_args(argv)
    seeds, steps, init, trained = load_arm(args.run_dirs, args.mode)
    untrained = stats.estimate(stats.mean_of, [init])
    print(
        f"seeds {seeds}, {init.shape[-1]} reporting episodes each; untrained ({args.mode}): "
        f"{100 * untrained.value:.1f} % [{100 * untrained.low:.1f}, {100 * untrained.high:.1f}], per seed "
        + " / ".join(f"{100 * v:.0f}" for v in untrained.per_seed)
    )
    points = []
    for p, step in enumerate(steps):
        est = stats.estimate(stats.mean_of, [trained[:, p]])
        diff = stats.difference(stats.mean_of, [trained[:, p]], [init])
        points.append(dict(env_steps=float(step), trained=est.to_json(), minus_untrained=list(diff)))
        print(
            f"  {int(step):>7,} env steps: {100 * est.value:5.1f} % ("
            + " / ".join(f"{100 * v:.0f}" for v in est.per_seed)
            + f"), minus untrained {100 * diff[0]:+.1f} "
            f"[{100 * diff[1]:+.1f}, {100 * diff[2]:+.1f}] points"
        )
    result = dict(
        run_dirs=[str(d) for d in args.run_dirs],
        mode=args.mode,
        seeds=seeds,
        untrained=untrained.to_json(),
        points=points,
    )
    if args.json:
        io_lib.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
