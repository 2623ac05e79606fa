"""A run's agents before any update, scored by their own evaluation sampler on the run's episodes.

A run's first metrics row is the frozen base policy (DDIM from z ~ N(0, I)); its later rows are
the agent's own evaluation (`eval_act`). Where the agent samples actions differently from the
base even with no learning at all (DPPO samples a DDPM chain of the base denoiser, with its own
std floor and noise clip, and `--eval-mode=mean` makes that chain nearly deterministic), part of
its first gain is the sampler, not the updates. This script measures that part: it rebuilds the
run's programs from its `config.json`, initialises the agents exactly as the run did (same
training seeds, so theta = phi for DPPO), and evaluates them on the same reporting and selection
episodes, once per requested `--eval-mode`. Writes one JSON:

    python benchmarks/analyses/agent_at_init.py results/fig4-cpu_plain/lift_mjx/dppo/seeds=0-2 \
        --modes=mean,sample --json=results/fig4-cpu_plain/lift_mjx/dppo/agent_at_init.json
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root

from configs import train as config_lib  # noqa: E402

MODES = ("mean", "sample")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run_dir", type=pathlib.Path, help="a train.py / experiment run folder holding config.json")
    p.add_argument("--modes", default="mean,sample", help=f"comma-separated eval modes out of {MODES}")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    if not (args.run_dir / "config.json").exists():
        p.error(
            f"{args.run_dir}: no config.json (pass a run folder, e.g. results/fig4-cpu_plain/lift_mjx/dppo/seeds=0-2)"
        )
    args.modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in args.modes if m not in MODES]
    if bad or not args.modes:
        p.error(f"--modes={','.join(args.modes)}: choose from {MODES}")
    return args


def evaluate_at_init(cfg: config_lib.TrainConfig, env, policy, run_dir: pathlib.Path) -> dict:
    """Per agent (training seed), success on its reporting / selection episodes with no update."""
    from dlsrl_jax import driver
    from dlsrl_jax import loop as loop_lib

    agents, hp, programs, episodes = driver.run_setup(cfg, env, policy, run_dir)
    states = programs.init(loop_lib.agent_keys([a.seed for a in agents]), hp)
    ev = programs.evaluate(states, hp, policy.params, episodes)
    out = {}
    for i, a in enumerate(agents):
        f = driver.evaluation_fields(ev, i, cfg.eval_episodes)
        out[str(a.seed)] = dict(
            success_rate=f["success_rate"],
            episode_length=f["episode_length"],
            selection_success_rate=f.get("selection_success_rate"),
            reporting_success=f["reporting_success"],
        )
    return out


def main(argv=None) -> dict:
    args = parse_args(argv)
    import envs
    from dlsrl_jax import driver
    from dlsrl_jax import io as io_lib

    cfg = config_lib.TrainConfig.from_json(io_lib.read_json(args.run_dir / "config.json")["config"])

    env, policy = envs.make(cfg.env), driver.load_base_policy(cfg)
    result = dict(
        run_dir=str(args.run_dir),
        algo=cfg.algo,
        env=cfg.env,
        eval_seed=cfg.eval_seed,
        reporting_episodes=cfg.eval_episodes,
        selection_episodes=cfg.selection_episodes,
        modes={},
    )
    for mode in args.modes:
        t0 = time.time()
        per_seed = evaluate_at_init(dataclasses.replace(cfg, eval_mode=mode), env, policy, args.run_dir)
        rates = [v["success_rate"] for v in per_seed.values()]
        result["modes"][mode] = dict(per_seed=per_seed, mean_success=float(np.mean(rates)), seconds=time.time() - t0)
        print(
            f"{cfg.algo} {cfg.env} at init, eval mode {mode}: "
            + ", ".join(f"seed {s} {100 * v['success_rate']:.0f}%" for s, v in per_seed.items())
            + f" (mean {100 * np.mean(rates):.1f}%, {time.time() - t0:.0f} s)",
            flush=True,
        )
        if args.json:  # after every mode (atomically), so that a stopped run keeps what it measured
            io_lib.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
