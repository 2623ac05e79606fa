"""Accuracy of matmul_dtype=bfloat16 against float32 on the shipped base policies.

    python benchmarks/matmul_precision.py                      # all shipped tasks, both kinds
    python benchmarks/matmul_precision.py --envs=lift_mjx --batch=256 --json=out.json

For each shipped policy: B chunks decoded with the policy's own K (DDIM 8, flow
Euler 10) from the same z ~ N(0, I), once at float32 and once at bfloat16 (same
params), with no injection and with delta = 0.03 tanh(N(0, I)) at every block
(|delta| <= lambda_inj of the cpu preset). Observations: the initial states of
B env resets, and B draws from the normaliser's per-dimension Gaussian (obs
spread over the data's range, off the data manifold). Prints max, 99th
percentile and mean |a_bf16 - a_fp32| over all action elements (env actions in
[-1, 1]), and the same for a float32 reference: float32 decodes whose z is
perturbed by 1e-3 N(0, I) (how sensitive the sampler itself is, no bf16). On a
GPU "float32" already means the platform's default matmul
precision (TF32 on recent NVIDIA GPUs), on a CPU exact float32.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, ".")


def reset_observations(env_name: str, batch: int) -> jax.Array:
    """The observations of B env resets (seed 0): initial states of the task."""
    import envs

    env = envs.make(env_name)
    return jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch)).obs


def observation_sets(reset_obs: jax.Array, policy, batch: int) -> dict:
    """{'reset': the reset observations, 'normaliser': B draws from the policy's obs normaliser}."""
    stats = policy.params["normalizer"]
    noise = jax.random.normal(jax.random.PRNGKey(3), (batch, policy.obs_dim))
    return {"reset": reset_obs, "normaliser": stats["obs_mean"] + stats["obs_std"] * noise}


def deviations(policy, obs_sets: dict, batch: int) -> list[dict]:
    """One row per (observation set, injection): |bf16 - fp32| and the z-perturbed fp32 reference."""
    p32, p16 = policy.with_matmul_dtype("float32"), policy.with_matmul_dtype("bfloat16")
    z = jax.random.normal(jax.random.PRNGKey(1), (batch, policy.horizon, policy.action_dim))
    delta = 0.03 * jnp.tanh(jax.random.normal(jax.random.PRNGKey(2), (batch, policy.num_action_tokens, policy.width)))
    z_ref = z + 1e-3 * jax.random.normal(jax.random.PRNGKey(4), z.shape)
    s32, s16 = jax.jit(p32.sample), jax.jit(p16.sample)

    def stats(a, b, prefix=""):
        dev = np.abs(a - b)
        return {
            prefix + "max": float(dev.max()),
            prefix + "p99": float(np.quantile(dev, 0.99)),
            prefix + "mean": float(dev.mean()),
            prefix + "chunks_over_0_1": int((dev.reshape(batch, -1).max(1) > 0.1).sum()),
        }

    rows = []
    for obs_name, obs in obs_sets.items():
        for inj, d in (("none", None), ("delta", delta)):
            a32 = np.asarray(s32(policy.params, obs, z, d))
            a16 = np.asarray(s16(policy.params, obs, z, d))
            ref = np.asarray(s32(policy.params, obs, z_ref, d))
            rows.append(dict(obs=obs_name, injection=inj, **stats(a16, a32), **stats(ref, a32, "ref_")))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="lift_mjx,can_mjx,square_mjx", help="comma list of shipped tasks")
    parser.add_argument("--kinds", default="diffusion,flow", help="comma list of generator kinds")
    parser.add_argument("--batch", type=int, default=128, help="chunks per set (>= 1)")
    parser.add_argument("--json", default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    if args.batch < 1:
        parser.error("--batch must be >= 1")
    from dlsrl_jax import generator

    print(
        f"backend {jax.default_backend()} ({jax.devices()[0].device_kind}), jax {jax.__version__}, batch {args.batch}"
    )
    print(
        f"{'policy':<22}{'obs':<12}{'inject':<8}{'max':>8}{'p99':>9}{'mean':>10}{'chunks>0.1':>12}"
        f"   | fp32, z + 1e-3 noise: {'max':>7}{'mean':>10}{'chunks>0.1':>12}"
    )
    results = []
    for env_name in args.envs.split(","):
        reset_obs = reset_observations(env_name, args.batch)
        for kind in args.kinds.split(","):
            policy = generator.load(env_name, kind)
            for row in deviations(policy, observation_sets(reset_obs, policy, args.batch), args.batch):
                row = dict(env=env_name, kind=kind, **row)
                results.append(row)
                print(
                    f"{env_name + ' ' + kind:<22}{row['obs']:<12}{row['injection']:<8}{row['max']:>8.4f}"
                    f"{row['p99']:>9.4f}{row['mean']:>10.5f}{row['chunks_over_0_1']:>12}   |"
                    f"{'':>23}{row['ref_max']:>7.4f}{row['ref_mean']:>10.5f}{row['ref_chunks_over_0_1']:>12}",
                    flush=True,
                )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
