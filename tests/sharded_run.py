"""Runs the toy-task training unsharded and sharded over forced host devices.

Executed in a subprocess by tests/test_distributed.py, because the number of
CPU devices is fixed when JAX starts (XLA_FLAGS=--xla_force_host_platform_device_count).
Prints one JSON object: per layout, per agent, the metrics rows.
"""

from __future__ import annotations

import json
import pathlib
import sys
import tempfile

import jax

sys.path.insert(0, __file__.rsplit("/", 1)[0])

from test_loop_toyenv import shared_env, shared_policy, tiny_config  # noqa: E402

from dlsrl_jax import distributed, driver  # noqa: E402

KEYS = ("env_steps", "success_rate", "episode_length", "critic_loss", "actor_loss")


def rows_of(result):
    return {name: [{k: r.get(k) for k in KEYS if k in r} for r in rows] for name, rows in result.rows.items()}


def main() -> None:
    env, policy = shared_env(), shared_policy()
    out = {"devices": len(jax.devices())}
    sweep_cfg = tiny_config(sweep=(("lambda_inj", (0.0, 0.06)),), seeds=2, checkpoints=False)
    big_cfg = tiny_config(num_envs=8, checkpoints=False)
    wanted = sys.argv[1:] or ["sweep", "large"]
    cases = {"sweep": (sweep_cfg, "agents"), "large": (big_cfg, "envs")}
    for label in wanted:
        cfg, layout = cases[label]
        agents = len(driver.enumerate_agents(cfg, pathlib.Path(tempfile.gettempdir())))
        plan = distributed.plan_placement(agents, cfg.num_envs, devices=4, layout=layout)
        with tempfile.TemporaryDirectory() as one, tempfile.TemporaryDirectory() as many:
            plain = driver.run_training(cfg, env, policy, one, progress=False)
            spread = driver.run_training(cfg, env, policy, many, progress=False, placement=plan)
        out[label] = {
            "one_device": rows_of(plain),
            "sharded": rows_of(spread),
            "mesh": plan.mesh.size,
            "compiles": spread.compile_counts,
        }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
