"""The injection: f = A_omega(u) (Eq. 5), delta (Eq. 8) and a = G_phi(o, z, delta) (Eq. 6).

delta is added to the frozen generator's action-token hidden states after the
injected blocks (H~ = H + delta, Eq. 8); its scale lambda_inj may follow a schedule
(injection_scale). The generator's params are an argument and pass through
stop_gradient: gradients reach delta (and so omega), never phi.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax import adapter as adapter_lib
from dlsrl_jax.algos.dlsrl.latents import Latents, concat_latents
from dlsrl_jax.algos.dlsrl.networks import mapper_net
from dlsrl_jax.algos.dlsrl.spec import AgentSpec
from dlsrl_jax.algos.hparams import Hparams


def adapter_features(spec: AgentSpec, mapper_params, u: jax.Array) -> jax.Array:
    """f = A_omega(u) in its compact form (B, f_size) (Eq. 5).

    f_size is d_h (one row shared by the N_a action tokens) or N_a * d_h (one row
    per token, `per_token_features=True`). With `mapper_bound="tanh"` f is
    bounded to [-1, 1], so |delta| <= lambda_inj: Adam moves the small-init head by
    about lr per step whatever the gradient scale, so an unbounded f can grow fast
    while Q_lat's f-gradient is still extrapolation. "none" is the paper's f.
    """
    chex.assert_shape(u, (None, spec.u_dim))
    f = mapper_net(spec).apply(mapper_params, u)
    if spec.published:  # bounded inside the delta: tanh(feature_scale f) (dlsrl_jax/adapter.py)
        return f
    return jnp.tanh(f) if spec.mapper_bound == "tanh" else f


def injection_scale(hp: Hparams, updates: jax.Array, actor_delay_updates: int) -> jax.Array:
    """lambda_inj after `updates` updates, under the injection ramp (Eq. 8's scale).

    With hp.inj_ramp_updates = R > 0 the scale rises linearly from 0 to lambda_inj
    over the R updates that follow the actor's first (after the critic-only warm-up
    of `actor_delay_updates`), as DLSRL's public Can runs schedule it; R = 0 is the
    constant lambda_inj of Eq. 8.
    """
    ramp = jnp.maximum(hp.inj_ramp_updates, 1.0)
    frac = jnp.clip((updates - actor_delay_updates) / ramp, 0.0, 1.0)
    return hp.lambda_inj * jnp.where(hp.inj_ramp_updates > 0, frac, 1.0)


def with_injection_scale(hp: Hparams, updates: jax.Array, actor_delay_updates: int) -> Hparams:
    """hp whose lambda_inj is the ramped scale at `updates` (every use of lambda_inj reads it)."""
    return hp.replace(lambda_inj=injection_scale(hp, updates, actor_delay_updates))


def injection_delta(spec: AgentSpec, f_compact: jax.Array, lambda_inj, gate_code=None) -> jax.Array:
    """delta broadcast to the action tokens: (B, N_a, d_h).

    plain: lambda_inj * f (Eq. 8); published: s * gate(g) * tanh(feature_scale f) with s =
    lambda_inj at its scheduled value (dlsrl_jax/adapter.py).
    """
    b = f_compact.shape[0]
    tokens = spec.num_action_tokens if spec.per_token_features else 1
    if spec.published:
        chex.assert_shape(gate_code, (b, adapter_lib.GATE_DIM))
        d = adapter_lib.delta(spec.adapter, f_compact, gate_code, lambda_inj).reshape(b, tokens, spec.token_width)
        return jnp.broadcast_to(d, (b, spec.num_action_tokens, spec.token_width))
    f = f_compact.reshape(b, tokens, spec.token_width)
    f = jnp.broadcast_to(f, (b, spec.num_action_tokens, spec.token_width))
    return lambda_inj * f


def latent_adapter_input(spec: AgentSpec, lat: Latents, f_compact: jax.Array, lambda_inj) -> jax.Array:
    """The adapter's part of Q_lat's input: f (plain), or the published adapter's scaled codes / delta."""
    if spec.published:
        return adapter_lib.critic_input(spec.adapter, lat.u, lat.g, f_compact, lambda_inj)
    return f_compact


def generate_actions(
    spec: AgentSpec, policy, gen_params, mapper_params, hp: Hparams, obs: jax.Array, latents: Latents, inject_mask
) -> jax.Array:
    """a = G_phi(o, z, lambda_inj * A_omega(u)) (Eq. 6); no injection without u.

    The generator's params pass through stop_gradient: phi is frozen, gradients
    may reach delta (and so omega) but never phi.
    """
    frozen = jax.lax.stop_gradient(gen_params)
    delta = None
    if latents.u is not None:
        delta = injection_delta(spec, adapter_features(spec, mapper_params, latents.u), hp.lambda_inj, latents.g)
    actions = policy.sample(frozen, obs, latents.z, delta, inject_mask)
    chex.assert_shape(actions, (obs.shape[0],) + spec.z_shape)
    return actions


def joint_decode(
    spec: AgentSpec,
    policy,
    gen_params,
    mapper_params,
    hp: Hparams,
    obs_a,
    lat_a: Latents,
    obs_b,
    lat_b: Latents,
    inject_mask,
) -> tuple[jax.Array, jax.Array]:
    """Decode two batches in one generator call (the TD target's a' and distillation's a^).

    Both use the mapper of the current step (a constant: no gradient); concatenating them
    halves the number of (small, on CPU overhead-bound) generator calls per update.
    """
    n = obs_a.shape[0]
    actions = generate_actions(
        spec,
        policy,
        gen_params,
        jax.lax.stop_gradient(mapper_params),
        hp,
        jnp.concatenate([obs_a, obs_b], axis=0),
        concat_latents(lat_a, lat_b),
        inject_mask,
    )
    return actions[:n], actions[n:]
