"""DPPO (Ren et al. 2025; irom-princeton/dppo): PPO on a copy of the generator through its denoising MDP.

The agent's state holds theta, a copy of the base denoiser's params made at
init (the shipped policy phi stays untouched: it is only ever an argument),
and an observation-only value MLP. Collection samples DDPM chains whose last
K' steps use theta (denoising_mdp.py); one *round* is `dppo_rollout_steps`
vectorised chunk steps, stored in a rollout buffer of that many x N rows. At
the end of a round (the scaffold's update is due every round, except for rounds
that end within `initial_rollout_iterations`: those are collected by theta = phi
and not learned from; the presets set 0):

1. values V(o), V(o') and the old per-element log-probabilities of the
   stored chains under theta (clamped to [-5, 2] and averaged over the chunk,
   as DPPO does, giving one log-probability per (transition, denoising step));
2. GAE at the env-step (chunk) level: delta = r + gamma^k (1 - terminal) V(o')
   - V(o), accumulated with gamma^k lambda over the round, cut where an
   episode ended (DPPO's presets end training episodes at success, episode_end
   "success": a time limit bootstraps through V(o'), success does not; DPPO
   discounts by gamma^k whatever `discount_mode` says);
   returns = advantages + V(o);
3. `dppo_epochs` epochs of shuffled minibatches (`batch_size` transitions,
   the remainder dropped): per minibatch, advantages normalised, shared by
   the K' denoising steps and scaled by gamma_denoising^(K'-1-j) for the j-th
   fine-tuned step; PPO's clipped surrogate with a clip growing exponentially
   from `dppo_clip_base` (first fine-tuned step) to `dppo_clip` (last);
   value loss 0.5 (V(o) - returns)^2; one Adam step each for theta
   (actor_lr) and the value (critic_lr). The first `actor_delay_updates`
   minibatches of the run move the value only (DPPO's critic warm-up); a
   round's updates stop once a minibatch's approximate KL exceeds
   `dppo_target_kl`.

Choices where DPPO is silent or differs (docs/training.md): the reward is the
project's (-1 per step until success, as DSRL), discounted per env step by the
task's gamma (gamma^k per chunk); no running reward scaling; the value MLP
sees the generator's normalised observation. Evaluation samples the chain with
theta: `--eval-mode=sample` with the training noise floor, `mean` with DPPO's
evaluation sampler (the schedule's own std, floored at 1e-3, noiseless last
step).
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from configs.train import TrainConfig
from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos import denoising_mdp as mdp_lib
from dlsrl_jax.algos.common import adam_init, adam_step
from dlsrl_jax.algos.interface import AlgoInit, Algorithm, base_policy_chunks, empty_replay_row, replay_row
from dlsrl_jax.generator import normalizer

METRIC_NAMES = ("critic_loss", "actor_loss", "value_mean", "approx_kl", "clip_fraction", "ratio_mean")
LOGPROB_CLAMP = (-5.0, 2.0)  # DPPO clamps each element's log-probability to this range


class ValueMLP(nn.Module):
    """V(o): Dense, `blocks` pre-activation residual blocks (Mish), Dense -> 1 (DPPO's CriticObs)."""

    width: int
    blocks: int

    @nn.compact
    def __call__(self, obs):
        x = nn.Dense(self.width)(obs)
        for _ in range(self.blocks):
            h = nn.Dense(self.width)(jax.nn.mish(x))
            x = x + nn.Dense(self.width)(jax.nn.mish(h))
        return nn.Dense(1)(x)[..., 0]


@struct.dataclass
class DppoParams:
    actor: dict  # theta: the fine-tuned copy of the base denoiser's params
    value: dict


@struct.dataclass
class DppoOptStates:
    actor: object
    value: object


@dataclasses.dataclass(frozen=True)
class PPOSpec:
    """Static settings of DPPO's update (cfg.dppo: configs/train.py DppoConfig, and the batch size)."""

    rollout_steps: int  # T chunk steps per round
    epochs: int
    minibatch: int
    gae_lambda: float
    gamma_denoising: float
    clip: float
    clip_base: float
    clip_rate: float
    target_kl: float
    actor_delay_updates: int
    microbatch: int = 0  # 0: a minibatch's gradients in one pass; else averaged over chunks of this many


def clip_coefficients(ppo: PPOSpec, ft_steps: int) -> np.ndarray:
    """(K',) PPO clip per fine-tuned step j = 0 (first, noisiest) .. K'-1 (last): base -> clip, exp. in j."""
    if ft_steps == 1:
        return np.asarray([ppo.clip])
    t = np.arange(ft_steps) / (ft_steps - 1)
    if ppo.clip_rate == 0:
        return ppo.clip_base + (ppo.clip - ppo.clip_base) * t
    return ppo.clip_base + (ppo.clip - ppo.clip_base) * np.expm1(ppo.clip_rate * t) / np.expm1(ppo.clip_rate)


def denoising_discounts(ppo: PPOSpec, ft_steps: int) -> np.ndarray:
    """(K',) gamma_denoising^(K'-1-j): the step that outputs the action is undiscounted."""
    return ppo.gamma_denoising ** np.arange(ft_steps - 1, -1, -1)


def reduce_logprobs(logp: jax.Array) -> jax.Array:
    """(B, K', H, d_a) per-element log-probabilities -> (B, K') as DPPO: clamped, chunk mean."""
    return jnp.mean(jnp.clip(logp, *LOGPROB_CLAMP), axis=(-2, -1))


def gae(reward, discount, terminal, done, values, next_values, lam):
    """(advantages, returns), all (T, N): GAE over a round, cut where an episode ended.

    discount: gamma^k per transition; terminal: no bootstrap (the loop's done and not
    truncated: success under DPPO's presets); done: the episode ended, so the next row
    starts a new one.
    """
    delta = reward + discount * (1.0 - terminal) * next_values - values

    def back(later, row):
        delta_t, discount_t, done_t = row
        adv = delta_t + discount_t * lam * (1.0 - done_t) * later
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(values[0]), (delta, discount, done), reverse=True)
    return adv, adv + values


