"""Scripted experts: reactive, pure `(state, rng) -> action` policies.

Each expert reads only `state.obs` (the robomimic low-dim observation), so a
policy cloned from its demonstrations sees everything the expert saw.  The
phase of the task (approach, descend, grasp, carry, place, release) is
inferred from that observation at every step (no hidden memory), which also
makes the experts recover on their own from slips and failed grasps.

Quality "mh" mimics robomimic's multi-human data: each episode draws an
operator (from the key the env draws at reset, `state.info["episode_key"]`) who is proficient or sloppy.  Sloppy operators grasp with
offsets, hesitate (zero actions), move slower, jitter, and sometimes let go
early (a regrasp follows because the expert is reactive), so a few episodes
fail.  The per-episode operator parameters live in the state, drawn at reset,
so the policy stays a pure function of (state, rng).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from envs import rotations as rot
from envs.base import MAX_DPOS, MAX_DROT

QUALITIES = ("clean", "mh")


class Operator(NamedTuple):
  """Per-episode style of the (simulated) human operator."""

  grasp_offset: jax.Array  # (3,) m, added to the grasp point
  yaw_offset: jax.Array  # rad, added to the grasp yaw
  speed: jax.Array  # gain on position commands (1 = proficient)
  noise: jax.Array  # std of gaussian action noise
  hesitate_prob: jax.Array  # per-step probability of a zero action
  drop_prob: jax.Array  # per-step probability of opening while carrying
  hover: jax.Array  # approach height above the grasp point


def clean_operator() -> Operator:
  return Operator(grasp_offset=jnp.zeros(3), yaw_offset=jnp.zeros(()), speed=jnp.ones(()),
                  noise=jnp.zeros(()), hesitate_prob=jnp.zeros(()), drop_prob=jnp.zeros(()),
                  hover=jnp.full((), 0.07))


def sample_operator(rng: jax.Array) -> Operator:
  """An MH operator: 1/2 proficient, 1/3 average, 1/6 sloppy (robomimic MH tiers)."""
  k_tier, k_off, k_yaw, k_speed, k_hover = jax.random.split(rng, 5)
  tier = jax.random.choice(k_tier, 3, p=jnp.array([0.5, 1 / 3, 1 / 6]))
  # per-tier scale of the imperfections: proficient, average, sloppy
  off_scale = jnp.array([0.002, 0.006, 0.01])[tier]
  yaw_scale = jnp.array([0.03, 0.12, 0.25])[tier]
  speed_lo = jnp.array([0.8, 0.5, 0.35])[tier]
  noise = jnp.array([0.05, 0.15, 0.3])[tier]
  hesitate = jnp.array([0.01, 0.05, 0.12])[tier]
  drop = jnp.array([0.0, 0.003, 0.01])[tier]
  off = jax.random.uniform(k_off, (3,), minval=-1.0, maxval=1.0) * off_scale * jnp.array([1, 1, 0.5])
  return Operator(
      grasp_offset=off,
      yaw_offset=jax.random.uniform(k_yaw, (), minval=-1.0, maxval=1.0) * yaw_scale,
      speed=jax.random.uniform(k_speed, (), minval=speed_lo, maxval=1.0),
      noise=noise, hesitate_prob=hesitate, drop_prob=drop,
      hover=jax.random.uniform(k_hover, (), minval=0.05, maxval=0.12),
  )


# --- observation parsing --------------------------------------------------
def _robot(obs, k):
  eef = obs[k:k + 3]
  q = obs[k + 3:k + 7]  # xyzw
  hand = rot.quat_to_mat(jnp.concatenate([q[3:], q[:3]]))
  opening = obs[k + 7] - obs[k + 8]
  return eef, hand, opening


def _yaw_of(mat):
  return jnp.arctan2(mat[1, 0], mat[0, 0])


def _wrap_period(x, period):
  """Wrap x to [-period/2, period/2)."""
  return jnp.mod(x + period / 2, period) - period / 2


def _obj_mat(q_xyzw):
  return rot.quat_to_mat(jnp.concatenate([q_xyzw[3:], q_xyzw[:3]]))


def _pose_action(eef, hand, target_pos, yaw_err, grip, speed=1.0):
  """Action moving the eef toward target_pos, turning by yaw_err, hand down."""
  a_pos = jnp.clip((target_pos - eef) / MAX_DPOS * speed, -1.0, 1.0)
  tilt = jnp.cross(hand[:, 2], jnp.array([0.0, 0.0, -1.0]))  # keep fingers pointing down
  rotvec = tilt + jnp.array([0.0, 0.0, 1.0]) * yaw_err
  a_rot = jnp.clip(rotvec / MAX_DROT, -1.0, 1.0)
  return jnp.concatenate([a_pos, a_rot, jnp.atleast_1d(grip)])


def _descend_height(xy_err, yaw_err, hover, xy_tol=0.004, yaw_tol=0.05):
  """Height above the grasp point: hover until aligned, then funnel down."""
  h_xy = jnp.clip((xy_err - xy_tol) / 0.01, 0.0, 1.0)
  h_yaw = jnp.clip((jnp.abs(yaw_err) - yaw_tol) / 0.1, 0.0, 1.0)
  return hover * jnp.maximum(h_xy, h_yaw)


# --- Lift -----------------------------------------------------------------
def lift_policy(obs, op: Operator):
  cube = obs[0:3]
  cube_mat = _obj_mat(obs[3:7])
  eef, hand, opening = _robot(obs, 10)
  grasp_point = cube + op.grasp_offset
  rel = grasp_point - eef
  hand_yaw = _yaw_of(hand)
  # the cube is symmetric under quarter turns: grasp across the nearest faces
  yaw_err = _wrap_period(_yaw_of(cube_mat) + op.yaw_offset - hand_yaw, jnp.pi / 2)
  xy_err = jnp.linalg.norm(rel[:2])
  held = (opening < 0.05) & (opening > 0.03) & (jnp.linalg.norm(cube - eef) < 0.03)
  reached = jnp.linalg.norm(rel) < 0.01
  dz = _descend_height(xy_err, yaw_err, op.hover)
  target = grasp_point + jnp.array([0.0, 0.0, 1.0]) * dz
  lift_target = jnp.concatenate([eef[:2], jnp.array([1.0])])
  target = jnp.where(held, lift_target, target)
  grip = jnp.where(held | reached, 1.0, -1.0)
  yaw_cmd = jnp.where(held, 0.0, yaw_err)
  return _pose_action(eef, hand, target, yaw_cmd, grip, op.speed), held


_POLICIES = {"lift_mjx": lift_policy}


def _noisy(action, held, op: Operator, rng):
  """Apply an operator's imperfections to a clean action."""
  k_noise, k_hes, k_drop = jax.random.split(rng, 3)
  noisy = action.at[:6].add(op.noise * jax.random.normal(k_noise, (6,)))
  hesitate = jax.random.uniform(k_hes) < op.hesitate_prob
  noisy = jnp.where(hesitate, noisy.at[:6].set(0.0), noisy)
  drop = held & (jax.random.uniform(k_drop) < op.drop_prob)
  noisy = noisy.at[6].set(jnp.where(drop, -1.0, noisy[6]))
  return jnp.clip(noisy, -1.0, 1.0)


def operator_of(state, quality: str) -> Operator:
  """The episode's operator, drawn from the env's per-episode key."""
  if quality == "clean":
    return clean_operator()
  return sample_operator(jax.random.fold_in(state.info["episode_key"], 17))


def make_expert(name: str, quality: str = "clean"):
  if name not in _POLICIES:
    raise ValueError(f"no expert for {name!r}; available: {sorted(_POLICIES)}")
  if quality not in QUALITIES:
    raise ValueError(f"quality must be one of {QUALITIES}, got {quality!r}")
  policy = _POLICIES[name]

  def expert(state, rng):
    op = operator_of(state, quality)
    action, held = policy(state.obs, op)
    if quality == "clean":
      return action
    return _noisy(action, held, op, rng)

  return expert
