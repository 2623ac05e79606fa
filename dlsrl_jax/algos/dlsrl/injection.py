"""How the representation latent u reaches the frozen generator: f = A_omega(u) (Eq. 5), delta (Eq. 8), a = G_phi(o, z, delta) (Eq. 6).

delta is added to the frozen generator's action-token hidden states after the injected
blocks (H~ = H + delta, Eq. 8; generator/transformer.py adds it). `delta_rows` is its one
formula, for both adapters; `scheduled_scale` is the injection scale it is taken at now,
from the run's clock; every caller (collection, updates, evaluation, diagnostics) goes
through the two. `lambda_inj` (Hparams) is always the configured value.

Two adapters, chosen by `--adapter`:

plain (the paper's text, Eq. 8): delta = lambda * f with f = A_omega(u), the same delta after
  every selected block at every denoising step; Q_lat(o, z, f) reads f. lambda is lambda_inj,
  or lambda_inj at its ramp over updates (`--inj-ramp-updates`, ramped_scale).

published (the default; the authors' code, xianchaoxiu/DLSRL `official_dp_adapter.py` and
  `cfg/robomimic/dlsrl_*_transformer.yaml`): the actor outputs a control code u (16-d) and a
  gate code g (1-d) beside the noise, and

      delta = s(t) * gate(g) * tanh(feature_scale * A_omega(u))
      gate(g) = gate_max * sigmoid(gate_logit_scale * g + gate_logit_bias)
      s(t) = lambda_inj * schedule(t)   (lambda_inj is the configs' `injection_scale`)

  schedule(t) is 0 for the first `warmup` chunk transitions, then rises linearly to 1 over
  `ramp` more; t is SB3's num_timesteps, the online chunk transitions of all training envs
  together counted from the first update (the authors' code writes the initial rollouts
  straight into the replay buffer and then starts `learn()` at num_timesteps 0;
  `schedule_transitions`). So |delta| <= lambda_inj * gate_max per feature: the paper's
  lambda_inj = 0.03 is a delta of at most 0.006, and about 5e-4 at a gate code of 0. The
  actor's loss adds four penalties (on the bounded feature, the gate and both codes) and
  scales the gradient of the adapter codes by `gradient_scale`; the latent critic reads the
  delta, or the codes, scaled (`critic_input`; docs/training.md says which and why).

What the public code leaves unread (its trainer ships only as a zip) is our reading, marked
"inferred" in docs/training.md: the gate formula, that feature_scale multiplies before the
tanh, what the penalties average over, and what critic_effect_scale multiplies.

The generator's params are an argument and pass through stop_gradient: gradients reach
delta (and so omega), never phi.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from configs.train import TrainConfig
from dlsrl_jax.algos.dlsrl.latents import Latents, concat_latents
from dlsrl_jax.algos.dlsrl.networks import GATE_DIM, AdapterSpec, AgentSpec, mapper_net
from dlsrl_jax.algos.hparams import Hparams

# ----------------------------------------------------------------------------
# The published adapter's parts
# ----------------------------------------------------------------------------


def gate(adapter: AdapterSpec, gate_code: jax.Array) -> jax.Array:
    """gate(g) = gate_max * sigmoid(gate_logit_scale * g + gate_logit_bias), in [0, gate_max].

    g = 0 gives 0.2 sigmoid(-2.5) = 0.015; g = -1 (the initial rollouts' code) about 1e-4.
    """
    return adapter.gate_max * jax.nn.sigmoid(adapter.gate_logit_scale * gate_code + adapter.gate_logit_bias)


def bounded_feature(adapter: AdapterSpec, f: jax.Array) -> jax.Array:
    """tanh(feature_scale * f), in (-1, 1)."""
    return jnp.tanh(adapter.feature_scale * f)


def penalties(adapter: AdapterSpec, f: jax.Array, u: jax.Array, gate_code: jax.Array) -> jax.Array:
    """The actor loss's adapter penalties (means over the batch and each term's dims; inferred).

    l2 * tanh(feature_scale f)^2 + gate_l1 * gate(g) + control_l2 * u^2 + gate_code_l2 * g^2:
    each pulls its quantity towards 0, i.e. towards the frozen policy.
    """
    return (
        adapter.l2 * jnp.mean(jnp.square(bounded_feature(adapter, f)))
        + adapter.gate_l1 * jnp.mean(gate(adapter, gate_code))
        + adapter.control_l2 * jnp.mean(jnp.square(u))
        + adapter.gate_code_l2 * jnp.mean(jnp.square(gate_code))
    )


def scale_gradient(x: jax.Array, scale: float) -> jax.Array:
    """x in the forward pass; its gradient multiplied by `scale` in the backward pass."""
    if scale == 1.0:
        return x
    return scale * x + (1.0 - scale) * jax.lax.stop_gradient(x)


# ----------------------------------------------------------------------------
# The injection scale now
# ----------------------------------------------------------------------------


def schedule(adapter: AdapterSpec, transitions: jax.Array) -> jax.Array:
    """0 during the warm-up, then a linear ramp to 1 over `ramp` chunk transitions (1 if ramp is 0).

    `transitions` is the schedule's t (schedule_transitions).
    """
    t = jnp.asarray(transitions, jnp.float32) - adapter.warmup
    if adapter.ramp <= 0:
        return jnp.where(t >= 0, 1.0, 0.0)
    return jnp.clip(t / adapter.ramp, 0.0, 1.0)


def schedule_transitions(
    adapter: AdapterSpec, iteration: jax.Array, num_envs: int, initial_rollout_iterations: int
) -> jax.Array:
    """The schedule's t after `iteration` vectorised chunk steps of `num_envs` training envs.

    "first_update" (the authors' code): the online chunk transitions, max(iteration - initial
    rollout iterations, 0) x num_envs, as SB3's num_timesteps counts them once `learn()` starts
    after the initial rollouts. The loop reads the iteration counter before it increments it
    when acting (dlsrl_jax/loop.py `_collector`) and after when updating, so the first online
    iteration's chunk is chosen at t = 0 and its updates see t = num_envs, as SB3's first
    action and first update do. "start": every chunk transition since step 0, the initial
    rollouts included (iteration x num_envs).
    """
    if adapter.schedule_origin == "start":
        return iteration * num_envs
    return jnp.maximum(iteration - initial_rollout_iterations, 0) * num_envs


def schedule_at(
    adapter: AdapterSpec, iteration: jax.Array, num_envs: int, initial_rollout_iterations: int
) -> jax.Array:
    """schedule(t) after `iteration` vectorised chunk steps (schedule_transitions)."""
    return schedule(adapter, schedule_transitions(adapter, iteration, num_envs, initial_rollout_iterations))


def ramped_scale(hp: Hparams, updates: jax.Array, actor_delay_updates: int) -> jax.Array:
    """The plain adapter's scale after `updates` updates: lambda_inj under the injection ramp.

    With hp.inj_ramp_updates = R > 0 the scale rises linearly from 0 to lambda_inj
    over the R updates that follow the actor's first (after the critic-only warm-up
    of `actor_delay_updates`), as DLSRL's public Can runs schedule it; R = 0 is the
    constant lambda_inj of Eq. 8.
    """
    ramp = jnp.maximum(hp.inj_ramp_updates, 1.0)
    frac = jnp.clip((updates - actor_delay_updates) / ramp, 0.0, 1.0)
    return hp.lambda_inj * jnp.where(hp.inj_ramp_updates > 0, frac, 1.0)


def scheduled_scale(spec: AgentSpec, hp: Hparams, iteration: jax.Array, updates: jax.Array) -> jax.Array:
    """The injection scale now (the `scale_now` of every function below), at a state's counters.

    published: s(t) = lambda_inj * schedule(t), t counted from the iterations done
    (schedule_transitions: by default the online chunk transitions since the initial rollouts);
    plain: lambda_inj at its ramp over updates (ramped_scale; constant without one).
    """
    if spec.published:
        return hp.lambda_inj * schedule_at(spec.adapter, iteration, spec.num_envs, spec.initial_rollout_iterations)
    return ramped_scale(hp, updates, spec.actor_delay_updates)


# ----------------------------------------------------------------------------
# f, delta and the decode
# ----------------------------------------------------------------------------


def adapter_features(spec: AgentSpec, mapper_params, u: jax.Array) -> jax.Array:
    """f = A_omega(u) in its compact form (B, f_size) (Eq. 5).

    f_size is d_h (one row shared by the N_a action tokens) or N_a * d_h (one row
    per token, `per_token_features=True`). With `mapper_bound="tanh"` f is
    bounded to [-1, 1], so |delta| <= lambda_inj: Adam moves the small-init head by
    about lr per step whatever the gradient scale, so an unbounded f can grow fast
    while Q_lat's f-gradient is still extrapolation. "none" is the paper's f. The
    published adapter bounds f inside its delta (bounded_feature).
    """
    chex.assert_shape(u, (None, spec.u_dim))
    f = mapper_net(spec).apply(mapper_params, u)
    if spec.published:
        return f
    return jnp.tanh(f) if spec.mapper_bound == "tanh" else f


def delta_rows(spec: AgentSpec, f: jax.Array, scale_now, gate_code: jax.Array | None = None) -> jax.Array:
    """delta in f's compact form (B, f_size): the injection's formula, for both adapters.

    plain: scale_now * f (Eq. 8); published: scale_now * gate(g) * tanh(feature_scale f).
    """
    if spec.published:
        chex.assert_shape(gate_code, (f.shape[0], GATE_DIM))
        return scale_now * gate(spec.adapter, gate_code) * bounded_feature(spec.adapter, f)
    return scale_now * f


def on_action_tokens(spec: AgentSpec, rows: jax.Array) -> jax.Array:
    """Compact rows (B, f_size) on the N_a action tokens: (B, N_a, d_h), one row shared or one per token."""
    b = rows.shape[0]
    tokens = spec.num_action_tokens if spec.per_token_features else 1
    return jnp.broadcast_to(rows.reshape(b, tokens, spec.token_width), (b, spec.num_action_tokens, spec.token_width))


def injection_delta(spec: AgentSpec, f: jax.Array, scale_now, gate_code: jax.Array | None = None) -> jax.Array:
    """delta as the generator adds it: (B, N_a, d_h) (delta_rows on the action tokens)."""
    return on_action_tokens(spec, delta_rows(spec, f, scale_now, gate_code))


def latent_delta(spec: AgentSpec, mapper_params, latents: Latents, scale_now) -> jax.Array | None:
    """delta (B, N_a, d_h) of a draw's adapter codes, f = A_omega(u) and g, at the scale now; None without u."""
    if latents.u is None:
        return None
    return injection_delta(spec, adapter_features(spec, mapper_params, latents.u), scale_now, latents.g)


