"""JSRL (Uchendu et al. 2023): the frozen policy guides, a SAC agent explores.

Training episodes: the guide, the frozen base policy with z ~ N(0, I) and no
injection (the generator's own sample API), acts for the first h steps, the
exploration agent for the rest, step by step (a chunk that straddles step h is
part guide, part agent; the executed chunk is what is stored). h is the one in
force when the episode began (jsrl_curriculum.py moves it down stage by
stage). The agent is off-policy SAC acting directly in the env's action space
on chunks of the generator's length H: the project's SAC update
(`dlsrl.update.update_step` on its dsrl_sac path, whose action is the stored chunk)
with the LayerNorm + Tanh MLPs of the presets, SAC's entropy regulariser and
a squashed Gaussian bounded to the action box [-1, 1]^(H x d_a). Its replay
holds every training transition, the guide's and its own: Q(o, a) learns the
agent's values from both (the TD target's a' comes from the agent).

Evaluation runs the agent alone (h = 0), as JSRL reports it; the current h
and stage are extra metrics.jsonl columns (`guide_steps`, `curriculum_stage`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from configs.train import TrainConfig
from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos import jsrl_curriculum as curriculum_lib
from dlsrl_jax.algos.dlsrl.latents import actor_latents
from dlsrl_jax.algos.dlsrl.networks import AgentSpec, init_agent, spec_from_config
from dlsrl_jax.algos.dlsrl.update import METRIC_NAMES, replay_updates
from dlsrl_jax.algos.hparams import Hparams
from dlsrl_jax.algos.interface import AlgoInit, Algorithm, base_policy_chunks, empty_replay_row, replay_row


@struct.dataclass
class JsrlState:
    """JSRL's extra training state (TrainState.algo_state) of one agent."""

    curriculum: curriculum_lib.Curriculum
    episode_guide_steps: jax.Array  # (N,) int32: h of each env's running episode


def sac_spec(cfg: TrainConfig, policy) -> AgentSpec:
    """The exploration agent: the DLSRL family's SAC on a stored chunk (dsrl_sac), here the action chunk."""
    return dataclasses.replace(spec_from_config(cfg, policy), algo="dsrl_sac", latent_regulariser="entropy")


def sac_hparams(hp: Hparams) -> Hparams:
    """Bound 1: the squashed Gaussian's box is the env's action box (not a noise magnitude)."""
    return hp.replace(noise_magnitude=jnp.ones_like(hp.noise_magnitude))


def sac_batch(batch: dict) -> dict:
    """The dsrl_sac update reads its action from `z`: here the executed action chunk."""
    return {**batch, "z": batch["actions"]}


def guide_mask(episode_steps: jax.Array, guide_steps: jax.Array, horizon: int) -> jax.Array:
    """(N, H) bool: step i of the chunk is the guide's iff the episode's step t + i < h.

    episode_steps: (N,) steps already taken in each env's episode; guide_steps: (N,) h.
    """
    step = episode_steps.astype(jnp.int32)[:, None] + jnp.arange(horizon, dtype=jnp.int32)[None]
    return step < guide_steps.astype(jnp.int32)[:, None]


def guide_chunk(policy, gen_params, obs: jax.Array, key) -> jax.Array:
    """The guide's chunk: the frozen policy with z ~ N(0, I), no injection (its own sample API)."""
    z = jax.random.normal(key, (obs.shape[0], policy.horizon, policy.action_dim))
    return policy.sample(jax.lax.stop_gradient(gen_params), obs, z)


def agent_chunk(
    spec: AgentSpec, actor_params, hp: Hparams, obs: jax.Array, key, deterministic: bool = False
) -> jax.Array:
    """The exploration agent's chunk in [-1, 1]^(H x d_a) (its squashed means if deterministic)."""
    return actor_latents(spec, actor_params, sac_hparams(hp), obs, key, deterministic=deterministic).z