def normalised_advantage(adv: jax.Array) -> jax.Array:
    """A minibatch's advantages, zero mean and unit std (DPPO normalises per minibatch)."""
    return (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)


def policy_loss(actor, mdp: mdp_lib.DenoisingMDP, ppo: PPOSpec, batch: dict):
    """PPO's clipped surrogate over (transition, fine-tuned step) pairs; grads reach theta only.

    batch: obs_n (B, o), chain (B, K'+1, H, d_a), old_logp (B, K'), advantage (B,).
    Returns (loss, aux: ratio_mean, approx_kl, clip_fraction, unclipped_loss).
    """
    return surrogate_loss(actor, mdp, ppo, {**batch, "advantage": normalised_advantage(batch["advantage"])})


def surrogate_loss(actor, mdp: mdp_lib.DenoisingMDP, ppo: PPOSpec, batch: dict):
    """`policy_loss` with batch["advantage"] already normalised over its minibatch (so that a
    minibatch split into chunks gets the same loss as the mean of its chunks' losses)."""
    new = reduce_logprobs(mdp_lib.chain_logprobs(actor, mdp, batch["obs_n"], batch["chain"]))
    adv = batch["advantage"][:, None] * jnp.asarray(denoising_discounts(ppo, mdp.ft_steps), jnp.float32)[None]
    log_ratio = new - batch["old_logp"]
    ratio = jnp.exp(log_ratio)
    clip = jnp.asarray(clip_coefficients(ppo, mdp.ft_steps), jnp.float32)[None]
    unclipped = -adv * ratio
    clipped = -adv * jnp.clip(ratio, 1.0 - clip, 1.0 + clip)
    aux = dict(
        ratio_mean=jnp.mean(ratio),
        approx_kl=jnp.mean((ratio - 1.0) - log_ratio),
        clip_fraction=jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32)),
        unclipped_loss=jnp.mean(unclipped),
    )
    return jnp.mean(jnp.maximum(unclipped, clipped)), aux


