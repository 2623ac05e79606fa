"""The updates of a DLSRL-family agent (Algorithm 1, lines 8-14): one on a replay minibatch, K = UTD of them.

`update_step`, in this order: TD step of the action critic (Q_act; Q_lat(o, z) for dsrl_sac),
distillation step of Q_lat (Eq. 9), actor + mapper step (Eq. 10), temperature step, Polyak
targets. Each step is one `common.gradient_update` of the params it trains; the others are
constants of that step. `replay_updates` is an `Algorithm.update`: K = UTD such updates under
`lax.scan`, each on a uniform minibatch of chunk transitions, at the injection scale of the
state it starts from (injection.scheduled_scale); with DSRL's schedule
(`distill_schedule=after_updates`) the distillation steps follow the K updates, each on its
own minibatch, instead of one inside each update. JSRL's SAC agent (algos/jsrl.py) runs the
same updates on its dsrl_sac path.
"""

from __future__ import annotations

from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos.common import gradient_update
from dlsrl_jax.algos.dlsrl.injection import (
    adapter_features,
    delta_rows,
    generate_actions,
    joint_decode,
    on_action_tokens,
    scheduled_scale,
)
from dlsrl_jax.algos.dlsrl.latents import actor_latents
from dlsrl_jax.algos.dlsrl.losses import (
    actor_loss,
    alpha_loss,
    critic_loss,
    distillation_latents,
    distillation_loss,
    distillation_loss_from,
    distillation_regression,
    distillation_target,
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


def _td_step(spec: AgentSpec, params: AgentParams, opt: AgentOptStates, hp: Hparams, batch: dict, target):
    """One TD step of the critic on stored chunks: Q_act on (o, a), or for dsrl_sac Q_lat on the stored z."""
    name = "q_act" if spec.has_action_critic else "q_lat"
    critic, critic_opt, c_loss = gradient_update(
        lambda p: critic_loss(spec, p, batch, target), getattr(params, name), getattr(opt, name), hp.critic_lr
    )
    return params.replace(**{name: critic}), opt.replace(**{name: critic_opt}), c_loss


def critic_steps(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    scale_now,
    gen_params,
    batch: dict,
    k_td,
    k_distill,
    distill: bool = True,
):
    """Steps 1-2 of an update: TD for the critic on stored chunks, then distillation into Q_lat.

    With an action critic (DLSRL), Q_act is trained by TD on (o, a) and Q_lat is distilled from
    the updated Q_act (Eq. 9) on the same minibatch, the TD target's a' and distillation's a^
    decoded in one generator call; unless `distill` is False (DSRL's schedule distils after the
    iteration's updates instead: distill_step). Without one (dsrl_sac), Q_lat(o, z) is trained
    by TD directly. Returns the new params and optimiser states and (critic loss, distillation
    loss, TD target).
    """
    if not (spec.has_action_critic and distill):
        target = td_target(spec, policy, gen_params, params, hp, scale_now, batch, k_td, inject_mask)
        params, opt, c_loss = _td_step(spec, params, opt, hp, batch, target)
        return params, opt, (c_loss, jnp.zeros(()), target)
    obs = batch["obs"]
    lat_next = actor_latents(spec, params.actor, hp, batch["next_obs"], k_td)
    lat_hat, f_hat = distillation_latents(spec, params, hp, scale_now, obs, k_distill)
    next_actions, a_hat = joint_decode(
        spec, policy, gen_params, params.mapper, scale_now, batch["next_obs"], lat_next, obs, lat_hat, inject_mask
    )
    target = td_target_from(spec, params, hp, batch, lat_next, next_actions)
    params, opt, c_loss = _td_step(spec, params, opt, hp, batch, target)
    q_lat, q_lat_opt, (d_loss, _) = gradient_update(  # gradients to nu only
        lambda p: distillation_loss_from(spec, p, params.q_act, obs, lat_hat, f_hat, a_hat),
        params.q_lat,
        opt.q_lat,
        hp.critic_lr,
        has_aux=True,
    )
    return params.replace(q_lat=q_lat), opt.replace(q_lat=q_lat_opt), (c_loss, d_loss, target)


def distill_step(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    scale_now,
    gen_params,
    obs: jax.Array,
    key,
) -> tuple[AgentParams, AgentOptStates, jax.Array]:
    """One distillation step of Q_lat from Q_act (Eq. 9) on its own minibatch (DSRL's schedule).

    Returns the new params and optimiser states and the distillation loss.
    """
    q_lat, q_lat_opt, (d_loss, _) = gradient_update(
        lambda p: distillation_loss(spec, policy, gen_params, p, params, hp, scale_now, obs, key, inject_mask),
        params.q_lat,
        opt.q_lat,
        hp.critic_lr,
        has_aux=True,
    )
    return params.replace(q_lat=q_lat), opt.replace(q_lat=q_lat_opt), d_loss


def _actor_and_alpha_steps(
    spec: AgentSpec, params: AgentParams, opt: AgentOptStates, hp: Hparams, scale_now, obs: jax.Array, key, actor_active
):
    """Steps 3-4: actor + mapper (Eq. 10) on resampled latents, then the temperature.

    actor_active False keeps the actor, mapper, alpha and their optimiser states as they are.
    Returns the new params and optimiser states and (actor loss, regulariser, entropy log pi).
    """
    actor_and_mapper, actor_opt, (a_loss, (reg, logp)) = gradient_update(
        lambda am: actor_loss(spec, am, params.q_lat, params.log_alpha, hp, scale_now, obs, key),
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


def _delta_abs(spec: AgentSpec, params: AgentParams, hp: Hparams, scale_now, obs: jax.Array, key) -> jax.Array:
    """Mean |delta| of the actor's squashed-mean latents after the update (0 without u).

    The published adapter's mean is over delta as the generator adds it (B, N_a, d_h), the plain
    one's over its compact rows: the same value, rounded differently, and each as its runs recorded.
    """
    if not spec.learns_u:
        return jnp.zeros(())
    lat = actor_latents(spec, params.actor, hp, obs, key, deterministic=True)
    rows = delta_rows(spec, adapter_features(spec, params.mapper, lat.u), scale_now, lat.g)
    return jnp.mean(jnp.abs(on_action_tokens(spec, rows) if spec.published else rows))


def update_step(
    spec: AgentSpec,
    policy,
    inject_mask,
    params: AgentParams,
    opt: AgentOptStates,
    hp: Hparams,
    scale_now,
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
        spec, policy, inject_mask, params, opt, hp, scale_now, gen_params, batch, k_td, k_distill, distill
    )
    params, opt, (a_loss, reg, logp) = _actor_and_alpha_steps(
        spec, params, opt, hp, scale_now, obs, k_actor, actor_active
    )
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
        delta_abs=_delta_abs(spec, params, hp, scale_now, obs, k_actor),
    )
    return params, opt, metrics


def metrics_finite(metrics: dict) -> jax.Array:
    """True when every loss of an update is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in metrics.values()]))


# ----------------------------------------------------------------------------
# K = UTD updates from the replay buffer (Algorithm 1, lines 8-14), the family's and JSRL's
# ----------------------------------------------------------------------------


def replay_updates(
    spec: AgentSpec,
    policy,
    inject_mask,
    utd: int,
    actor_delay_updates: int,
    prepare_batch: Callable[[dict], dict] | None = None,
    prepare_hparams: Callable | None = None,
):
    """An `Algorithm.update`: `utd` minibatch updates of one agent's params and optimiser states.

    actor_delay_updates: the first that many updates of the run train the critics only
    (update_step's actor_active). prepare_batch / prepare_hparams adapt a replay
    minibatch and the hyperparameters to what `spec`'s update expects (JSRL: SAC on the
    stored actions). Returns (state, mean metrics, all losses finite, utd).
    """

    distill_after = spec.has_action_critic and spec.distill_steps_after > 0

    def update(state, hp, gen_params, key):
        hp_update = hp if prepare_hparams is None else prepare_hparams(hp)
        scale_now = scheduled_scale(spec, hp, state.iteration, state.updates)

        def one(carry, i):
            params, opt, key = carry
            key, k_batch, k_update = jax.random.split(key, 3)
            batch = replay_lib.sample_rows(state.buffer, k_batch, spec.batch_size)
            if prepare_batch is not None:
                batch = prepare_batch(batch)
            active = state.updates + i >= actor_delay_updates
            params, opt, m = update_step(
                spec,
                policy,
                inject_mask,
                params,
                opt,
                hp_update,
                scale_now,
                gen_params,
                batch,
                k_update,
                actor_active=active,
                distill=not distill_after,
            )
            m["finite"] = metrics_finite(m).astype(jnp.float32)
            return (params, opt, key), m

        (params, opt, key), ms = jax.lax.scan(one, (state.params, state.opt, key), jnp.arange(utd, dtype=jnp.int32))
        finite = jnp.all(ms.pop("finite") > 0)
        if distill_after:
            params, opt, d_losses = distillation_steps(
                spec, policy, inject_mask, state.buffer, params, opt, hp_update, scale_now, gen_params, key
            )
            ms["distill_loss"] = d_losses
            finite = finite & jnp.all(jnp.isfinite(d_losses))
        return state.replace(params=params, opt=opt), jax.tree.map(jnp.mean, ms), finite, utd

    return update


def distillation_steps(spec: AgentSpec, policy, inject_mask, buffer, params, opt, hp, scale_now, gen_params, key):
    """DSRL's schedule: spec.distill_steps_after steps of Eq. 9, each on a fresh minibatch.

    One step after another (distill_step), or with spec.distill_batched the same steps from
    batched_distillation_steps. Returns (params, optimiser states, the steps' losses).
    """
    if spec.distill_batched:
        return batched_distillation_steps(
            spec, policy, inject_mask, buffer, params, opt, hp, scale_now, gen_params, key
        )

    def one(carry, keys):
        params, opt = carry
        k_batch, k_distill = keys
        obs = replay_lib.sample_rows(buffer, k_batch, spec.batch_size)["obs"]
        params, opt, d_loss = distill_step(
            spec, policy, inject_mask, params, opt, hp, scale_now, gen_params, obs, k_distill
        )
        return (params, opt), d_loss

    (params, opt), d_losses = jax.lax.scan(one, (params, opt), _step_keys(key, spec.distill_steps_after))
    return params, opt, d_losses


def batched_distillation_steps(
    spec: AgentSpec, policy, inject_mask, buffer, params, opt, hp, scale_now, gen_params, key
):
    """distillation_steps with every step's inputs and targets computed first, in one batch.

    The steps' inputs and targets read only the actor, the mapper and Q_act, which these steps
    leave as they are: so every step's minibatch, draw of (z^, u^), decode and sg[Q_act] are
    computed first, as one batch of n x B rows (one generator call instead of n), and Q_lat then
    takes its n gradient steps on them in order. The keys are those of the steps one by one, so
    the result equals theirs up to float rounding (a matmul over n x B rows may round otherwise).
    """
    n, b = spec.distill_steps_after, spec.batch_size
    k_batch, k_distill = _step_keys(key, n)
    obs = jax.vmap(lambda k: replay_lib.sample_rows(buffer, k, b)["obs"])(k_batch)
    lat, f_hat = jax.vmap(lambda o, k: distillation_latents(spec, params, hp, scale_now, o, k))(obs, k_distill)
    rows = lambda x: x.reshape((n * b,) + x.shape[2:])  # noqa: E731  (n, B, ...) -> (n B, ...)
    flat_obs, flat_lat = rows(obs), jax.tree.map(rows, lat)
    a_hat = generate_actions(spec, policy, gen_params, params.mapper, scale_now, flat_obs, flat_lat, inject_mask)
    target = distillation_target(spec, params.q_act, flat_obs, a_hat)
    target = jnp.moveaxis(target.reshape((target.shape[0], n, b)), 1, 0)  # (n, heads, B)

    def one(carry, step):
        q_lat, q_lat_opt = carry
        step_obs, step_lat, step_f, step_target = step
        q_lat, q_lat_opt, (d_loss, _) = gradient_update(
            lambda p: distillation_regression(spec, p, step_obs, step_lat, step_f, step_target),
            q_lat,
            q_lat_opt,
            hp.critic_lr,
            has_aux=True,
        )
        return (q_lat, q_lat_opt), d_loss

    (q_lat, q_lat_opt), d_losses = jax.lax.scan(one, (params.q_lat, opt.q_lat), (obs, lat, f_hat, target))
    return params.replace(q_lat=q_lat), opt.replace(q_lat=q_lat_opt), d_losses


def _step_keys(key, n: int):
    """The (k_batch, k_distill) of n steps that each split (key, k_batch, k_distill) from the last key."""

    def one(k, _):
        k, k_batch, k_distill = jax.random.split(k, 3)
        return k, (k_batch, k_distill)

    return jax.lax.scan(one, key, None, length=n)[1]
