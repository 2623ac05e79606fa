"""The fused training step: collection, replay, updates, all under one `lax.scan`.

A generic scaffold over an RL algorithm (`dlsrl_jax/algos/`: the DLSRL family,
JSRL, DPPO; `algos/interface.py` says what an algorithm provides). One
*iteration* for every agent (for DLSRL: Algorithm 1, lines 4-16):
  1. the algorithm acts: one action chunk per training env (DLSRL: the actor
     samples (z, u), z ~ N(0, I) and no injection while the initial
     random-noise rollouts last, and the frozen generator decodes the chunk);
  2. the envs execute the H actions (`lax.scan` over the chunk). A
     sub-episode that ends mid-chunk stops accruing reward and its state is
     frozen for the rest of the chunk;
  3. the algorithm stores the chunk transitions (DLSRL: in the
     device-resident replay buffer);
  4. envs that are done are reset with a *fresh* key (brax's AutoResetWrapper
     would restore the same initial state every time);
  5. when the algorithm's update is due (an unbatched predicate, so a
     `lax.cond` skips it otherwise), its updates run (DLSRL: K = UTD updates
     of critic TD, distillation, actor + mapper, alpha under `lax.scan`,
     after the initial random rollouts).

An *interval* is `lax.scan` over `iterations_per_interval` iterations; it is
one jitted program, the only thing the host calls during training, so the
host is reached only between evaluations.

Evaluation (`rollout_episodes`) runs an acting policy on the eval seed's
reporting and selection episodes (dlsrl_jax/episodes.py), which depend on the
eval seed alone: every agent, algorithm and training seed meets the same ones.

Every agent's state carries a leading agent axis A (a single run is A = 1),
and the per-agent work is `jax.vmap`ped inside the scan body: sweeps over
seeds and float hyperparameters are one compiled program, and the leading
axis is what a device mesh can shard later. The generator's params are a
shared argument (vmapped with in_axes=None), never part of the state.

Rewards (DSRL): per executed step `env reward + reward_shift` (sparse: 1 on a
step whose success predicate holds; shift -1: every other step costs -1), summed
over the chunk, with `discount_steps` the executed steps k. `terminal` (no
bootstrap) is `done and not truncated`. With `episode_end="time_limit"` (the
default: robomimic for DSRL, envs/time_limit.py) success does not end a training
episode, every step pays its own success reward, and the time limit is terminal;
with "success" the first success ends it (terminal) and the time limit is a
truncation that bootstraps. The learner discounts a chunk by gamma once
(`discount_mode="chunk"`, the default, DSRL) or by gamma^k ("step";
algos/dlsrl/update.py). Evaluation episodes always end at the first success.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from configs.train import TrainConfig
from dlsrl_jax import algos, host_devices
from dlsrl_jax import episodes as episodes_lib
from dlsrl_jax.algos.hparams import Hparams
from dlsrl_jax.algos.interface import Algorithm
from envs import time_limit


@struct.dataclass
class TrainState:
    """Everything one agent's training needs, as a single pytree."""

    params: Any  # what the algorithm learns (dlsrl.networks.AgentParams for the DLSRL family)
    opt: Any  # its optimiser states
    buffer: Any  # replay.ReplayBuffer: replay of chunk transitions, or DPPO's rollout of one round
    env_state: Any  # brax State batched over the N training envs
    key: jax.Array
    iteration: jax.Array  # int32, vectorised chunk steps done
    env_steps: jax.Array  # int32, N * H per iteration
    updates: jax.Array  # int32, gradient steps done
    nonfinite_iteration: jax.Array  # int32, first iteration with a non-finite loss, -1 if none
    algo_state: Any = None  # the algorithm's own extra state (JSRL's curriculum); None adds no leaves


def tree_where(cond: jax.Array, on_true, on_false):
    """Per-leading-index select between two pytrees of batched arrays."""

    def pick(a, b):
        c = jnp.reshape(cond, cond.shape + (1,) * (a.ndim - cond.ndim))
        return jnp.where(c, a, b)

    return jax.tree.map(pick, on_true, on_false)


