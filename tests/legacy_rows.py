"""Run a plain-adapter config in a fresh process and print its metrics rows as JSON (tests/test_legacy.py).

    python tests/legacy_rows.py tiny ALGO OUT_DIR      the tiny config of tests/data/legacy_plain_rows.json
    python tests/legacy_rows.py committed OUT_DIR      the first interval of the committed
                                                       results/departures_plain-cpu_plain dlsrl seed 0 run
    PYTHONPATH=<checkout of 5488469> python tests/legacy_rows.py earlier ALGO OUT_DIR
                                                       the tiny config run by the earlier code itself: the
                                                       reference rows for a new kind of CPU

Run without the test suite's compile flags (tests/conftest.py), at XLA's default level, as the
committed runs were made.
"""

import json
import sys

import envs
from configs import train as config_lib

TINY = dict(
    steps=1536,
    eval_every=768,
    eval_episodes=4,
    selection_episodes=2,
    initial_rollout_iterations=16,
    actor_delay_updates=8,
    alpha_lr=1e-2,
    checkpoints=False,
)


def _current(mode: str, args: list[str]) -> list[dict]:
    from configs import experiments as exp_cfg
    from configs import presets
    from dlsrl_jax import driver
    from dlsrl_jax.experiments import plan as plan_lib

    if mode == "tiny":
        cfg = config_lib.resolve("lift_mjx", "cpu", **{**presets.CPU_PLAIN, **TINY, "algo": args[0]})
        out, stop = args[1], None
    else:
        experiment, scale = exp_cfg.EXPERIMENTS["departures_plain"], exp_cfg.SCALES["cpu_plain"]
        cfg = plan_lib.run_config("lift_mjx", exp_cfg.METHODS["dlsrl"], experiment, scale, (0,), 0, args[0])
        out, stop = args[0], 1
    result = driver.run_training(
        cfg, envs.make(cfg.env), driver.load_base_policy(cfg), out, progress=False, stop_after_intervals=stop
    )
    return result.rows[result.agents[0].name]


def _earlier(algo: str, out: str) -> list[dict]:
    """Commit 5488469's API: its cpu preset was the plain one, its driver `sweep`, and the rollout
    count had its earlier name."""
    from dlsrl_jax import sweep

    earlier = {"initial_random_iterations" if k == "initial_rollout_iterations" else k: v for k, v in TINY.items()}
    cfg = config_lib.resolve("lift_mjx", "cpu", **earlier, algo=algo)
    result = sweep.run_training(cfg, envs.make(cfg.env), sweep.load_base_policy(cfg), out, progress=False)
    return result.rows[result.agents[0].name]


def main() -> None:
    mode, args = sys.argv[1], sys.argv[2:]
    rows = _earlier(*args) if mode == "earlier" else _current(mode, args)
    print(json.dumps([{k: v for k, v in row.items() if k != "wall_time"} for row in rows]))


if __name__ == "__main__":
    main()