def value_loss(value_net: ValueMLP, value_params, batch: dict) -> jax.Array:
    return 0.5 * jnp.mean(jnp.square(value_net.apply(value_params, batch["obs_n"]) - batch["returns"]))


def round_data(state, hp, gen_params, mdp: mdp_lib.DenoisingMDP, ppo: PPOSpec, value_net, n_envs: int):
    """The round's rows (T*N) with obs_n, chain, old_logp, values, advantage, returns."""
    rows = state.buffer.data
    stats = jax.lax.stop_gradient(gen_params)["normalizer"]
    obs_n = normalizer.normalize_obs(stats, rows["obs"])
    values = value_net.apply(state.params.value, obs_n)
    next_values = value_net.apply(state.params.value, normalizer.normalize_obs(stats, rows["next_obs"]))
    old_logp = jax.lax.map(
        lambda r: reduce_logprobs(mdp_lib.chain_logprobs(state.params.actor, mdp, r[0][None], r[1][None]))[0],
        (obs_n, rows["chain"]),
        batch_size=ppo.microbatch or ppo.minibatch,
    )
    by_time = lambda x: x.reshape((ppo.rollout_steps, n_envs) + x.shape[1:])  # noqa: E731
    adv, returns = gae(
        by_time(rows["reward"]),
        by_time(jnp.power(hp.discount, rows["discount_steps"])),
        by_time(rows["terminal"]),
        by_time(rows["done"]),
        by_time(values),
        by_time(next_values),
        ppo.gae_lambda,
    )
    return dict(
        obs_n=obs_n,
        chain=rows["chain"],
        old_logp=jax.lax.stop_gradient(old_logp),
        values=values,
        advantage=adv.reshape(-1),
        returns=returns.reshape(-1),
    )


def _select(flag, new, old):
    return jax.tree.map(lambda n, o: jnp.where(flag, n, o), new, old)


def minibatch_gradients(params: DppoParams, batch: dict, mdp: mdp_lib.DenoisingMDP, ppo: PPOSpec, value_net):
    """((g_actor, g_value), (policy loss, value loss, aux)) of one minibatch.

    With ppo.microbatch set, the minibatch's advantages are normalised over the whole
    minibatch, then gradients and metrics are averaged over equal chunks of
    ppo.microbatch transitions: the same update (up to float summation order) with the
    activation memory of one chunk (the gpu preset's 7,500 x 10 Transformer passes ask
    for about 39 GB in one pass).
    """

    def grads(chunk):
        (p_loss, aux), g_actor = jax.value_and_grad(surrogate_loss, has_aux=True)(params.actor, mdp, ppo, chunk)
        v_loss, g_value = jax.value_and_grad(lambda v: value_loss(value_net, v, chunk))(params.value)
        return (g_actor, g_value), (p_loss, v_loss, aux)

    batch = {**batch, "advantage": normalised_advantage(batch["advantage"])}
    n_chunks = ppo.minibatch // ppo.microbatch if ppo.microbatch else 1
    if n_chunks == 1:
        return grads(batch)
    chunks = jax.tree.map(lambda x: x.reshape((n_chunks, ppo.microbatch) + x.shape[1:]), batch)
    return jax.tree.map(lambda x: jnp.mean(x, axis=0), jax.lax.map(grads, chunks))


