"""A shipped base policy's success on the mujoco engine against MJX's, on the same episodes (run by hand).

Reads a committed `--algo=base` run folder (its config.json and each agent's first metrics row,
made with MJX), runs the same config with physics="mujoco" (same seeds, same eval seed, so the
same reset keys and the same policy noise) into --out, and compares the reporting episodes:
success rate per agent seed and pooled with its bootstrap interval (dlsrl_jax/stats.py, seeds
and episodes resampled), the mujoco - MJX difference paired by episode, and the share of
episodes whose outcome is the same.

    python benchmarks/analyses/engine_base_success.py --run=results/fig4-cpu/lift_mjx/base \\
        --out=/tmp/base_mujoco_lift --json=docs/data/engine_base_success_lift.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

sys.path.insert(0, ".")  # run from the repository root


def committed_rows(run: pathlib.Path) -> tuple[dict, dict[str, list[int]]]:
    """(the saved config dict, agent name -> its committed reporting successes)."""
    saved = json.loads((run / "config.json").read_text())
    rows = {}
    for agent in saved["agents"]:
        first = (run / agent["name"] / "metrics.jsonl").read_text().splitlines()[0]
        rows[agent["name"]] = json.loads(first)["reporting_success"]
    return saved["config"], rows


def run_on_mujoco(config: dict, out: pathlib.Path) -> dict[str, list[int]]:
    """The base evaluation of `config` on the mujoco engine: agent name -> reporting successes."""
    import dataclasses

    import envs
    from configs import train as config_lib
    from dlsrl_jax import driver

    cfg = config_lib.TrainConfig.from_json(dict(config))
    cfg = dataclasses.replace(cfg, physics="mujoco", out=str(out), resume=False, checkpoints=False)
    config_lib.validate(cfg)
    env = envs.make(cfg.env, engine="mujoco")
    result = driver.run_training(cfg, env, driver.load_base_policy(cfg), out, progress=False)
    return {name: rows[0]["reporting_success"] for name, rows in result.rows.items()}


def compare(mjx: dict[str, list[int]], mujoco: dict[str, list[int]]) -> dict:
    """Rates with intervals per engine, the paired difference, the per-episode agreement."""
    import numpy as np

    from dlsrl_jax import stats

    names = sorted(mjx)
    a, b = np.array([mujoco[n] for n in names], float), np.array([mjx[n] for n in names], float)
    est = {k: stats.estimate(stats.mean_of, [x]).to_json() for k, x in (("mujoco", a), ("mjx", b))}
    diff = stats.difference(stats.mean_of, [a], [b])
    return {
        "agents": names,
        "success": est,
        "difference_mujoco_minus_mjx": dict(zip(("value", "low", "high"), diff)),
        "same_outcome_share": float((a == b).mean()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True, help="a committed --algo=base run folder (made with MJX)")
    p.add_argument("--out", required=True, help="run folder for the mujoco engine's evaluation (must not exist)")
    p.add_argument("--json", default=None, help="JSON file for the comparison (default: print only)")
    a = p.parse_args(argv)
    config, mjx = committed_rows(pathlib.Path(a.run))
    if config.get("algo") != "base":
        p.error(f"--run={a.run} is an --algo={config.get('algo')} run; give an --algo=base one")
    t = time.time()
    mujoco = run_on_mujoco(config, pathlib.Path(a.out))
    out = {"run": a.run, "env": config["env"], "generator": config["generator"], "eval_seed": config["eval_seed"]}
    out.update(compare(mjx, mujoco), seconds=time.time() - t)
    print(json.dumps(out, indent=1))
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