# ----------------------------------------------------------------------------
# Chunk execution and reset (batched over envs)
# ----------------------------------------------------------------------------


def execute_chunk(env, env_state, actions: jax.Array, alive: jax.Array, reward_shift):
    """Run the H actions of each env's chunk; stop accruing once an env is done.

    env_state: batched brax State (N,) whose metrics hold "success" and "unstable";
    actions (N, H, d_a); alive (N,) float,
    1 where the env's episode is running. Returns (final state, dict of (N,)
    arrays: reward (sum of reward + shift over executed steps), steps (executed
    steps k), success (1 if any executed step succeeded), done, truncated,
    unstable (1 if the simulation went non-finite and ended the episode; envs/base.py)).
    """
    n = actions.shape[0]
    step = jax.vmap(env.step)

    def body(carry, action):
        state, alive, reward, steps, success, unstable = carry
        new = step(state, action)
        reward = reward + alive * (new.reward + reward_shift)
        steps = steps + alive
        success = jnp.maximum(success, alive * new.metrics["success"])
        unstable = jnp.maximum(unstable, alive * new.metrics["unstable"])
        state = tree_where(alive > 0, new, state)  # a finished sub-episode is frozen
        alive = alive * (1.0 - new.done)
        return (state, alive, reward, steps, success, unstable), None

    zeros = jnp.zeros((n,), jnp.float32)
    carry = (env_state, alive.astype(jnp.float32), zeros, zeros, zeros, zeros)
    (state, alive_out, reward, steps, success, unstable), _ = jax.lax.scan(body, carry, jnp.swapaxes(actions, 0, 1))
    done = state.done
    truncated = done * state.info["truncation"]
    return state, dict(reward=reward, steps=steps, success=success, done=done, truncated=truncated, unstable=unstable)


def reset_done(env, env_state, key):
    """Replace every done env by a fresh reset drawn from its own new key."""
    n = env_state.done.shape[0]
    fresh = jax.vmap(env.reset)(jax.random.split(key, n))
    return tree_where(env_state.done > 0, fresh, env_state)


def rollout_episodes(
    env, act, episodes: episodes_lib.EvalEpisodes, horizon: int, progress: bool = False, part_axis: str | None = None
) -> dict:
    """Run every episode of `episodes` to its end under the acting policy `act`: per-episode results.

    The evaluation of any acting policy on the protocol's episodes
    (dlsrl_jax/episodes.py): the DLSRL family's actors and the frozen base policy
    here, a JSRL or DPPO agent elsewhere, all on the same initial states.
    act(obs (n, obs_dim), keys (n, 2)) -> action chunks (n, H, d_a); `keys` are each
    episode's own acting keys for the current chunk, so an episode's noise does not
    depend on which episodes share its batch. Every chunk's H actions are executed
    (a sub-episode that ends mid-chunk stops there); episodes run until done or
    `env.max_episode_steps`. Pure and jit-able.

    Returns dict(success (n,) 1.0 if any executed step succeeded, length (n,)
    executed control steps). progress: each chunk step reports the episodes ended so far to
    the host (report_evaluation); it reads the carry only, so no number changes. part_axis:
    the mesh axis this call is one part of (the episodes split over CPU devices,
    dlsrl_jax/host_devices.py), so that each part's report says which part it is.
    """
    n = episodes.num_episodes
    max_chunks = math.ceil(env.max_episode_steps / horizon)
    zeros = jnp.zeros((n,), jnp.float32)

    def cond(carry):
        _, alive, _, _, t = carry
        return jnp.any(alive > 0) & (t < max_chunks)

    def body(carry):
        env_state, alive, success, length, t = carry
        actions = act(env_state.obs, episodes_lib.chunk_keys(episodes, t))
        chex.assert_shape(actions, (n, horizon, env.action_size))
        env_state, chunk = execute_chunk(env, env_state, actions, alive, 0.0)
        success = jnp.maximum(success, chunk["success"])
        length = length + chunk["steps"]
        alive = alive * (1.0 - chunk["done"])
        if progress:
            part = jnp.int32(0) if part_axis is None else jax.lax.axis_index(part_axis)
            jax.debug.callback(report_evaluation, t + 1, jnp.sum(1.0 - alive), part)
        return env_state, alive, success, length, t + 1

    env_state = jax.vmap(env.reset)(episodes.reset_keys)
    carry = (env_state, jnp.ones((n,), jnp.float32), zeros, zeros, jnp.int32(0))
    _, _, success, length, _ = jax.lax.while_loop(cond, body, carry)
    return dict(success=success, length=length)


