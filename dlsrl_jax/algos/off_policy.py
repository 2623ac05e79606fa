"""K = UTD off-policy updates from the replay buffer, under `lax.scan` (Algorithm 1, lines 8-14).

Shared by the DLSRL family (`dlsrl_family.py`) and JSRL's SAC agent
(`jsrl.py`): each update draws a uniform minibatch of chunk transitions and
runs `dlsrl.update.update_step` (critic TD, distillation where the algorithm has it,
actor + mapper, temperature, Polyak targets). With DSRL's schedule
(`distill_schedule=after_updates`) the distillation steps follow the K updates,
each on its own minibatch, instead of one inside each update.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos.common import gradient_update
from dlsrl_jax.algos.dlsrl.injection import generate_actions
from dlsrl_jax.algos.dlsrl.losses import distillation_latents, distillation_regression, distillation_target
from dlsrl_jax.algos.dlsrl.spec import AgentSpec
from dlsrl_jax.algos.dlsrl.update import distill_step, metrics_finite, update_step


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
                spec, policy, inject_mask, state.buffer, params, opt, hp_update, gen_params, key
            )
            ms["distill_loss"] = d_losses
            finite = finite & jnp.all(jnp.isfinite(d_losses))
        return state.replace(params=params, opt=opt), jax.tree.map(jnp.mean, ms), finite, utd

    return update


def distillation_steps(spec: AgentSpec, policy, inject_mask, buffer, params, opt, hp, gen_params, key):
    """DSRL's schedule: spec.distill_steps_after steps of Eq. 9, each on a fresh minibatch.

    One step after another (distill_step), or with spec.distill_batched the same steps from
    batched_distillation_steps. Returns (params, optimiser states, the steps' losses).
    """
    if spec.distill_batched:
        return batched_distillation_steps(spec, policy, inject_mask, buffer, params, opt, hp, gen_params, key)

    def one(carry, keys):
        params, opt = carry
        k_batch, k_distill = keys
        obs = replay_lib.sample_rows(buffer, k_batch, spec.batch_size)["obs"]
        params, opt, d_loss = distill_step(spec, policy, inject_mask, params, opt, hp, gen_params, obs, k_distill)
        return (params, opt), d_loss

    (params, opt), d_losses = jax.lax.scan(one, (params, opt), _step_keys(key, spec.distill_steps_after))
    return params, opt, d_losses


def batched_distillation_steps(spec: AgentSpec, policy, inject_mask, buffer, params, opt, hp, gen_params, key):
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
    lat, f_hat = jax.vmap(lambda o, k: distillation_latents(spec, params, hp, o, k))(obs, k_distill)
    rows = lambda x: x.reshape((n * b,) + x.shape[2:])  # noqa: E731  (n, B, ...) -> (n B, ...)
    flat_obs, flat_lat = rows(obs), jax.tree.map(rows, lat)
    a_hat = generate_actions(spec, policy, gen_params, params.mapper, hp, flat_obs, flat_lat, inject_mask)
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
