"""Diffusion generator: DDPM training (epsilon prediction), DDIM sampling (eta = 0).

Noise schedule: the cosine schedule of Nichol & Dhariwal (2021) ("squaredcos_cap_v2"
in Diffusion Policy), betas clipped at 0.999, over `num_train_steps` (20 by
default as DSRL/DLSRL use for Lift and Can; 100 for Square).

DDIM with eta = 0 is a deterministic map from z = x_T to the action chunk x_0.
Its K sampling steps use the train steps spaced evenly from T-1 down to 0
("trailing" spacing, so the first step starts at the noisiest level); after
each model call the predicted x_0 is clipped to [-1, 1] (the normalised
action range), as DSRL does, and the last step returns that clipped x_0.
All arrays here live in the normalised action space.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np

from dlsrl_jax.generator.transformer import Params, TransformerConfig, transformer_apply


def cosine_alphas_cumprod(num_train_steps: int, s: float = 0.008) -> np.ndarray:
    """alpha_bar_k for k = 0..T-1 from the cosine schedule (float64 numpy, static)."""
    steps = np.arange(num_train_steps + 1, dtype=np.float64) / num_train_steps

    def f(u):
        return np.cos((u + s) / (1 + s) * math.pi / 2) ** 2

    betas = np.clip(1.0 - f(steps[1:]) / f(steps[:-1]), 0.0, 0.999)
    return np.cumprod(1.0 - betas)


def ddim_timesteps(num_train_steps: int, num_sample_steps: int) -> np.ndarray:
    """K train-step indices from T-1 down to 0, evenly spaced (int, static)."""
    if not 1 <= num_sample_steps <= num_train_steps:
        raise ValueError(f"num_sample_steps={num_sample_steps} must be in [1, num_train_steps={num_train_steps}].")
    return np.round(np.linspace(num_train_steps - 1, 0, num_sample_steps)).astype(np.int32)


def diffusion_loss(
    net_params: Params,
    cfg: TransformerConfig,
    num_train_steps: int,
    obs: jax.Array,
    actions: jax.Array,
    key: chex.PRNGKey,
) -> jax.Array:
    """DDPM epsilon-prediction loss, mean squared error over the batch.

    obs: normalised (B, obs_dim); actions: normalised chunks (B, H, d_a).
    """
    batch = obs.shape[0]
    k_t, k_eps = jax.random.split(key)
    alphas_cumprod = jnp.asarray(cosine_alphas_cumprod(num_train_steps), jnp.float32)
    t = jax.random.randint(k_t, (batch,), 0, num_train_steps)
    eps = jax.random.normal(k_eps, actions.shape, jnp.float32)
    abar = alphas_cumprod[t][:, None, None]
    x_t = jnp.sqrt(abar) * actions + jnp.sqrt(1.0 - abar) * eps
    eps_pred = transformer_apply(net_params, cfg, obs, x_t, t.astype(jnp.float32))
    return jnp.mean(jnp.square(eps_pred - eps))


def ddim_sample(
    net_params: Params,
    cfg: TransformerConfig,
    num_train_steps: int,
    num_sample_steps: int,
    obs: jax.Array,
    z: jax.Array,
    delta: jax.Array | None = None,
    inject_mask: jax.Array | None = None,
    *,
    inject: bool = True,
) -> jax.Array:
    """x_0 from x_T = z by K DDIM steps (eta = 0); returns (B, H, d_a) in [-1, 1].

    The same delta (and mask) is injected at every denoising step k (Eq. 8).
    """
    chex.assert_equal_shape([z, jnp.zeros((obs.shape[0], cfg.horizon, cfg.action_dim))])
    alphas_cumprod = cosine_alphas_cumprod(num_train_steps)
    timesteps = ddim_timesteps(num_train_steps, num_sample_steps)
    abar_t = alphas_cumprod[timesteps]
    # alpha_bar of the step we move to; 1.0 after the last step (x_0 itself).
    abar_prev = np.concatenate([alphas_cumprod[timesteps[1:]], [1.0]])
    schedule = (
        jnp.asarray(timesteps, jnp.float32),
        jnp.asarray(abar_t, jnp.float32),
        jnp.asarray(abar_prev, jnp.float32),
    )
    batch = obs.shape[0]

    def ddim_step(x_t, step):
        t, a_t, a_prev = step
        eps = transformer_apply(net_params, cfg, obs, x_t, jnp.full((batch,), t), delta, inject_mask, inject=inject)
        x0 = (x_t - jnp.sqrt(1.0 - a_t) * eps) / jnp.sqrt(a_t)
        x0 = jnp.clip(x0, -1.0, 1.0)
        x_prev = jnp.sqrt(a_prev) * x0 + jnp.sqrt(1.0 - a_prev) * eps
        return x_prev, None

    x0, _ = jax.lax.scan(ddim_step, z.astype(jnp.float32), schedule)
    return x0