# ----------------------------------------------------------------------------
# The programs
# ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Programs:
    """The jitted functions of a run, all over a leading agent axis."""

    algorithm: Algorithm
    iterations_per_interval: int
    initial_rollout_iterations: int
    env_steps_per_iteration: int
    init: Any  # (keys (A, 2), hp[A], gen_params=the policy's) -> TrainState[A]
    train_interval: Any  # (state[A], hp[A], gen_params) -> (state[A], metrics[A])
    evaluate: Any  # (state[A], hp[A], gen_params, EvalEpisodes) -> {success, length}: (A, n) each
    evaluate_base: Any  # same, frozen policy: z ~ N(0, I), no injection
    diagnose: Any = None  # (state[A], hp[A], gen_params) -> {name: (A,)}: the algorithm's diagnostics, or None
    evaluation_parts: int = 1  # CPU devices an evaluation's episodes are split over (host_devices.py)


# Where the interval program's progress ticks go (host side, for a progress bar): a program
# built with progress on calls `report_progress(iterations done)` a few times per interval.
_PROGRESS_LISTENER: list = [None]


def report_progress(iteration) -> None:
    """Host callback of the interval program: pass the iterations done to the listener, if any."""
    listener = _PROGRESS_LISTENER[0]
    if listener is not None:
        listener(int(iteration))


def set_progress_listener(listener) -> None:
    """listener(iterations done) or None; read by the interval programs built with progress on."""
    _PROGRESS_LISTENER[0] = listener


# Where an evaluation's progress goes: built with progress on, every chunk step of every
# agent's evaluation (of every part, where the episodes are split over CPU devices) calls
# `report_evaluation(chunk, episodes ended, part)` (one agent per call).
_EVALUATION_LISTENER: list = [None]


def report_evaluation(chunk, episodes_ended, part=0) -> None:
    """Host callback of the evaluation program: one agent's episodes of part `part` ended by chunk `chunk`."""
    listener = _EVALUATION_LISTENER[0]
    if listener is not None:
        listener(int(chunk), int(episodes_ended), int(part))


def set_evaluation_listener(listener) -> None:
    """listener(chunk, episodes ended, part) or None; read by evaluation programs built with progress on."""
    _EVALUATION_LISTENER[0] = listener


def _collector(cfg: TrainConfig, env, policy, algo):
    """collect_one(state, hp, gen_params, in_initial_rollouts) -> (state, stats): one agent acts,
    executes its chunk in every env, stores the transition and resets the finished envs."""
    n_envs, horizon = cfg.num_envs, policy.horizon

    def collect_one(state: TrainState, hp: Hparams, gen_params, in_initial_rollouts):
        key, k_act, k_noise, k_reset = jax.random.split(state.key, 4)
        obs = state.env_state.obs
        actions, aux = algo.act(state, hp, gen_params, obs, (k_act, k_noise), in_initial_rollouts)
        chex.assert_shape(actions, (n_envs, horizon, policy.action_dim))
        alive = 1.0 - state.env_state.done
        env_state, chunk = execute_chunk(env, state.env_state, actions, alive, hp.reward_shift)
        transition = dict(
            obs=obs,
            actions=actions,
            reward=chunk["reward"],
            next_obs=env_state.obs,
            discount_steps=chunk["steps"],
            terminal=chunk["done"] * (1.0 - chunk["truncated"]),
            done=chunk["done"],
            success=chunk["success"],
            episode_steps=env_state.info["steps"],
        )
        state = algo.store(state, hp, transition, aux)
        finished = chunk["done"]
        # an episode that runs on after success (envs/time_limit.py) succeeded if any step did
        episode_success = env_state.metrics.get("episode_success", chunk["success"])
        env_state = reset_done(env, env_state, k_reset)
        state = state.replace(
            env_state=env_state, key=key, iteration=state.iteration + 1, env_steps=state.env_steps + n_envs * horizon
        )
        stats = dict(
            episodes=jnp.sum(finished),
            successes=jnp.sum(finished * episode_success),
            unstable=jnp.sum(chunk["unstable"]),
        )
        return state, stats

    return collect_one


