"""DPPO's denoising MDP (Ren et al. 2025, Sec. 4; irom-princeton/dppo): DDPM steps as Gaussian policies.

The base policy's DDPM chain over its T train steps, k = T-1 .. 0, from
x_T ~ N(0, I):

    x0^ = clip((x_k - sqrt(1 - abar_k) eps(x_k, o, k)) / sqrt(abar_k), -1, 1)
    mu_k = c0_k x0^ + c1_k x_k            (the DDPM posterior mean)
    x_{k-1} = mu_k + max(sigma_k, s_min) clip(n, -c, c),   n ~ N(0, I)

with sigma_k the posterior std (at k = 0 the std of k = 1, as DDPM's clipped
log-variance), s_min = `min_std` and c = `noise_clip`. The last K' steps
(k < K') use the fine-tuned denoiser theta (the agent's copy of the base
params); the earlier T - K' steps keep the frozen base denoiser phi, so they
are part of the environment and get no gradient. Each fine-tuned step is one
action of the denoising MDP with Gaussian log-probability
log N(x_{k-1}; mu_theta(x_k, o, k), max(sigma_k, s_min)^2) (the std floor
also in the log-probability, DPPO's `min_logprob_denoising_std`).

A chain is stored as (B, K'+1, H, d_a): the input of the first fine-tuned
step, then the output of each fine-tuned step (the last is the action chunk).
Everything is in the normalised action space of the generator.
"""

from __future__ import annotations

import dataclasses
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np

from dlsrl_jax.generator.diffusion import cosine_alphas_cumprod
from dlsrl_jax.generator.transformer import Params, TransformerConfig, transformer_apply

EVAL_MIN_STD = 1e-3  # DPPO's evaluation ("deterministic") sampler: the schedule's std, floored here


@dataclasses.dataclass(frozen=True)
class DenoisingMDP:
    """Static description of the chain DPPO fine-tunes."""

    net: TransformerConfig
    num_train_steps: int  # T
    ft_steps: int  # K'
    min_std: float  # s_min, sampling and log-probabilities
    noise_clip: float  # c, in std units

    def __post_init__(self):
        if not 1 <= self.ft_steps <= self.num_train_steps:
            raise ValueError(
                f"dppo_ft_steps={self.ft_steps}: the base policy has {self.num_train_steps} "
                f"DDPM steps; allowed: 1 .. {self.num_train_steps}"
            )


def ddpm_schedule(num_train_steps: int) -> dict[str, np.ndarray]:
    """Per-step constants (float64 numpy, static) of the DDPM posterior q(x_{k-1} | x_k, x_0)."""
    abar = cosine_alphas_cumprod(num_train_steps)
    abar_prev = np.concatenate([[1.0], abar[:-1]])
    beta = 1.0 - abar / abar_prev
    var = beta * (1.0 - abar_prev) / (1.0 - abar)
    var_clipped = np.concatenate([var[1:2], var[1:]])  # k = 0 has variance 0; DDPM clips it
    return dict(
        sqrt_abar=np.sqrt(abar),
        sqrt_one_minus_abar=np.sqrt(1.0 - abar),
        c0=np.sqrt(abar_prev) * beta / (1.0 - abar),
        c1=np.sqrt(1.0 - beta) * (1.0 - abar_prev) / (1.0 - abar),
        std=np.sqrt(var_clipped),
    )


def _const(mdp: DenoisingMDP, name: str, k: jax.Array) -> jax.Array:
    """Schedule constant `name` at steps k (B,), shaped (B, 1, 1) for broadcasting."""
    return jnp.asarray(ddpm_schedule(mdp.num_train_steps)[name], jnp.float32)[k][:, None, None]


def step_mean(net_params: Params, mdp: DenoisingMDP, obs_n: jax.Array, x: jax.Array, k: jax.Array) -> jax.Array:
    """mu(x_k, o, k) of one DDPM step for every row (obs_n normalised, k (B,) int32)."""
    eps = transformer_apply(net_params, mdp.net, obs_n, x, k.astype(jnp.float32))
    x0 = (x - _const(mdp, "sqrt_one_minus_abar", k) * eps) / _const(mdp, "sqrt_abar", k)
    x0 = jnp.clip(x0, -1.0, 1.0)
    return _const(mdp, "c0", k) * x0 + _const(mdp, "c1", k) * x


