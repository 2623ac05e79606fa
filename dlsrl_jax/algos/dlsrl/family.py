"""The DLSRL family on the interval scaffold: steering the frozen generator through its latents.

dlsrl, dsrl (DSRL-NA), dlsrl_rep, dsrl_sac and base, as one `interface.Algorithm` (the
package's __init__ maps Algorithm 1 onto its modules; docs/training.md the algorithm). Per
iteration (Algorithm 1, lines 4-16): the actor samples (z, u) for the N envs (z ~ N(0, I)
and no injection while the initial random-noise rollouts last), the frozen generator
decodes one chunk per env with delta at the injection scale now, the chunk transitions go
into the replay buffer, and after the random rollouts K = UTD updates follow. Collection,
updates, evaluation and diagnostics all take the scale from injection.scheduled_scale at
the state's counters.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from configs.train import TrainConfig
from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos.dlsrl.injection import (
    adapter_features,
    bounded_feature,
    gate,
    inject_mask_from,
    injection_delta,
    latent_delta,
    scheduled_scale,
)
from dlsrl_jax.algos.dlsrl.latents import actor_latents, prior_latents
from dlsrl_jax.algos.dlsrl.networks import AgentSpec, init_agent, spec_from_config
from dlsrl_jax.algos.dlsrl.update import METRIC_NAMES, replay_updates
from dlsrl_jax.algos.interface import AlgoInit, Algorithm, empty_replay_row, replay_row


def example_row(spec: AgentSpec) -> dict:
    """One replay row (unbatched zeros): a chunk transition, plus z for dsrl_sac."""
    row = empty_replay_row(spec.obs_dim, spec.z_shape)
    if not spec.has_action_critic:
        row["z"] = jnp.zeros(spec.z_shape)
    return row


def scale_of(spec: AgentSpec, state, hp) -> jax.Array:
    """The injection scale now, at a training state's iteration and update counters."""
    return scheduled_scale(spec, hp, state.iteration, state.updates)


def eval_latents(spec: AgentSpec, params, hp, scale_now, base, obs, keys, deterministic: bool):
    """(z (n, H, d_a), delta (n, N_a, d_h) or None), each evaluation episode drawing from its own key.

    base (an unbatched traced bool): the frozen policy's z ~ N(0, I) and no
    injection, instead of the actor's latents (drawn from pi_theta with eval_mode
    "sample", the default; its squashed means with "mean"). One compiled program
    serves both.
    """

    def one(o, k):
        prior = prior_latents(spec, 1, k).z[0]
        if not spec.learns:
            return prior, None
        lat = actor_latents(spec, params.actor, hp, o[None], k, deterministic=deterministic)
        z = jnp.where(base, prior, lat.z[0])
        delta = latent_delta(spec, params.mapper, lat, scale_now)
        return z, (None if delta is None else jnp.where(base, 0.0, delta[0]))

    return jax.vmap(one)(obs, keys)


def _collection_act(spec, policy, inject_mask, initial_noise_clip: float):
    """act(state, hp, gen_params, obs, keys, in_initial_rollouts): the training envs' chunks.

    In the initial rollouts the base policy acts: z ~ N(0, I) (clipped to
    [-initial_noise_clip, initial_noise_clip] unless 0) and no injection; after them the actor's
    latents, with delta at the injection scale now.
    """

    def act(state, hp, gen_params, obs, keys, in_initial_rollouts):
        k_lat, k_prior = keys
        prior = prior_latents(spec, obs.shape[0], k_prior)
        lat = actor_latents(spec, state.params.actor, hp, obs, k_lat)
        prior_z = jnp.clip(prior.z, -initial_noise_clip, initial_noise_clip) if initial_noise_clip else prior.z
        z = jnp.where(in_initial_rollouts, prior_z, lat.z)
        delta = latent_delta(spec, state.params.mapper, lat, scale_of(spec, state, hp))
        if delta is not None:  # the initial rollouts inject nothing (DLSRL: gate code -1, a gate of 1e-4)
            delta = jnp.where(in_initial_rollouts, 0.0, delta)
        actions = policy.sample(jax.lax.stop_gradient(gen_params), obs, z, delta, inject_mask)
        return actions, ({} if spec.has_action_critic else {"z": z})

    return act


