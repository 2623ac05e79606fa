"""JSRL's curriculum over the guide's share h of each episode (Uchendu et al. 2023, JSRL-Curriculum).

The guide (the frozen base policy) acts for the first h steps of an episode,
the exploration agent for the rest. h steps down through n + 1 values

    h_i = round(h_0 (n - i) / n),   i = 0 .. n   (h_n = 0: the agent alone)

and the curriculum moves from stage i to i + 1 once the *recent* training
success rate (the last `window` finished training episodes of stage i)
reaches `tolerance` x the previous stage's. The paper gives the rule (move on
when the combined policy's performance holds up) but no numbers; ours:

- stage -1 (the run's initial iterations): the guide acts alone (h = the
  episode limit); its training episodes give h_0 (their mean length, unless
  `start_steps` is set) and the reference success rate that stage 0 must
  reach;
- the success rate a stage reached when it ended is the next stage's
  reference;
- the window is per stage (emptied when a stage begins), so a stage lasts at
  least `window` episodes.

Everything is an int/float pytree updated inside the compiled program; the
last stage (h = 0) is final.
"""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class CurriculumSpec:
    """The static settings of the curriculum (cfg.jsrl: configs/train.py JsrlConfig)."""

    stages: int  # n
    tolerance: float
    window: int  # W finished episodes
    start_steps: int  # h_0; 0 = measured over the guide-alone phase
    max_episode_steps: int


@struct.dataclass
class Curriculum:
    """Curriculum state of one agent (int32 / float32 scalars, the window (W,))."""

    stage: jax.Array  # -1 while the guide acts alone, then 0 .. n
    start_steps: jax.Array  # h_0 once stage 0 began
    reference: jax.Array  # the success rate this stage must reach (x tolerance)
    window: jax.Array  # (W,) success (1/0) of the stage's last finished episodes
    filled: jax.Array  # entries of the window that hold an episode
    cursor: jax.Array  # next slot of the window
    guide_episodes: jax.Array  # finished episodes of the guide-alone phase
    guide_successes: jax.Array
    guide_length: jax.Array  # their summed lengths


def init_curriculum(spec: CurriculumSpec) -> Curriculum:
    i32, f32 = (lambda v: jnp.asarray(v, jnp.int32)), (lambda v: jnp.asarray(v, jnp.float32))
    return Curriculum(
        stage=i32(-1),
        start_steps=i32(spec.max_episode_steps),
        reference=f32(0.0),
        window=jnp.zeros((spec.window,), jnp.float32),
        filled=i32(0),
        cursor=i32(0),
        guide_episodes=f32(0.0),
        guide_successes=f32(0.0),
        guide_length=f32(0.0),
    )


def guide_steps(spec: CurriculumSpec, cur: Curriculum) -> jax.Array:
    """h of the current stage (int32): the episode limit at stage -1, h_i = round(h_0 (n-i)/n)."""
    n = spec.stages
    h = (cur.start_steps * (n - cur.stage) + n // 2) // n
    return jnp.where(cur.stage < 0, spec.max_episode_steps, h).astype(jnp.int32)


def recent_success(cur: Curriculum) -> jax.Array:
    """Success rate over the filled part of the window (0 when it is empty)."""
    valid = jnp.arange(cur.window.shape[0]) < cur.filled
    return jnp.sum(cur.window * valid) / jnp.maximum(cur.filled, 1)


def push_episodes(cur: Curriculum, finished: jax.Array, success: jax.Array) -> Curriculum:
    """Write the success of this iteration's finished episodes into the ring window.

    finished, success: (N,) 0/1 over the envs. When more than W finish at once, the
    last W (in env order) are kept, so every written slot is distinct.
    """
    w = cur.window.shape[0]
    mask = finished > 0
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1
    count = jnp.sum(mask.astype(jnp.int32))
    keep = mask & (rank >= count - w)
    slots = jnp.where(keep, (cur.cursor + rank) % w, w)  # slot w is out of range: dropped
    window = cur.window.at[slots].set(success.astype(jnp.float32), mode="drop")
    return cur.replace(window=window, filled=jnp.minimum(cur.filled + count, w), cursor=(cur.cursor + count) % w)


def _begin_stage(cur: Curriculum, stage, reference) -> Curriculum:
    return cur.replace(
        stage=jnp.asarray(stage, jnp.int32),
        reference=jnp.asarray(reference, jnp.float32),
        filled=jnp.zeros((), jnp.int32),
        cursor=jnp.zeros((), jnp.int32),
    )


def record_episodes(
    spec: CurriculumSpec,
    cur: Curriculum,
    finished: jax.Array,
    success: jax.Array,
    lengths: jax.Array,
    guide_phase_ends: jax.Array,
) -> Curriculum:
    """The curriculum after one iteration's finished training episodes.

    finished, success: (N,) 0/1; lengths: (N,) the episodes' step counts;
    guide_phase_ends (bool): the next iteration is past the initial iterations, so
    stage 0 begins now (if it has not yet). A stage ends when its window is full and
    recent_success >= tolerance x reference; the last stage never ends.
    """
    chex.assert_equal_shape([finished, success, lengths])
    done = finished > 0
    guiding = cur.stage < 0
    cur = cur.replace(
        guide_episodes=cur.guide_episodes + guiding * jnp.sum(done),
        guide_successes=cur.guide_successes + guiding * jnp.sum(done * success),
        guide_length=cur.guide_length + guiding * jnp.sum(done * lengths),
    )
    pushed = push_episodes(cur, finished, success)
    cur = jax.tree.map(lambda a, b: jnp.where(guiding, a, b), cur, pushed)
    rate = recent_success(cur)
    advance = (
        ~guiding & (cur.stage < spec.stages) & (cur.filled >= spec.window) & (rate >= spec.tolerance * cur.reference)
    )
    cur = jax.tree.map(lambda a, b: jnp.where(advance, a, b), _begin_stage(cur, cur.stage + 1, rate), cur)
    # Stage 0: h_0 and the reference from the guide-alone phase.
    any_guide = cur.guide_episodes > 0
    measured = jnp.where(
        any_guide, jnp.round(cur.guide_length / jnp.maximum(cur.guide_episodes, 1.0)), spec.max_episode_steps
    ).astype(jnp.int32)
    start = measured if spec.start_steps == 0 else jnp.int32(spec.start_steps)
    first = _begin_stage(cur, 0, cur.guide_successes / jnp.maximum(cur.guide_episodes, 1.0))
    first = first.replace(start_steps=jnp.minimum(start, spec.max_episode_steps))
    begin = guiding & guide_phase_ends
    return jax.tree.map(lambda a, b: jnp.where(begin, a, b), first, cur)