def _updater(algo):
    """updates_one(state, hp, gen_params) -> (state, metrics): one agent's updates of an
    iteration, counting them and remembering the first iteration whose update was non-finite."""

    def updates_one(state: TrainState, hp: Hparams, gen_params):
        key, k_upd = jax.random.split(state.key)
        state, metrics, finite, n_updates = algo.update(state, hp, gen_params, k_upd)
        first_bad = jnp.where((state.nonfinite_iteration < 0) & ~finite, state.iteration - 1, state.nonfinite_iteration)
        state = state.replace(key=key, updates=state.updates + n_updates, nonfinite_iteration=first_bad)
        return state, metrics

    return updates_one


def _report_every(iteration, every: int) -> None:
    """A host callback with the iterations done, at every `every`-th iteration (progress only)."""
    jax.lax.cond(
        (iteration + 1) % every == 0,
        lambda: jax.debug.callback(report_progress, iteration + 1),
        lambda: None,
    )


def _interval_metrics(algo, states: TrainState, stats, upd, updated) -> dict:
    """Per-agent metrics of an interval: update metrics averaged over the iterations that
    updated, training episodes and their success, unstable episodes, the algorithm's report."""
    n_updated = jnp.sum(updated, axis=0)
    metrics = {k: jnp.sum(v * updated, axis=0) / jnp.maximum(n_updated, 1.0) for k, v in upd.items()}
    episodes = jnp.sum(stats["episodes"], axis=0)
    metrics["train_episodes"] = episodes
    metrics["train_success_rate"] = jnp.sum(stats["successes"], axis=0) / jnp.maximum(episodes, 1.0)
    metrics["updated_iterations"] = n_updated
    # training episodes the simulation ended by going non-finite (envs/base.py)
    metrics["train_unstable_episodes"] = jnp.sum(stats["unstable"], axis=0)
    metrics.update(jax.vmap(algo.report)(states))
    return metrics


