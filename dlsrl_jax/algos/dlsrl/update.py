"""One update of a DLSRL-family agent on a replay minibatch (Algorithm 1, lines 8-14).

In this order: TD step of the action critic (Q_act; Q_lat(o, z) for dsrl_sac),
distillation step of Q_lat (Eq. 9), actor + mapper step (Eq. 10), temperature step,
Polyak targets. Each step is one `common.gradient_update` of the params it trains;
the others are constants of that step.
"""

from __future__ import annotations

from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax.algos.common import gradient_update
from dlsrl_jax.algos.dlsrl.injection import adapter_features, injection_delta, joint_decode
from dlsrl_jax.algos.dlsrl.latents import actor_latents
from dlsrl_jax.algos.dlsrl.losses import (
    actor_loss,
    alpha_loss,
    critic_loss,
    distillation_latents,
    distillation_loss,
    distillation_loss_from,
    regulariser_target,
    td_target,
    td_target_from,
)
from dlsrl_jax.algos.dlsrl.networks import AgentOptStates, AgentParams
from dlsrl_jax.algos.dlsrl.spec import AgentSpec
from dlsrl_jax.algos.hparams import Hparams

METRIC_NAMES = (
    "critic_loss",
    "distill_loss",
    "actor_loss",
    "alpha",
    "td_target_mean",
    "entropy",
    "latent_kl",
    "delta_abs",
)

UpdateFn = Callable[..., tuple[AgentParams, AgentOptStates, dict]]