def minibatch_step(carry, batch: dict, hp, mdp: mdp_lib.DenoisingMDP, ppo: PPOSpec, value_net, updates_before):
    """One minibatch: an Adam step of theta (after the critic warm-up) and of the value.

    carry: (params, opt, stopped, count); a stopped round (approximate KL past the
    target) keeps its params. Returns the new carry and (metrics, whether it applied).
    """
    params, opt, stopped, count = carry
    (g_actor, g_value), (p_loss, v_loss, aux) = minibatch_gradients(params, batch, mdp, ppo, value_net)
    actor, actor_opt = adam_step(params.actor, g_actor, opt.actor, hp.actor_lr)
    value, value_opt = adam_step(params.value, g_value, opt.value, hp.critic_lr)
    live = ~stopped
    actor_on = live & (updates_before + count >= ppo.actor_delay_updates)
    params = DppoParams(actor=_select(actor_on, actor, params.actor), value=_select(live, value, params.value))
    opt = DppoOptStates(actor=_select(actor_on, actor_opt, opt.actor), value=_select(live, value_opt, opt.value))
    if ppo.target_kl > 0:
        stopped = stopped | (aux["approx_kl"] > ppo.target_kl)
    metrics = dict(
        critic_loss=v_loss,
        actor_loss=p_loss,
        value_mean=jnp.mean(batch["values"]),
        approx_kl=aux["approx_kl"],
        clip_fraction=aux["clip_fraction"],
        ratio_mean=aux["ratio_mean"],
    )
    return (params, opt, stopped, count + live.astype(jnp.int32)), (metrics, live)


def ppo_update(state, hp, gen_params, key, mdp: mdp_lib.DenoisingMDP, ppo: PPOSpec, value_net, n_envs: int):
    """An `Algorithm.update`: the round's epochs of minibatch updates (module docstring, 1-3)."""
    data = round_data(state, hp, gen_params, mdp, ppo, value_net, n_envs)
    total = ppo.rollout_steps * n_envs
    per_epoch = total // ppo.minibatch

    def epoch(carry, k):
        order = jax.random.permutation(k, total)[: per_epoch * ppo.minibatch]
        order = order.reshape(per_epoch, ppo.minibatch)

        def one(carry, idx):
            batch = jax.tree.map(lambda x: x[idx], data)
            return minibatch_step(carry, batch, hp, mdp, ppo, value_net, state.updates)

        return jax.lax.scan(one, carry, order)

    carry = (state.params, state.opt, jnp.zeros((), bool), jnp.zeros((), jnp.int32))
    (params, opt, _, count), (ms, live) = jax.lax.scan(epoch, carry, jax.random.split(key, ppo.epochs))
    weight = live.astype(jnp.float32)
    metrics = {k: jnp.sum(v * weight) / jnp.maximum(jnp.sum(weight), 1.0) for k, v in ms.items()}
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v) | ~live) for v in ms.values()]))
    return state.replace(params=params, opt=opt), metrics, finite, count


def ppo_spec(cfg: TrainConfig) -> PPOSpec:
    return PPOSpec(
        rollout_steps=cfg.dppo.rollout_steps,
        epochs=cfg.dppo.epochs,
        minibatch=cfg.batch_size,
        gae_lambda=cfg.dppo.gae_lambda,
        gamma_denoising=cfg.dppo.gamma_denoising,
        clip=cfg.dppo.clip,
        clip_base=cfg.dppo.clip_base,
        clip_rate=cfg.dppo.clip_rate,
        target_kl=cfg.dppo.target_kl,
        actor_delay_updates=cfg.actor_delay_updates,
        microbatch=cfg.dppo.microbatch,
    )


def denoising_mdp(cfg: TrainConfig, policy) -> mdp_lib.DenoisingMDP:
    """The chain of `policy`; a clear error for a policy that has no DDPM chain."""
    if policy.kind != "diffusion":
        raise ValueError(
            f"--algo=dppo fine-tunes a diffusion policy through its stochastic DDPM denoising "
            f"steps (DPPO); this base policy is a {policy.kind} policy: use a diffusion one"
        )
    return mdp_lib.DenoisingMDP(
        net=policy.config.net,
        num_train_steps=policy.config.num_train_steps,
        ft_steps=cfg.dppo.ft_steps,
        min_std=cfg.dppo.min_std,
        noise_clip=cfg.dppo.noise_clip,
    )