def _interval_program(cfg: TrainConfig, env, policy, algo, progress_ticks: int = 0):
    """The training interval of `algo`: `iters` iterations of collection (every agent) and
    updates when due, under one lax.scan; returns the states and per-agent interval metrics.

    progress_ticks > 0: about that many host callbacks per interval report the iterations done
    (report_progress), so a bar moves inside an interval; they read the iteration counter only.
    """
    iters = cfg.iterations_per_interval(policy.horizon)
    initial_rollouts = cfg.initial_rollout_iterations
    collect_one, updates_one = _collector(cfg, env, policy, algo), _updater(algo)

    def zero_update_metrics(num_agents):
        return {k: jnp.zeros((num_agents,)) for k in algo.metric_names}

    def train_interval(states: TrainState, hp: Hparams, gen_params):
        num_agents = states.iteration.shape[0]

        def body(states, _):
            # Unbatched: every agent of a sweep is at the same iteration.
            iteration = states.iteration[0]
            in_initial_rollouts = iteration < initial_rollouts
            states, stats = jax.vmap(collect_one, in_axes=(0, 0, None, None))(
                states, hp, gen_params, in_initial_rollouts
            )
            if algo.makes_updates:
                due = algo.update_due(iteration)
                states, upd = jax.lax.cond(
                    due,
                    lambda s: jax.vmap(updates_one, in_axes=(0, 0, None))(s, hp, gen_params),
                    lambda s: (s, zero_update_metrics(num_agents)),
                    states,
                )
                updated = jnp.broadcast_to(due, (num_agents,)).astype(jnp.float32)
            else:
                upd, updated = zero_update_metrics(num_agents), jnp.zeros((num_agents,))
            if progress_ticks:
                _report_every(iteration, max(1, iters // progress_ticks))
            return states, (stats, upd, updated)

        states, (stats, upd, updated) = jax.lax.scan(body, states, None, length=iters)
        return states, _interval_metrics(algo, states, stats, upd, updated)

    return train_interval


def _evaluation_programs(env, algo, horizon: int, progress: bool = False, devices: list | None = None):
    """evaluate (the agents' own policies) and evaluate_base (the frozen one): one compiled
    program, the `base` flag traced. devices: CPU devices to split each agent's episodes over
    (dlsrl_jax/host_devices.py), None: one batch."""
    part_axis = None if devices is None else host_devices.EPISODE_AXIS

    # ---- evaluation ---------------------------------------------------------
    def evaluate_one(state: TrainState, hp: Hparams, gen_params, base, episodes):
        """Per-episode success and length of one agent on `episodes` (rollout_episodes).

        base (an unbatched traced bool): the frozen policy (z ~ N(0, I), no injection)
        instead of the agent's own; one compiled program serves both.
        """

        def act(obs, keys):
            return algo.eval_act(state, hp, gen_params, obs, keys, base)

        return rollout_episodes(env, act, episodes, horizon, progress, part_axis)

    def evaluate_any(states, hp, gen_params, base, episodes):
        """Every agent on `episodes`: shared ((n, 2) keys) or per agent ((agents, n, 2) keys)."""
        if episodes.reset_keys.ndim == 3:
            return jax.vmap(lambda s, h, e: evaluate_one(s, h, gen_params, base, e))(states, hp, episodes)
        return jax.vmap(lambda s, h: evaluate_one(s, h, gen_params, base, episodes))(states, hp)

    if devices is None:
        evaluate_jit, place, trim = jax.jit(evaluate_any), lambda tree: tree, lambda out, episodes: out
    else:
        split, place, trim = host_devices.split_episodes(evaluate_any, devices)
        evaluate_jit = jax.jit(split)

    def evaluate(states, hp, gen_params, episodes: episodes_lib.EvalEpisodes):
        """The agents' own policies (the frozen one for algo=base) on `episodes`."""
        return trim(evaluate_jit(*place((states, hp, gen_params, jnp.asarray(not algo.learns), episodes))), episodes)

    def evaluate_base(states, hp, gen_params, episodes: episodes_lib.EvalEpisodes):
        """The frozen base policy, on the same episodes (same compiled program)."""
        return trim(evaluate_jit(*place((states, hp, gen_params, jnp.asarray(True), episodes))), episodes)

    evaluate._cache_size = evaluate_jit._cache_size  # the compile counter the tests read
    evaluate_base._cache_size = evaluate_jit._cache_size

    return evaluate, evaluate_base


def build_programs(
    cfg: TrainConfig, env, policy, progress_ticks: int = 0, evaluation_progress: bool = False
) -> Programs:
    """Compile-ready functions for `cfg` on `env` with the frozen `policy` (progress_ticks: see
    _interval_program; evaluation_progress: evaluations report each chunk step, rollout_episodes;
    only where a bar shows it, since it is a host round-trip per chunk step)."""
    if env.observation_size != policy.obs_dim:
        raise ValueError(f"env observation_size {env.observation_size} != generator obs_dim {policy.obs_dim}")
    if env.action_size != policy.action_dim:
        raise ValueError(f"env action_size {env.action_size} != generator action_dim {policy.action_dim}")
    if policy.matmul_dtype != cfg.matmul_dtype:  # the same params, another static compute precision
        policy = policy.with_matmul_dtype(cfg.matmul_dtype)
    algo = algos.make(cfg, env, policy)
    eval_env = env
    if cfg.episode_end == "time_limit":  # DSRL: training episodes run on after success
        env = time_limit.RunsToTimeLimit(env)
    n_envs = cfg.num_envs
    horizon = policy.horizon
    iters = cfg.iterations_per_interval(horizon)
    initial_rollouts = cfg.initial_rollout_iterations

    # ---- init -------------------------------------------------------------
    def init_one(key, hp: Hparams, gen_params) -> TrainState:
        # The third key once seeded the evaluation; evaluation episodes now come from the
        # eval seed alone (dlsrl_jax/episodes.py). Splitting in 4 keeps the training streams.
        k_agent, k_env, _, k_run = jax.random.split(key, 4)
        params, opt, buffer, algo_state = algo.init(k_agent, hp, gen_params)
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, n_envs))
        i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
        return TrainState(
            params=params,
            opt=opt,
            buffer=buffer,
            env_state=env_state,
            key=k_run,
            iteration=i32(0),
            env_steps=i32(0),
            updates=i32(0),
            nonfinite_iteration=i32(-1),
            algo_state=algo_state,
        )

    init_jit = jax.jit(jax.vmap(init_one, in_axes=(0, 0, None)))

    def init(keys, hp, gen_params=None):
        """Fresh states; gen_params defaults to the policy's (DPPO copies them into its state)."""
        return commit_to_device(init_jit(keys, hp, policy.params if gen_params is None else gen_params))

    devices = host_devices.evaluation_devices(cfg.eval_devices)
    evaluate, evaluate_base = _evaluation_programs(eval_env, algo, horizon, evaluation_progress, devices)
    train_interval = _interval_program(cfg, env, policy, algo, progress_ticks)
    return Programs(
        algorithm=algo,
        iterations_per_interval=iters,
        initial_rollout_iterations=initial_rollouts,
        env_steps_per_iteration=n_envs * horizon,
        init=init,
        train_interval=jax.jit(train_interval, donate_argnums=(0,)),
        evaluate=evaluate,
        evaluate_base=evaluate_base,
        diagnose=None if algo.diagnostics is None else jax.jit(jax.vmap(algo.diagnostics, in_axes=(0, 0, None))),
        evaluation_parts=1 if devices is None else len(devices),
    )