def polyak(target, online, tau):
    """(1 - tau) target + tau online, leaf by leaf (the critics' target networks)."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


def _td_then_distillation(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    gen_params,
    batch: dict,
    k_td,
    k_distill,
):
    """TD step of Q_act, then Q_lat distilled from the updated Q_act (Eq. 9), on one minibatch.

    The TD target's a' and distillation's a^ are decoded in one generator call.
    """
    obs = batch["obs"]
    lat_next = actor_latents(spec, params.actor, hp, batch["next_obs"], k_td)
    lat_hat, f_hat = distillation_latents(spec, params, hp, obs, k_distill)
    # a' = G(o', z', lambda A(u')) and a^ = G(o, z^, lambda f^) in one generator call
    next_actions, a_hat = joint_decode(
        spec, policy, gen_params, params.mapper, hp, batch["next_obs"], lat_next, obs, lat_hat, inject_mask
    )
    target = td_target_from(spec, params, hp, batch, lat_next, next_actions)
    q_act, q_act_opt, c_loss = gradient_update(
        lambda p: critic_loss(spec, p, batch, target), params.q_act, opt.q_act, hp.critic_lr
    )
    params, opt = params.replace(q_act=q_act), opt.replace(q_act=q_act_opt)
    # gradients to nu only
    q_lat, q_lat_opt, (d_loss, _) = gradient_update(
        lambda p: distillation_loss_from(spec, p, params.q_act, obs, lat_hat, f_hat, a_hat),
        params.q_lat,
        opt.q_lat,
        hp.critic_lr,
        has_aux=True,
    )
    return params.replace(q_lat=q_lat), opt.replace(q_lat=q_lat_opt), (c_loss, d_loss, target)


def critic_steps(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    gen_params,
    batch: dict,
    k_td,
    k_distill,
    distill: bool = True,
):
    """Steps 1-2 of an update: TD for the critic on stored chunks, then distillation into Q_lat.

    With an action critic (DLSRL), Q_act is trained by TD on (o, a) and Q_lat is distilled from
    the updated Q_act (Eq. 9) on the same minibatch, unless `distill` is False (DSRL's schedule
    distils after the iteration's updates instead: distill_step); without one (dsrl_sac),
    Q_lat(o, z) is trained by TD directly.
    Returns the new params and optimiser states and (critic loss, distillation loss, TD target).
    """
    if spec.has_action_critic and distill:
        return _td_then_distillation(spec, policy, inject_mask, params, opt, hp, gen_params, batch, k_td, k_distill)
    target = td_target(spec, policy, gen_params, params, hp, batch, k_td, inject_mask)
    name = "q_act" if spec.has_action_critic else "q_lat"  # dsrl_sac: TD on the stored z
    critic, critic_opt, c_loss = gradient_update(
        lambda p: critic_loss(spec, p, batch, target), getattr(params, name), getattr(opt, name), hp.critic_lr
    )
    return (params.replace(**{name: critic}), opt.replace(**{name: critic_opt}), (c_loss, jnp.zeros(()), target))


def distill_step(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    gen_params,
    obs: jax.Array,
    key,
) -> tuple[AgentParams, AgentOptStates, jax.Array]:
    """One distillation step of Q_lat from Q_act (Eq. 9) on its own minibatch (DSRL's schedule).

    Returns the new params and optimiser states and the distillation loss.
    """
    q_lat, q_lat_opt, (d_loss, _) = gradient_update(
        lambda p: distillation_loss(spec, policy, gen_params, p, params, hp, obs, key, inject_mask),
        params.q_lat,
        opt.q_lat,
        hp.critic_lr,
        has_aux=True,
    )
    return params.replace(q_lat=q_lat), opt.replace(q_lat=q_lat_opt), d_loss


def _actor_and_alpha_steps(
    spec: AgentSpec, params: AgentParams, opt: AgentOptStates, hp: Hparams, obs: jax.Array, key, actor_active
):
    """Steps 3-4: actor + mapper (Eq. 10) on resampled latents, then the temperature.

    actor_active False keeps the actor, mapper, alpha and their optimiser states as they are.
    Returns the new params and optimiser states and (actor loss, regulariser, entropy log pi).
    """
    actor_and_mapper, actor_opt, (a_loss, (reg, logp)) = gradient_update(
        lambda am: actor_loss(spec, am, params.q_lat, params.log_alpha, hp, obs, key),
        (params.actor, params.mapper),
        opt.actor,
        hp.actor_lr,
        has_aux=True,
    )
    # the temperature towards the target entropy (or KL), from the actor step's regulariser
    log_alpha, alpha_opt, _ = gradient_update(
        lambda la: alpha_loss(la, reg, regulariser_target(spec, hp)), params.log_alpha, opt.alpha, hp.alpha_lr
    )
    keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(actor_active, n, o), new, old)  # noqa: E731
    (actor, mapper), log_alpha, actor_opt, alpha_opt = keep(
        (actor_and_mapper, log_alpha, actor_opt, alpha_opt),
        ((params.actor, params.mapper), params.log_alpha, opt.actor, opt.alpha),
    )
    return (
        params.replace(actor=actor, mapper=mapper, log_alpha=log_alpha),
        opt.replace(actor=actor_opt, alpha=alpha_opt),
        (a_loss, reg, logp),
    )


def _delta_abs(spec: AgentSpec, params: AgentParams, hp: Hparams, obs: jax.Array, key) -> jax.Array:
    """Mean |delta| of the actor's squashed-mean latents after the update (0 without u)."""
    if not spec.learns_u:
        return jnp.zeros(())
    lat = actor_latents(spec, params.actor, hp, obs, key, deterministic=True)
    f = adapter_features(spec, params.mapper, lat.u)
    if spec.published:
        return jnp.mean(jnp.abs(injection_delta(spec, f, hp.lambda_inj, lat.g)))
    return jnp.mean(jnp.abs(hp.lambda_inj * f))


def update_step(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    gen_params,
    batch: dict,
    key,
    actor_active=True,
    distill: bool = True,
) -> tuple[AgentParams, AgentOptStates, dict]:
    """Critic TD step, distillation step (not dsrl_sac), actor + mapper step, alpha step, targets.

    actor_active (a traced bool): False keeps the actor, mapper and alpha as they
    are (a critic warm-up: the first `actor_delay_updates` updates train the critics
    only, so the actor does not follow the gradients of a critic that has not yet
    seen a success propagate).

    Returns the new params and optimiser states, and scalar metrics.
    """
    k_td, k_distill, k_actor = jax.random.split(key, 3)
    obs = batch["obs"]
    chex.assert_shape([obs, batch["next_obs"]], (None, spec.obs_dim))
    chex.assert_shape(batch["actions"], (obs.shape[0],) + spec.z_shape)
    params, opt, (c_loss, d_loss, target) = critic_steps(
        spec, policy, inject_mask, params, opt, hp, gen_params, batch, k_td, k_distill, distill
    )
    params, opt, (a_loss, reg, logp) = _actor_and_alpha_steps(spec, params, opt, hp, obs, k_actor, actor_active)
    # 5. Target networks.
    if spec.has_action_critic:
        params = params.replace(q_act_target=polyak(params.q_act_target, params.q_act, hp.tau))
    else:
        params = params.replace(q_lat_target=polyak(params.q_lat_target, params.q_lat, hp.tau))
    metrics = dict(
        critic_loss=c_loss,
        distill_loss=d_loss,
        actor_loss=a_loss,
        alpha=jnp.exp(params.log_alpha),
        td_target_mean=jnp.mean(target),
        entropy=-jnp.mean(logp),
        latent_kl=jnp.mean(reg) if spec.prior_kl else jnp.zeros(()),
        delta_abs=_delta_abs(spec, params, hp, obs, k_actor),
    )
    return params, opt, metrics


def metrics_finite(metrics: dict) -> jax.Array:
    """True when every loss of an update is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in metrics.values()]))