def _curriculum_store(cur_spec, initial_rollouts: int):
    """store(state, hp, transition, aux): the transition into replay, the finished episodes into
    the curriculum, and each env's next episode's guide steps h from the current stage."""

    def store(state, hp, transition, aux):
        del hp, aux
        cur = curriculum_lib.record_episodes(
            cur_spec,
            state.algo_state.curriculum,
            transition["done"],
            transition["success"],
            transition["episode_steps"],
            state.iteration + 1 >= initial_rollouts,
        )
        h = curriculum_lib.guide_steps(cur_spec, cur)
        per_env = jnp.where(transition["done"] > 0, h, state.algo_state.episode_guide_steps)
        return state.replace(
            buffer=replay_lib.add_rows(state.buffer, replay_row(transition)),
            algo_state=JsrlState(curriculum=cur, episode_guide_steps=per_env),
        )

    return store


def _evaluation_act(spec, policy, deterministic: bool):
    """eval_act: the base policy's chunks for the base row, else the agent alone (h = 0), each
    episode drawing from its own key."""

    def eval_act(state, hp, gen_params, obs, keys, base):
        def agent_alone():
            def one(o, k):
                return agent_chunk(spec, state.params.actor, hp, o[None], k, deterministic)[0]

            return jax.vmap(one)(obs, keys)

        return jax.lax.cond(base, lambda: base_policy_chunks(policy, gen_params, obs, keys), agent_alone)

    return eval_act


def make(cfg: TrainConfig, env, policy) -> Algorithm:
    """JSRL with `policy` as its guide on `env` (settings: cfg.jsrl)."""
    spec = sac_spec(cfg, policy)
    cur_spec = curriculum_lib.CurriculumSpec(
        stages=cfg.jsrl.stages,
        tolerance=cfg.jsrl.tolerance,
        window=cfg.jsrl.window,
        start_steps=cfg.jsrl.start_steps,
        max_episode_steps=env.max_episode_steps,
    )
    n_envs, horizon = cfg.num_envs, policy.horizon
    capacity = replay_lib.round_capacity(cfg.buffer_size, n_envs)
    initial_rollouts = cfg.initial_rollout_iterations

    def init(key, hp, gen_params):
        del gen_params
        params, opt = init_agent(spec, key, hp)
        cur = curriculum_lib.init_curriculum(cur_spec)
        h = jnp.full((n_envs,), curriculum_lib.guide_steps(cur_spec, cur), jnp.int32)
        buffer = replay_lib.init_buffer(capacity, empty_replay_row(spec.obs_dim, spec.z_shape))
        return AlgoInit(params, opt, buffer, JsrlState(curriculum=cur, episode_guide_steps=h))

    def act(state, hp, gen_params, obs, keys, in_initial_rollouts):
        del in_initial_rollouts  # the initial iterations are curriculum stage -1: the guide acts alone
        k_agent, k_guide = keys
        from_guide = guide_mask(state.env_state.info["steps"], state.algo_state.episode_guide_steps, horizon)
        actions = jnp.where(
            from_guide[..., None],
            guide_chunk(policy, gen_params, obs, k_guide),
            agent_chunk(spec, state.params.actor, hp, obs, k_agent),
        )
        return actions, {}

    def report(state):
        cur = state.algo_state.curriculum
        return {
            "guide_steps": curriculum_lib.guide_steps(cur_spec, cur).astype(jnp.float32),
            "curriculum_stage": cur.stage.astype(jnp.float32),
        }

    return Algorithm(
        name="jsrl",
        learns=True,
        makes_updates=cfg.utd > 0,
        metric_names=METRIC_NAMES,
        init=init,
        act=act,
        store=_curriculum_store(cur_spec, initial_rollouts),
        update_due=lambda iteration: iteration >= initial_rollouts,
        update=replay_updates(
            spec, policy, None, cfg.utd, cfg.actor_delay_updates, prepare_batch=sac_batch, prepare_hparams=sac_hparams
        ),
        eval_act=_evaluation_act(spec, policy, cfg.eval_mode == "mean"),
        report=report,
    )
