"""How often a shipped base policy's episodes spin the object fast or blow the simulation up.

A grasp that squeezes the object out of the fingers can throw it spinning at
hundreds of rad/s, and such a body can go non-finite when it lands
(docs/envs.md, "Non-finite episodes"). This counts, over the policy's own
seeded evaluation episodes, the episodes whose object ever turned faster
than each threshold and those the env ended as unstable. Run by hand:

    python benchmarks/analyses/object_spin.py --env=can_mjx --generator=diffusion --episodes=200

At the default batch of 200, the episodes are the shipped policy's own
evaluation episodes (its metadata's eval seed), so the success rate
reproduces the shipped one; another batch size draws other episodes.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root

THRESHOLDS = (10.0, 30.0, 100.0, 1000.0)  # rad/s


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", required=True, help="task of the shipped policy, e.g. can_mjx")
    p.add_argument("--generator", default="diffusion", choices=("diffusion", "flow"), help="base policy's kind")
    p.add_argument("--episodes", type=int, default=200, help="episodes (1..5000)")
    p.add_argument(
        "--batch-size",
        type=int,
        default=200,
        help="episodes per compiled batch (1..1000); the episodes depend on it, and 200 gives the shipped evaluation's",
    )
    p.add_argument("--seed", type=int, default=None, help="episode seed (default: the policy's eval seed)")
    p.add_argument("--json", default=None, help="also write the result here")
    a = p.parse_args(argv)
    if not 1 <= a.episodes <= 5000:
        p.error(f"--episodes={a.episodes}: must be in 1..5000")
    if not 1 <= a.batch_size <= 1000:
        p.error(f"--batch-size={a.batch_size}: must be in 1..1000")
    return a


def spin_and_instability(env):
    """fn(batched state) -> (B, 2): the object's angular speed (rad/s) and the env's unstable flag."""
    import jax.numpy as jnp

    def peaks(state):
        speed = jnp.linalg.norm(env.obj_angvel(state.pipeline_state), axis=-1)
        return jnp.stack([speed, state.metrics["unstable"]], axis=-1)

    return peaks


def main(argv=None) -> dict:
    a = parse_args(argv)
    import jax

    import envs
    from dlsrl_jax import generator
    from dlsrl_jax.pretrain import make_evaluator

    policy = generator.load(a.env, a.generator)
    env = envs.make(a.env)
    seed = a.seed if a.seed is not None else int(policy.metadata["eval"]["seed"])
    batch = min(a.batch_size, a.episodes)
    evaluate = make_evaluator(policy, env, batch, peaks=spin_and_instability(env))
    keys = jax.random.split(jax.random.PRNGKey(seed), -(-a.episodes // batch))
    t0, parts = time.time(), []
    for i, k in enumerate(keys):
        parts.append([np.asarray(x) for x in evaluate(policy.params, k)])
        print(f"batch {i + 1}/{len(keys)} done ({time.time() - t0:.0f} s)", flush=True)
    success, length, peak = (np.concatenate(p)[: a.episodes] for p in zip(*parts))
    speed, unstable = peak[:, 0], peak[:, 1] > 0
    result = {
        "env": a.env,
        "generator": a.generator,
        "episodes": a.episodes,
        "seed": seed,
        "success_rate": float(success.mean()),
        "mean_episode_length": float(length.mean()),
        "unstable_episodes": int(unstable.sum()),
        "episodes_above": {f"{t:g}": int((speed > t).sum()) for t in THRESHOLDS},
        "peak_speed_percentiles": {f"p{q}": float(np.percentile(speed, q)) for q in (50, 90, 99, 100)},
        "successful_episodes_above_30": int((success & (speed > 30)).sum()),
        "seconds": round(time.time() - t0, 1),
    }
    print(json.dumps(result, indent=1))
    if a.json:
        pathlib.Path(a.json).write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
