"""Evaluates untrained toy-task agents with the episodes in one batch and split over forced CPU devices.

Executed in a subprocess by tests/test_host_devices.py, because the number of CPU devices is
fixed when JAX starts (XLA_FLAGS=--xla_force_host_platform_device_count). Prints one JSON
object: per layout, the per-episode success and length of each agent, and the progress
reports an evaluation made.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import jax
import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])

from test_loop_toyenv import shared_env, shared_policy, tiny_config  # noqa: E402

from dlsrl_jax import episodes as episodes_lib  # noqa: E402
from dlsrl_jax import loop as loop_lib  # noqa: E402
from dlsrl_jax.algos.hparams import stack_hparams  # noqa: E402

EPISODES = 7  # not a multiple of the 3 devices: the split pads


def evaluate(cfg, env, policy, per_agent: bool) -> dict:
    programs = loop_lib.build_programs(cfg, env, policy, evaluation_progress=True)
    hp = stack_hparams([cfg.float_hparams()] * 2)
    states = programs.init(loop_lib.agent_keys([0, 1]), hp)
    if per_agent:
        episodes = episodes_lib.agent_episodes(0, [0, 1], EPISODES - 2, 2)  # (agents, n, 2) keys
    else:
        episodes = episodes_lib.family_episodes(0, "reporting", EPISODES)
    reports = []
    loop_lib.set_evaluation_listener(lambda chunk, ended, part: reports.append((chunk, ended, part)))
    results = {"agents": programs.evaluate(states, hp, policy.params, episodes)}
    if not per_agent:  # the base policy's split is the same code path: checked once, on shared episodes
        results["base"] = programs.evaluate_base(states, hp, policy.params, episodes)
    loop_lib.set_evaluation_listener(None)
    out = {name: {k: np.asarray(v).tolist() for k, v in jax.device_get(r).items()} for name, r in results.items()}
    return {**out, "parts": sorted({r[2] for r in reports})}


def main() -> None:
    env, policy = shared_env(), shared_policy()
    out = {"devices": len(jax.devices())}
    for per_agent in (False, True):
        for devices in (1, 3):
            cfg = dataclasses.replace(tiny_config(), eval_devices=devices)
            out[f"{'per_agent' if per_agent else 'shared'}_{devices}"] = evaluate(cfg, env, policy, per_agent)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