# Compiled programs are reused across runs of one process (tests, notebooks,
# benchmark loops) when nothing that shapes them changed. Only static structure
# goes into the key: seeds, float hyperparameters, steps and paths do not.
_PROGRAMS: dict = {}


def program_key(cfg: TrainConfig) -> TrainConfig:
    """The part of cfg that determines the compiled programs."""
    floats = {k: 0.0 for k in cfg.float_hparams()}
    return dataclasses.replace(
        cfg, out=None, resume=False, checkpoints=True, seed=0, seeds=1, sweep=(), steps=1, eval_seed=0, **floats
    )


def cached_programs(
    cfg: TrainConfig, env, policy, progress_ticks: int = 0, evaluation_progress: bool = False
) -> Programs:
    """build_programs, memoised on (program_key(cfg), env, policy) identity and the progress settings."""
    key = (program_key(cfg), id(env), id(policy), progress_ticks, evaluation_progress)
    hit = _PROGRAMS.get(key)
    if hit is None or hit[0] is not env or hit[1] is not policy:
        hit = (env, policy, build_programs(cfg, env, policy, progress_ticks, evaluation_progress))
        _PROGRAMS[key] = hit
    return hit[2]


def commit_to_device(tree, device=None):
    """Place every array of `tree` on one device, *committed* (as jit outputs are).

    jit's cache key includes whether each argument is committed: a freshly
    initialised state is not, while a loaded policy's params and every output of
    a program fed by them are, so without this the second interval would
    compile the whole training program again (minutes on a CPU).
    """
    return jax.device_put(tree, device if device is not None else jax.local_devices()[0])


def agent_keys(seeds: list[int]) -> jax.Array:
    """One root key per agent, from its integer seed (stacked: (A, key))."""
    return jnp.stack([jax.random.PRNGKey(s) for s in seeds])


def num_agents(states: TrainState) -> int:
    return int(states.iteration.shape[0])


def slice_agent(tree, i: int):
    """The i-th agent's slice of a stacked pytree."""
    return jax.tree.map(lambda x: x[i], tree)
