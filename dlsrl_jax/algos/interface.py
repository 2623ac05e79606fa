"""What the interval scaffold of `dlsrl_jax/loop.py` needs from an RL algorithm.

The scaffold owns everything that is the same for every algorithm: the
training state's counters and keys, the vectorised envs (a chunk of H actions
per iteration, resets with fresh keys), the `lax.scan` over iterations of an
interval, the agent axis (`vmap`), the seeded evaluation episodes, metrics and
checkpoints. An algorithm says how it acts, what it keeps from a transition,
when and how it updates, and how it acts at evaluation. Every function below
works on ONE agent (the scaffold vmaps it) and is pure: the frozen
generator's params are an argument, never part of what an optimiser holds.

A transition (what `store` receives) is a dict of (N,)-batched arrays over
the training envs: obs, actions (N, H, d_a), reward (summed over the executed
steps of the chunk), next_obs (before any reset), discount_steps (executed
steps k), terminal (1 where the episode ended with no bootstrap: done and not
truncated; with `episode_end="time_limit"`, the default, that is the time limit, with
"success" the first success), done (the episode ended: its time limit, or with
"success" also its first success), success, episode_steps (the env's step counter
after the chunk).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

REPLAY_FIELDS = ("obs", "actions", "reward", "next_obs", "discount_steps", "terminal")


class AlgoInit(NamedTuple):
    """The algorithm's part of a fresh training state (loop.TrainState fields)."""

    params: Any  # what is learned (and what checkpoints/best keeps)
    opt: Any  # optimiser states
    buffer: Any  # replay buffer or rollout storage (replay.ReplayBuffer)
    algo_state: Any = None  # anything else the algorithm carries (JSRL's curriculum), or None


def no_report(state) -> dict:
    """The default `report`: no extra columns."""
    del state
    return {}


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """An RL algorithm on the interval scaffold (all functions per agent, jit- and vmap-able).

    init(key, hp, gen_params) -> AlgoInit
    act(state, hp, gen_params, obs, keys, in_initial_rollouts) -> (actions (N, H, d_a) in [-1, 1], aux dict)
        keys: two independent keys (the policy's draw, the base policy's noise draw);
        in_initial_rollouts: unbatched bool, the run is in its initial rollouts (the base policy acts).
    store(state, hp, transition, aux) -> state      (buffer, algo_state)
    update_due(iteration) -> unbatched bool         (iteration: int32 before this one's collection)
    update(state, hp, gen_params, key) -> (state, metrics {name: scalar}, finite bool, gradient steps)
    eval_act(state, hp, gen_params, obs, keys, base) -> actions
        obs (n, obs_dim) of n evaluation episodes, keys (n, 2) each episode's own acting key
        for this chunk (dlsrl_jax/episodes.py: an episode's noise does not depend on its
        batch); base: unbatched bool, the frozen base policy (z ~ N(0, I) drawn from each
        episode's key, no injection) instead, so every algorithm's base row is the same.
    report(state) -> {name: scalar}: extra metrics.jsonl columns read at the end of an interval.
    diagnostics(state, hp, gen_params) -> {name: scalar} or None: columns of each evaluation row,
        computed by their own program after the evaluation (the training program is untouched).
    """

    name: str
    learns: bool  # False: only the frozen policy is evaluated (algo=base)
    makes_updates: bool  # False compiles no update branch (e.g. UTD 0)
    metric_names: tuple[str, ...]  # the update metrics, columns of metrics.jsonl
    init: Callable[..., AlgoInit]
    act: Callable[..., tuple[Any, dict]]
    store: Callable[..., Any]
    update_due: Callable[..., Any]
    update: Callable[..., tuple[Any, dict, Any, Any]]
    eval_act: Callable[..., Any]
    report: Callable[..., dict] = no_report
    diagnostics: Callable[..., dict] | None = None


def replay_row(transition: dict) -> dict:
    """The fields of a transition that a replay row of chunk transitions holds."""
    return {k: transition[k] for k in REPLAY_FIELDS}


def empty_replay_row(obs_dim: int, chunk_shape: tuple[int, int]) -> dict:
    """One replay row of zeros (unbatched), the shape of `replay_row`'s output."""
    return dict(
        obs=jnp.zeros((obs_dim,)),
        actions=jnp.zeros(chunk_shape),
        reward=jnp.zeros(()),
        next_obs=jnp.zeros((obs_dim,)),
        discount_steps=jnp.zeros(()),
        terminal=jnp.zeros(()),
    )


def base_policy_chunks(policy, gen_params, obs, keys):
    """The frozen base policy's evaluation chunks: z ~ N(0, I) from each episode's key, no injection.

    The same draws as the DLSRL family's base evaluation (algos/dlsrl/latents.py prior_latents per episode),
    so the base row is the same for every algorithm.
    """
    z = jax.vmap(lambda k: jax.random.normal(k, (1, policy.horizon, policy.action_dim))[0])(keys)
    return policy.sample(jax.lax.stop_gradient(gen_params), obs, z)
