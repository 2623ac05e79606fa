"""Run a plain-adapter config in a fresh process and print its metrics rows as JSON (tests/test_legacy.py).

    python tests/legacy_rows.py tiny ALGO OUT_DIR      the tiny config of tests/data/legacy_plain_rows.json
    python tests/legacy_rows.py committed OUT_DIR      the first interval of the committed
                                                       results/departures_plain-cpu_plain dlsrl seed 0 run

Run without the test suite's compile flags (tests/conftest.py), at XLA's default level, as the
committed runs were made.
"""

import json
import sys

import envs
from configs import experiments as exp_cfg
from configs import presets
from configs import train as config_lib
from dlsrl_jax import driver
from dlsrl_jax.experiments import plan as plan_lib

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


def main() -> None:
    if sys.argv[1] == "tiny":
        cfg = config_lib.resolve("lift_mjx", "cpu", **{**presets.CPU_PLAIN, **TINY, "algo": sys.argv[2]})
        out, stop = sys.argv[3], None
    else:
        experiment, scale = exp_cfg.EXPERIMENTS["departures_plain"], exp_cfg.SCALES["cpu_plain"]
        cfg = plan_lib.run_config("lift_mjx", exp_cfg.METHODS["dlsrl"], experiment, scale, (0,), 0, sys.argv[2])
        out, stop = sys.argv[2], 1
    result = driver.run_training(
        cfg, envs.make(cfg.env), driver.load_base_policy(cfg), out, progress=False, stop_after_intervals=stop
    )
    rows = result.rows[result.agents[0].name]
    print(json.dumps([{k: v for k, v in row.items() if k != "wall_time"} for row in rows]))


if __name__ == "__main__":
    main()
