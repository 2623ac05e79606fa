"""What one evaluation's time is made of (run by hand, not a test).

An evaluation (dlsrl_jax/loop.py rollout_episodes) runs the frozen base policy on N episodes to
their end: per chunk one decode (K denoising steps of the Transformer) and H control steps of the
MJX task. Timed in one process, each compiled once and then run once more (the run is reported):

  decode     the decodes alone: max_steps / H chunk decodes of N observations
  physics    the control steps alone: max_steps steps of N envs from reset, zero actions
  idle       rollout_episodes with zero actions and no decode: physics plus the episode loop's
             bookkeeping (chunks, freezing finished episodes, the while loop over chunks)
  rollout    the evaluation itself (rollout_episodes), the base policy's own actions

Zero actions leave the arm at rest, so `physics` and `idle` have fewer contacts than the
evaluation: idle - physics is the loop's bookkeeping, rollout - idle - decode what the policy's
motion (contacts, the solver's iterations) adds to the physics.

    python benchmarks/eval_breakdown.py --env=can_mjx --episodes=32 --json=out.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import sys
import time

sys.path.insert(0, ".")  # run from the repository root


def parse_args(argv=None) -> argparse.Namespace:
    import envs

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="can_mjx", choices=envs.ENV_NAMES, help="task port")
    p.add_argument("--generator", default="diffusion", choices=("diffusion", "flow"), help="base policy")
    p.add_argument("--episodes", type=int, default=32, help="episodes in the batch (1-4096)")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write the timings here")
    args = p.parse_args(argv)
    if not 1 <= args.episodes <= 4096:
        p.error(f"--episodes={args.episodes}: allowed 1-4096")
    return args


def _timed(fn, *args) -> tuple[float, float, object]:
    """(compile + first run, second run) seconds, and the second run's output."""
    import jax

    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return first, time.perf_counter() - t, out


def breakdown(env_name: str, generator_kind: str, n: int) -> dict:
    import jax
    import jax.numpy as jnp

    import envs
    from dlsrl_jax import episodes as episodes_lib
    from dlsrl_jax import generator
    from dlsrl_jax import loop as loop_lib
    from dlsrl_jax.algos.interface import base_policy_chunks

    env, policy = envs.make(env_name), generator.load(env_name, generator_kind)
    episodes = episodes_lib.family_episodes(0, "reporting", n)
    chunks = -(-env.max_episode_steps // policy.horizon)
    states = jax.jit(jax.vmap(env.reset))(episodes.reset_keys)

    def decodes(params, obs, key):
        def body(total, k):  # the running sum keeps every decode live
            return total + base_policy_chunks(policy, params, obs, jax.random.split(k, n)).sum(), None

        return jax.lax.scan(body, jnp.float32(0), jax.random.split(key, chunks))[0]

    def physics(state):
        def body(s, _):
            return jax.vmap(env.step)(s, jnp.zeros((n, env.action_size))), None

        return jax.lax.scan(body, state, None, length=env.max_episode_steps)[0].obs

    def act(obs, keys):
        return base_policy_chunks(policy, policy.params, obs, keys)

    def idle_act(obs, keys):
        return jnp.zeros((obs.shape[0], policy.horizon, env.action_size))

    out = dict(
        env=env_name,
        generator=generator_kind,
        episodes=n,
        max_steps=env.max_episode_steps,
        chunks=chunks,
        horizon=policy.horizon,
        machine=platform.processor() or platform.machine(),
        device=str(jax.devices()[0]),
    )
    for name, fn, args in (
        ("decode", jax.jit(decodes), (policy.params, states.obs, jax.random.PRNGKey(1))),
        ("physics", jax.jit(physics), (states,)),
        ("idle", jax.jit(lambda e: loop_lib.rollout_episodes(env, idle_act, e, policy.horizon)), (episodes,)),
        ("rollout", jax.jit(lambda e: loop_lib.rollout_episodes(env, act, e, policy.horizon)), (episodes,)),
    ):
        first, run, result = _timed(fn, *args)
        out[name] = dict(first_s=round(first, 2), run_s=round(run, 2))
        print(f"{name}: {run:.1f} s (compile + first run {first:.1f} s)", flush=True)
    out["rollout"].update(mean_length=float(result["length"].mean()), success=float(result["success"].mean()))
    return out


def main(argv=None) -> dict:
    args = parse_args(argv)
    result = breakdown(args.env, args.generator, args.episodes)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    main()