def make(cfg: TrainConfig, env, policy) -> Algorithm:
    """The DLSRL-family algorithm `cfg.algo` for `policy` on `env`."""
    del env
    spec = spec_from_config(cfg, policy)
    inject_mask = inject_mask_from(cfg, policy)
    capacity = replay_lib.round_capacity(cfg.buffer_size, cfg.num_envs)

    def init(key, hp, gen_params):
        del gen_params
        params, opt = init_agent(spec, key, hp)
        return AlgoInit(params, opt, replay_lib.init_buffer(capacity, example_row(spec)))

    def store(state, hp, transition, aux):
        del hp
        return state.replace(buffer=replay_lib.add_rows(state.buffer, {**replay_row(transition), **aux}))

    def diagnostics(state, hp, gen_params):
        """How hard the injection pushes the frozen policy, on a replay minibatch (injection_report)."""
        return injection_report(spec, policy, inject_mask, state, hp, scale_of(spec, state, hp), gen_params)

    def eval_act(state, hp, gen_params, obs, keys, base):
        deterministic = cfg.eval_mode == "mean"
        z, delta = eval_latents(spec, state.params, hp, scale_of(spec, state, hp), base, obs, keys, deterministic)
        return policy.sample(jax.lax.stop_gradient(gen_params), obs, z, delta, inject_mask)

    return Algorithm(
        name=cfg.algo,
        learns=spec.learns,
        makes_updates=spec.learns and cfg.utd > 0,
        metric_names=METRIC_NAMES,
        init=init,
        act=_collection_act(spec, policy, inject_mask, cfg.initial_noise_clip),
        store=store,
        update_due=lambda iteration: iteration >= cfg.initial_rollout_iterations,
        update=replay_updates(spec, policy, inject_mask, cfg.utd, cfg.actor_delay_updates),
        eval_act=eval_act,
        diagnostics=diagnostics if spec.learns else None,
    )


REPORT_BATCH = 256


def injection_report(spec: AgentSpec, policy, inject_mask, state, hp, scale_now, gen_params) -> dict:
    """Per-evaluation diagnostics of the actor's latents and the injection, on a replay minibatch.

    runtime_scale (the injection scale now: s(t), or lambda_inj at its ramp), noise_saturation
    (share of |z| > 0.99 m); with a u branch: delta_rms, feature_norm (|tanh(feature_scale f)|,
    plain: |f|), and per injected block l hidden_rms_block<l>, the RMS of the action-token hidden
    states at the first denoising step (no injection), with delta_to_hidden_rms their ratio;
    published adapter: gate_mean, control_saturation, gate_saturation (share of |code| > 0.99).
    Drawn from a key folded off the state's, so training's random streams are untouched.
    """
    key = jax.random.fold_in(state.key, 0x0DE1)
    k_batch, k_lat = jax.random.split(key)
    obs = replay_lib.sample_rows(state.buffer, k_batch, REPORT_BATCH)["obs"]
    lat = actor_latents(spec, state.params.actor, hp, obs, k_lat)
    saturated = lambda x, bound=1.0: jnp.mean((jnp.abs(x) > 0.99 * bound).astype(jnp.float32))  # noqa: E731
    out = dict(
        runtime_scale=scale_now,
        noise_saturation=saturated(lat.z, hp.noise_magnitude) if spec.learns_z else jnp.zeros(()),
    )
    if not spec.learns_u:
        return out
    f = adapter_features(spec, state.params.mapper, lat.u)
    delta = injection_delta(spec, f, scale_now, lat.g)
    feature = bounded_feature(spec.adapter, f) if spec.published else f
    hidden = policy.action_token_rms(jax.lax.stop_gradient(gen_params), obs, lat.z)
    mask = None if inject_mask is None else np.asarray(inject_mask)  # a constant: indexed on the host
    blocks = [i for i in range(policy.num_blocks) if mask is None or mask[i] > 0]
    delta_rms = jnp.sqrt(jnp.mean(jnp.square(delta)))
    out.update(
        delta_rms=delta_rms,
        feature_norm=jnp.mean(jnp.linalg.norm(feature, axis=-1)),
        delta_to_hidden_rms=delta_rms / jnp.mean(hidden[jnp.asarray(blocks)]),
        **{f"hidden_rms_block{i}": hidden[i] for i in blocks},
    )
    if spec.published:
        out.update(
            gate_mean=jnp.mean(gate(spec.adapter, lat.g)),
            control_saturation=saturated(lat.u),
            gate_saturation=saturated(lat.g),
        )
    return out