def latent_adapter_input(spec: AgentSpec, lat: Latents, f: jax.Array, scale_now) -> jax.Array:
    """The adapter's part of Q_lat's input: f (plain), or the published adapter's, scaled to order 1.

    Published (inferred: scaled by critic_effect_scale), `critic_input` "codes":
    critic_effect_scale * s(t) * [u, g] (0.6 for Lift at s = 0.03, 3 for Can): the codes the
    actor chooses, weighted by how much they can move the generator now, so they read as zeros
    while the schedule holds the adapter off; "features": critic_effect_scale * delta (the
    paper's f, in the published adapter's units).
    """
    if not spec.published:
        return f
    if spec.adapter.critic_input == "codes":
        return spec.adapter.critic_effect_scale * scale_now * jnp.concatenate([lat.u, lat.g], axis=-1)
    return spec.adapter.critic_effect_scale * delta_rows(spec, f, scale_now, lat.g)


def latent_critic_input(spec: AgentSpec, mapper_params, lat: Latents, scale_now) -> jax.Array:
    """Q_lat's adapter input of a draw's codes: latent_adapter_input of f = A_omega(u), at the scale now."""
    return latent_adapter_input(spec, lat, adapter_features(spec, mapper_params, lat.u), scale_now)


def actor_adapter_terms(spec: AgentSpec, mapper_params, lat: Latents, scale_now):
    """(latents, Q_lat's adapter input, adapter penalty or None) of the actor's own draw (Eq. 10's adapter terms).

    With the published adapter the codes' gradient is scaled (DLSRL's gradient_scale), Q_lat
    reads the scaled codes and the adapter's penalties join the loss; plain: f = A(u).
    """
    if spec.published:
        lat = lat.replace(
            u=scale_gradient(lat.u, spec.adapter.gradient_scale),
            g=scale_gradient(lat.g, spec.adapter.gradient_scale),
        )
        f = adapter_features(spec, mapper_params, lat.u)
        return (
            lat,
            latent_adapter_input(spec, lat, f, scale_now),
            penalties(spec.adapter, f, lat.u, lat.g),
        )
    if spec.learns_u:
        return lat, adapter_features(spec, mapper_params, lat.u), None
    return lat, None, None


