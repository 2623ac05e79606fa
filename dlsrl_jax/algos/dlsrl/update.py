"""The updates of a DLSRL-family agent (Algorithm 1, lines 8-14): the losses, one update, K = UTD of them.

The losses, one minibatch each, in the order an update takes them: TD target and critic loss,
distillation (Eq. 9), actor (Eq. 10), alpha. `update_step`, in this order: TD step of the action
critic (Q_act; Q_lat(o, z) for dsrl_sac), distillation step of Q_lat (Eq. 9), actor + mapper step
(Eq. 10), temperature step, Polyak targets. Each step is one `common.gradient_update` of the
params it trains; the others are constants of that step. `replay_updates` is an
`Algorithm.update`: K = UTD such updates under `lax.scan`, each on a uniform minibatch of chunk
transitions, at the injection scale of the state it starts from (injection.scheduled_scale);
with DSRL's schedule (`distill_schedule=after_updates`) the distillation steps follow the K
updates, each on its own minibatch, instead of one inside each update. JSRL's SAC agent
(algos/jsrl.py) runs the same updates on its dsrl_sac path.

`batch` is a replay minibatch dict: obs (B, o), actions (B, H, d_a), reward (B,),
next_obs (B, o), discount_steps (B,) executed steps k, terminal (B,) 1 if the episode
ended inside the chunk with no bootstrap (dlsrl_jax/loop.py: at the time limit with
episode_end "time_limit", the default; at the first success with "success"), z (B, H, d_a)
for dsrl_sac. `scale_now` is the injection scale of the update (injection.scheduled_scale).
"""

from __future__ import annotations

from collections.abc import Callable

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos.common import gradient_update
from dlsrl_jax.algos.dlsrl.injection import (
    actor_adapter_terms,
    adapter_features,
    delta_rows,
    generate_actions,
    joint_decode,
    latent_critic_input,
    on_action_tokens,
    scheduled_scale,
)
from dlsrl_jax.algos.dlsrl.latents import Latents, actor_latents, fixed_latents
from dlsrl_jax.algos.dlsrl.networks import AgentOptStates, AgentParams, AgentSpec, q_act_values, q_lat_values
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

# ----------------------------------------------------------------------------
# The losses, one minibatch each: TD target, critic, distillation (Eq. 9), actor (Eq. 10), alpha
# ----------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------
# One update (Algorithm 1, lines 8-14): critic, distillation, actor + mapper, alpha, targets
# ----------------------------------------------------------------------------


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