def value_net_for(cfg: TrainConfig) -> ValueMLP:
    """DPPO's value MLP at hidden_width: (hidden_layers - 1) // 2 residual blocks (3 layers: one)."""
    return ValueMLP(width=cfg.hidden_width, blocks=max(0, (cfg.hidden_layers - 1) // 2))


def chain_actions(state, gen_params, mdp, obs, key, floor=None, noiseless_last=False):
    """(env actions (N, H, d_a) in [-1, 1], chain) sampled with the frozen phi and the agent's theta."""
    frozen = jax.lax.stop_gradient(gen_params)
    obs_n = normalizer.normalize_obs(frozen["normalizer"], obs.astype(jnp.float32))
    x0, chain = mdp_lib.sample_chain(frozen["net"], state.params.actor, mdp, obs_n, key, floor, noiseless_last)
    return jnp.clip(normalizer.unnormalize_actions(frozen["normalizer"], x0), -1.0, 1.0), chain


def make(cfg: TrainConfig, env, policy) -> Algorithm:
    """DPPO fine-tuning `policy` on `env` (settings: cfg.dppo, batch_size, actor/critic_lr)."""
    del env
    mdp, ppo = denoising_mdp(cfg, policy), ppo_spec(cfg)
    n_envs, initial_rollouts = cfg.num_envs, cfg.initial_rollout_iterations
    value_net = value_net_for(cfg)
    row = {
        **empty_replay_row(policy.obs_dim, (policy.horizon, policy.action_dim)),
        "done": jnp.zeros(()),
        "chain": jnp.zeros((mdp.ft_steps + 1, policy.horizon, policy.action_dim)),
    }

    def init(key, hp, gen_params):
        del hp
        actor = jax.tree.map(jnp.array, jax.lax.stop_gradient(gen_params)["net"])  # theta starts at phi
        value = value_net.init(key, jnp.zeros((1, policy.obs_dim)))
        opt = DppoOptStates(actor=adam_init(actor), value=adam_init(value))
        buffer = replay_lib.init_buffer(ppo.rollout_steps * n_envs, row)
        return AlgoInit(DppoParams(actor=actor, value=value), opt, buffer)

    def act(state, hp, gen_params, obs, keys, in_initial_rollouts):
        del hp, in_initial_rollouts
        actions, chain = chain_actions(state, gen_params, mdp, obs, keys[0])
        return actions, {"chain": chain}

    def store(state, hp, transition, aux):
        del hp
        rows = {**replay_row(transition), "done": transition["done"], "chain": aux["chain"]}
        return state.replace(buffer=replay_lib.add_rows(state.buffer, rows))

    def eval_act(state, hp, gen_params, obs, keys, base):
        floor, last = (mdp_lib.EVAL_MIN_STD, True) if cfg.eval_mode == "mean" else (None, False)

        def agent_chains():  # theta's chain; each episode draws from its own key
            def one(o, k):
                return chain_actions(state, gen_params, mdp, o[None], k, floor, last)[0][0]

            return jax.vmap(one)(obs, keys)

        return jax.lax.cond(base, lambda: base_policy_chunks(policy, gen_params, obs, keys), agent_chains)

    def update_due(iteration):  # the round's last iteration, once past the initial iterations
        return (iteration >= initial_rollouts) & ((iteration + 1) % ppo.rollout_steps == 0)

    return Algorithm(
        name="dppo",
        learns=True,
        makes_updates=True,
        metric_names=METRIC_NAMES,
        init=init,
        act=act,
        store=store,
        update_due=update_due,
        update=lambda state, hp, gen_params, key: ppo_update(state, hp, gen_params, key, mdp, ppo, value_net, n_envs),
        eval_act=eval_act,
    )