def inject_mask_from(cfg: TrainConfig, policy) -> jax.Array | None:
    """(num_blocks,) float mask of the blocks after which delta is added; None = all."""
    blocks = cfg.injected_blocks()
    if blocks is None:
        return None
    if max(blocks) >= policy.num_blocks:
        raise ValueError(f"--inject-blocks={cfg.inject_blocks!r}: indices must be in [0, {policy.num_blocks})")
    return jnp.asarray([1.0 if i in blocks else 0.0 for i in range(policy.num_blocks)], jnp.float32)


def generate_actions(
    spec: AgentSpec, policy, gen_params, mapper_params, scale_now, obs: jax.Array, latents: Latents, inject_mask
) -> jax.Array:
    """a = G_phi(o, z, delta) (Eq. 6) with delta = latent_delta at the scale now; no injection without u.

    The generator's params pass through stop_gradient: phi is frozen, gradients
    may reach delta (and so omega) but never phi.
    """
    frozen = jax.lax.stop_gradient(gen_params)
    delta = latent_delta(spec, mapper_params, latents, scale_now)
    actions = policy.sample(frozen, obs, latents.z, delta, inject_mask)
    chex.assert_shape(actions, (obs.shape[0],) + spec.z_shape)
    return actions


def joint_decode(
    spec: AgentSpec,
    policy,
    gen_params,
    mapper_params,
    scale_now,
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
        scale_now,
        jnp.concatenate([obs_a, obs_b], axis=0),
        concat_latents(lat_a, lat_b),
        inject_mask,
    )
    return actions[:n], actions[n:]
