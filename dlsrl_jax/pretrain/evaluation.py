"""The frozen policy's evaluation (z ~ N(0, I), no injection) on seeded episodes, and when to probe it.

Probes evaluate the EMA policy during training; training stops once a probe lands in the
recipe's target band (`band_distance` ranks them).
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from configs.pretrain import PretrainRecipe
from dlsrl_jax.generator.policy import FrozenPolicy


def make_evaluator(policy: FrozenPolicy, env, batch_size: int, peaks=None, noise=None):
    """A jitted fn(params, key, noise_scale=1) -> (success (B,), episode_length (B,), peaks (B, K)).

    Each chunk: z ~ s N(0, I) (s = noise_scale, 1 unless the noise
    sensitivity is measured; `noise`, an optional fn(key, shape) -> z, replaces
    N(0, I), e.g. the noise an untrained actor draws), a = G_phi(o, z) (no injection), all H actions
    executed, then re-plan. An episode succeeds if any step's success
    predicate held before the episode ended; its length is the number of
    control steps until done (success or `max_episode_steps`). `peaks`, an
    optional fn(batched env state) -> (B, K), gives per-step statistics whose
    maximum over each episode's steps is returned (K = 0 without it), e.g. the
    object's angular speed.
    """
    horizon, action_dim = policy.horizon, policy.action_dim
    num_chunks = math.ceil(env.max_episode_steps / horizon)
    reset = jax.vmap(env.reset)
    step = jax.vmap(env.step)
    peaks = peaks or (lambda state: jnp.zeros((batch_size, 0)))
    noise = noise or jax.random.normal

    @jax.jit
    def evaluate(params, key, noise_scale=1.0):
        k_reset, k_noise = jax.random.split(key)
        state = reset(jax.random.split(k_reset, batch_size))
        done = jnp.zeros((batch_size,), bool)
        success = jnp.zeros((batch_size,), bool)
        length = jnp.zeros((batch_size,), jnp.int32)
        peak = jnp.full_like(peaks(state), -jnp.inf)

        def chunk_step(carry, chunk_key):
            state = carry[0]
            z = noise_scale * noise(chunk_key, (batch_size, horizon, action_dim))
            actions = policy.sample(params, state.obs, z)

            def env_step(carry, action):
                state, done, success, length, peak = carry
                state = step(state, action)
                length = length + (~done).astype(jnp.int32)
                success = success | ((state.metrics["success"] > 0) & ~done)
                peak = jnp.where(done[:, None], peak, jnp.maximum(peak, peaks(state)))
                done = done | (state.done > 0)
                return (state, done, success, length, peak), None

            carry, _ = jax.lax.scan(env_step, carry, jnp.swapaxes(actions, 0, 1))
            return carry, None

        (_, _, success, length, peak), _ = jax.lax.scan(
            chunk_step, (state, done, success, length, peak), jax.random.split(k_noise, num_chunks)
        )
        return success, length, peak

    return evaluate


def episode_evaluator(
    policy: FrozenPolicy, env_name: str, num_episodes: int, batch_size: int = 200, progress: bool = True, noise=None
):
    """fn(params, seed, noise_scale=1) -> {success_rate, mean_episode_length, ...} over `num_episodes`.

    Compiled once (params are an argument), so probes during training and the
    final evaluation reuse the same program. `noise`: make_evaluator's.
    """
    import envs  # late: MJX is heavy

    if num_episodes < 1:
        raise ValueError(f"num_episodes={num_episodes} must be >= 1.")
    env = envs.make(env_name)
    if env.observation_size != policy.obs_dim:
        raise ValueError(
            f"{env_name} observations have {env.observation_size} dims; the policy expects {policy.obs_dim}."
        )
    batch_size = max(1, min(batch_size, num_episodes))
    num_batches = math.ceil(num_episodes / batch_size)
    evaluate = make_evaluator(policy, env, batch_size, noise=noise)

    def run(params, seed: int, noise_scale: float = 1.0) -> dict:
        keys = jax.random.split(jax.random.PRNGKey(seed), num_batches)
        successes, lengths = [], []
        t0 = time.time()
        for k in tqdm(keys, desc=f"eval {env_name}", disable=not progress, dynamic_ncols=True, leave=False):
            success, length, _ = evaluate(params, k, noise_scale)
            successes.append(np.asarray(success))
            lengths.append(np.asarray(length))
        success = np.concatenate(successes)[:num_episodes]
        length = np.concatenate(lengths)[:num_episodes]
        return {
            "episodes": int(num_episodes),
            "seed": int(seed),
            "success_rate": float(success.mean()),
            "mean_episode_length": float(length.mean()),
            "max_episode_steps": int(env.max_episode_steps),
            "eval_seconds": round(time.time() - t0, 1),
        }

    return run


def probe_schedule(recipe: PretrainRecipe) -> list[int]:
    """Steps after which to probe: probe_first, doubling up to probe_every, then every probe_every.

    Early probes are dense because an easy task (Lift) can pass its whole
    target band within a few hundred steps.
    """
    if recipe.probe_every <= 0:
        return []
    steps = set(range(recipe.probe_every, recipe.steps, recipe.probe_every))
    first = recipe.probe_first
    while 0 < first < min(recipe.probe_every, recipe.steps):
        steps.add(first)
        first *= 2
    return sorted(steps)


def band_distance(success: float, band: tuple[float, float]) -> tuple[float, float]:
    """Sort key of a probe: distance to the target band, then to its centre."""
    lo, hi = band
    outside = max(lo - success, success - hi, 0.0)
    return outside, abs(success - (lo + hi) / 2)
