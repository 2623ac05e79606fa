"""The family's losses, one minibatch each: TD target and critic, distillation (Eq. 9), actor (Eq. 10), alpha.

`batch` is a replay minibatch dict: obs (B, o), actions (B, H, d_a), reward (B,),
next_obs (B, o), discount_steps (B,) executed steps k, terminal (B,) 1 if the episode
ended inside the chunk with no bootstrap (dlsrl_jax/loop.py: at the time limit with
episode_end "time_limit", the default; at the first success with "success"), z (B, H, d_a)
for dsrl_sac. `scale_now` is the injection scale of the update (injection.scheduled_scale).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax.algos.dlsrl.injection import actor_adapter_terms, generate_actions, latent_critic_input
from dlsrl_jax.algos.dlsrl.latents import Latents, actor_latents, fixed_latents
from dlsrl_jax.algos.dlsrl.networks import AgentParams, q_act_values, q_lat_values
from dlsrl_jax.algos.dlsrl.spec import AgentSpec
from dlsrl_jax.algos.hparams import Hparams


def td_target_from(
    spec: AgentSpec, params: AgentParams, hp: Hparams, batch, lat_next: Latents, next_actions: jax.Array | None
) -> jax.Array:
    """y = r + (1 - terminal) gamma^(1 or k) [min_i Q_targ_i(o', a') - alpha log pi(z' | o')] (sg).

    The alpha term (log pi, or log pi - log N(0, I) with the prior-KL regulariser)
    is the soft value of SAC and DSRL; with td_regulariser "none" it is left out
    and the regulariser acts through the actor's loss alone (Eq. 10).

    a' = G(o', z', delta(u')) with (z', u') = lat_next from the *current* actor
    (decoded by the caller, batched with the distillation decode). `terminal` is what the
    loop stored (dlsrl_jax/loop.py: done and not truncated): with episode_end "time_limit"
    (the default) the time limit itself, with "success" the first success while the time
    limit bootstraps. The discount is gamma once per chunk (discount_mode "chunk", the
    default) or gamma^k, k the chunk's executed steps ("step").
    """
    next_obs = batch["next_obs"]
    chex.assert_shape([batch["reward"], batch["terminal"], batch["discount_steps"]], (next_obs.shape[0],))
    if spec.has_action_critic:
        q_next = q_act_values(spec, params.q_act_target, next_obs, next_actions)
    else:  # dsrl_sac: the critic's action is the noise itself
        q_next = q_lat_values(spec, params.q_lat_target, next_obs, lat_next.z, None)
    v_next = jnp.min(q_next, axis=0)
    if spec.td_regulariser == "soft":
        v_next = v_next - jnp.exp(params.log_alpha) * lat_next.regulariser(spec)
    # DSRL's learner sees a chunk as one step (gamma per chunk); "step": gamma^k, k executed steps
    per_chunk = hp.discount if spec.discount_per_chunk else jnp.power(hp.discount, batch["discount_steps"])
    bootstrap = (1.0 - batch["terminal"]) * per_chunk
    return jax.lax.stop_gradient(batch["reward"] + bootstrap * v_next)


def td_target(
    spec: AgentSpec, policy, gen_params, params: AgentParams, hp: Hparams, scale_now, batch, key, inject_mask
) -> jax.Array:
    """td_target_from with its own draw of (z', u') ~ pi(o') from `key` and its own decode of a'."""
    lat = actor_latents(spec, params.actor, hp, batch["next_obs"], key)
    next_actions = None
    if spec.has_action_critic:
        next_actions = generate_actions(
            spec,
            policy,
            gen_params,
            jax.lax.stop_gradient(params.mapper),
            scale_now,
            batch["next_obs"],
            lat,
            inject_mask,
        )
    return td_target_from(spec, params, hp, batch, lat, next_actions)


def critic_loss(spec: AgentSpec, critic_params, batch, target: jax.Array) -> jax.Array:
    """TD regression of every ensemble member (sum over members, mean over batch)."""
    if spec.has_action_critic:
        q = q_act_values(spec, critic_params, batch["obs"], batch["actions"])
    else:
        q = q_lat_values(spec, critic_params, batch["obs"], batch["z"], None)
    return jnp.sum(jnp.mean(jnp.square(q - target[None]), axis=1))


def distillation_latents(
    spec: AgentSpec, params: AgentParams, hp: Hparams, scale_now, obs: jax.Array, key
) -> tuple[Latents, jax.Array | None]:
    """Eq. 9's inputs: z^ ~ N(0, I), u^ (and the gate code g^) ~ pi(o), Q_lat's adapter input, all sg.

    Returns (latents, adapter input): f^ = A(u^) for the plain adapter (Q_lat(o, z, f)), the
    published adapter's scaled delta or codes otherwise (injection.latent_critic_input); None
    without u.

    With `hp.distill_actor_fraction` = p > 0 the first round(p B) rows take z^ from
    the actor, z^ ~ pi^z(o), instead of the prior (the paper: p = 0). Q_lat is
    then also fitted where the actor's own noise lies, which N(0, I) covers poorly
    in dim(z) = 28 (a Gaussian's norm concentrates near sqrt(28)): without it the
    actor can move, e.g. shrink its noise, into a region Q_lat only extrapolates.
    """
    chex.assert_shape(obs, (None, spec.obs_dim))
    b = obs.shape[0]
    k_z, k_u = jax.random.split(key)
    z_hat = jax.random.normal(k_z, (b,) + spec.z_shape)
    u_hat = g_hat = None
    if spec.learns_z or spec.learns_u:
        lat = jax.lax.stop_gradient(actor_latents(spec, params.actor, hp, obs, k_u))
        if spec.learns_z:
            from_actor = jnp.arange(b) < jnp.round(hp.distill_actor_fraction * b)
            z_hat = jnp.where(from_actor[:, None, None], lat.z, z_hat)
        if spec.learns_u:
            u_hat, g_hat = lat.u, lat.g
    lat_hat = fixed_latents(z_hat, u_hat, g_hat)
    if not spec.learns_u:
        return lat_hat, None
    return lat_hat, jax.lax.stop_gradient(latent_critic_input(spec, params.mapper, lat_hat, scale_now))


def distillation_target(spec: AgentSpec, q_act_params, obs: jax.Array, a_hat: jax.Array) -> jax.Array:
    """Eq. 9's regression target sg[Q_act(o, a^)]: (E, B), head i for Q_lat's head i (DSRL,
    `distill_paired`), or (1, B), the min over Q_act's heads, for every Q_lat head."""
    q_act = jax.lax.stop_gradient(q_act_values(spec, q_act_params, obs, a_hat))
    return q_act if spec.distill_paired else jnp.min(q_act, axis=0, keepdims=True)


def distillation_regression(
    spec: AgentSpec, q_lat_params, obs: jax.Array, lat: Latents, f_hat: jax.Array | None, target: jax.Array
):
    """(Q_lat(o, z^, f^) - target)^2 summed over Q_lat's heads, mean over the batch; and the mean target."""
    q = q_lat_values(spec, q_lat_params, obs, lat.z, f_hat)
    chex.assert_equal_shape([q[: target.shape[0]], target])
    return jnp.sum(jnp.mean(jnp.square(q - target), axis=1)), jnp.mean(target)


def distillation_loss_from(
    spec: AgentSpec, q_lat_params, q_act_params, obs: jax.Array, lat: Latents, f_hat: jax.Array | None, a_hat: jax.Array
):
    """(Q_lat(o, z^, f^) - sg[Q_act(o, a^)])^2 (Eq. 9), a^ = G(o, z^, delta^) decoded by the caller.

    The target of head i is Q_act's head i (DSRL, `distill_paired`) or the min over Q_act's
    heads (distillation_target). f_hat is Q_lat's adapter input (distillation_latents).
    Returns (loss summed over Q_lat heads, mean target).
    """
    return distillation_regression(
        spec, q_lat_params, obs, lat, f_hat, distillation_target(spec, q_act_params, obs, a_hat)
    )


def distillation_loss(
    spec: AgentSpec,
    policy,
    gen_params,
    q_lat_params,
    params: AgentParams,
    hp: Hparams,
    scale_now,
    obs: jax.Array,
    key,
    inject_mask,
):
    """Eq. 9 end to end, with its own draw of (z^, u^) from `key` and decode of a^: gradients reach nu only."""
    lat, f_hat = distillation_latents(spec, params, hp, scale_now, obs, key)
    a_hat = generate_actions(
        spec, policy, gen_params, jax.lax.stop_gradient(params.mapper), scale_now, obs, lat, inject_mask
    )
    return distillation_loss_from(spec, q_lat_params, params.q_act, obs, lat, f_hat, a_hat)


def actor_loss(spec: AgentSpec, actor_and_mapper, q_lat_params, log_alpha, hp: Hparams, scale_now, obs: jax.Array, key):
    """Eq. 10: alpha log pi^z(z | o) - Q_lat(o, z, f), f = A(u); grads to theta and omega.

    Q_lat's params and alpha are constants here. Returns (loss, (regulariser term,
    entropy-branch log pi)); the regulariser is log pi (paper) or the prior KL estimate.
    """
    actor_params, mapper_params = actor_and_mapper
    lat, adapter_in, penalty = actor_adapter_terms(
        spec, mapper_params, actor_latents(spec, actor_params, hp, obs, key), scale_now
    )
    q = jnp.min(q_lat_values(spec, jax.lax.stop_gradient(q_lat_params), obs, lat.z, adapter_in), axis=0)
    reg = lat.regulariser(spec)
    alpha = jax.lax.stop_gradient(jnp.exp(log_alpha))
    loss = jnp.mean(alpha * reg - q)
    return (loss if penalty is None else loss + penalty), (reg, lat.entropy_logp(spec))


def regulariser_target(spec: AgentSpec, hp: Hparams) -> jax.Array:
    """What alpha steers the regulariser to, in alpha_loss's convention (logp + target).

    entropy: target_entropy (DSRL: 0), in the [-1, 1] units of entropy_logp; prior_kl:
    -target_kl (alpha rises while the KL estimate exceeds target_kl).
    """
    return -hp.target_kl if spec.prior_kl else hp.target_entropy


def alpha_loss(log_alpha, logp: jax.Array, target_entropy) -> jax.Array:
    """SAC temperature loss: alpha rises while entropy (-log pi) is below the target."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + target_entropy))