def step_std(mdp: DenoisingMDP, k: jax.Array, floor: float) -> jax.Array:
    """max(sigma_k, floor), (B, 1, 1)."""
    return jnp.maximum(_const(mdp, "std", k), floor)


def _run_steps(net_params, mdp: DenoisingMDP, obs_n, x, steps: np.ndarray, noise, floor: float, noiseless_last: bool):
    """DDPM steps `steps` (static, descending) from x; returns (x, every step's output)."""
    batch = obs_n.shape[0]

    def one(x, inputs):
        k, n = inputs
        kb = jnp.full((batch,), k, jnp.int32)
        std = step_std(mdp, kb, floor)
        if noiseless_last:
            std = jnp.where(k == 0, 0.0, std)
        x = step_mean(net_params, mdp, obs_n, x, kb) + std * n
        return x, x

    return jax.lax.scan(one, x, (jnp.asarray(steps, jnp.int32), noise))


def sample_chain(
    base_net: Params,
    ft_net: Params,
    mdp: DenoisingMDP,
    obs_n: jax.Array,
    key,
    floor: float | None = None,
    noiseless_last: bool = False,
):
    """(action chunk x_0 (B, H, d_a), chain (B, K'+1, H, d_a)): frozen steps by phi, the last K' by theta.

    floor: the std floor (default mdp.min_std, the training sampler); DPPO's evaluation
    sampler is floor=EVAL_MIN_STD with noiseless_last=True.
    """
    floor = mdp.min_std if floor is None else floor
    batch, t, kf = obs_n.shape[0], mdp.num_train_steps, mdp.ft_steps
    shape = (batch, mdp.net.horizon, mdp.net.action_dim)
    k_init, k_noise = jax.random.split(key)
    noise = jnp.clip(jax.random.normal(k_noise, (t,) + shape), -mdp.noise_clip, mdp.noise_clip)
    x = jax.random.normal(k_init, shape)
    x, _ = _run_steps(
        jax.lax.stop_gradient(base_net),
        mdp,
        obs_n,
        x,
        np.arange(t - 1, kf - 1, -1),
        noise[: t - kf],
        floor,
        noiseless_last,
    )
    x_last, outputs = _run_steps(
        ft_net, mdp, obs_n, x, np.arange(kf - 1, -1, -1), noise[t - kf :], floor, noiseless_last
    )
    chain = jnp.concatenate([x[None], outputs], axis=0)
    return x_last, jnp.swapaxes(chain, 0, 1)


def chain_logprobs(ft_net: Params, mdp: DenoisingMDP, obs_n: jax.Array, chain: jax.Array) -> jax.Array:
    """Per-element log N(x_{k-1}; mu_theta(x_k, o, k), max(sigma_k, s_min)^2): (B, K', H, d_a).

    Row j is the j-th fine-tuned step (k = K'-1-j). One batched denoiser call over B x K'.
    """
    batch, kf = obs_n.shape[0], mdp.ft_steps
    chex.assert_shape(chain, (batch, kf + 1, mdp.net.horizon, mdp.net.action_dim))
    prev = chain[:, :-1].reshape((batch * kf,) + chain.shape[2:])
    nxt = chain[:, 1:].reshape(prev.shape)
    k = jnp.tile(jnp.arange(kf - 1, -1, -1, dtype=jnp.int32), batch)
    mean = step_mean(ft_net, mdp, jnp.repeat(obs_n, kf, axis=0), prev, k)
    std = step_std(mdp, k, mdp.min_std)
    logp = -0.5 * jnp.square((nxt - mean) / std) - jnp.log(std) - 0.5 * math.log(2.0 * math.pi)
    return logp.reshape(chain[:, 1:].shape)
