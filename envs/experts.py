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
    noise: jax.Array  # std of white action noise
    wobble: jax.Array  # amplitude of slow sinusoidal drift of the commands (curvy paths)
    wobble_freq: jax.Array  # (3,) cycles per control step
    wobble_phase: jax.Array  # (3,)
    hesitate_frac: jax.Array  # fraction of the time spent in hesitation bursts (zero actions)
    hesitate_phase: jax.Array
    drop_prob: jax.Array  # per-step probability of opening the gripper while carrying
    hover: jax.Array  # approach height above the grasp point


def clean_operator() -> Operator:
    z = jnp.zeros(())
    return Operator(
        grasp_offset=jnp.zeros(3),
        yaw_offset=z,
        speed=jnp.ones(()),
        noise=z,
        wobble=z,
        wobble_freq=jnp.zeros(3),
        wobble_phase=jnp.zeros(3),
        hesitate_frac=z,
        hesitate_phase=z,
        drop_prob=z,
        hover=jnp.full((), 0.07),
    )


# robomimic MH has 3 operator tiers ("better", "okay", "worse"); the mixture
# weights and per-tier imperfection scales below are this port's choice.
MH_TIER_PROBS = (0.5, 1 / 3, 1 / 6)


def sample_operator(rng: jax.Array) -> Operator:
    """An MH operator: proficient, average or sloppy (robomimic MH's three tiers)."""
    ks = jax.random.split(rng, 8)
    tier = jax.random.choice(ks[0], 3, p=jnp.asarray(MH_TIER_PROBS))
    pick = lambda values: jnp.asarray(values)[tier]
    off = jax.random.uniform(ks[1], (3,), minval=-1.0, maxval=1.0) * pick([0.002, 0.005, 0.008])
    return Operator(
        grasp_offset=off * jnp.array([1.0, 1.0, 0.5]),
        yaw_offset=jax.random.uniform(ks[2], (), minval=-1.0, maxval=1.0) * pick([0.03, 0.1, 0.2]),
        speed=jax.random.uniform(ks[3], (), minval=pick([0.8, 0.55, 0.4]), maxval=1.0),
        noise=pick([0.02, 0.05, 0.08]),
        wobble=pick([0.05, 0.15, 0.3]),
        wobble_freq=jax.random.uniform(ks[4], (3,), minval=0.01, maxval=0.06),
        wobble_phase=jax.random.uniform(ks[5], (3,), minval=0.0, maxval=2 * jnp.pi),
        hesitate_frac=pick([0.02, 0.08, 0.15]),
        hesitate_phase=jax.random.uniform(ks[6], (), minval=0.0, maxval=2 * jnp.pi),
        drop_prob=pick([0.0, 0.002, 0.006]),
        hover=jax.random.uniform(ks[7], (), minval=0.05, maxval=0.12),
    )


# --- observation parsing --------------------------------------------------
def _robot(obs, k):
    eef = obs[k : k + 3]
    q = obs[k + 3 : k + 7]  # xyzw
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


# --- Can -------------------------------------------------------------------
CAN_DROP = (0.2, 0.40)  # where the can is set down (centre of the target quadrant)
CAN_CARRY_Z = 1.0  # eef height while carrying over the bin walls
CAN_RELEASE_Z = 0.875  # open when the can centre is this low over the drop point


def can_policy(obs, op: Operator):
    can = obs[0:3]
    can_mat = _obj_mat(obs[3:7])
    eef, hand, opening = _robot(obs, 14)
    hand_yaw = _yaw_of(hand)
    up = jnp.array([0.0, 0.0, 1.0])
    dist = jnp.linalg.norm(can - eef)
    held = (opening < 0.056) & (opening > 0.036) & (dist < 0.03)
    # approach and grasp (octagonal can: grasp across the nearest pair of flats)
    grasp_point = can + op.grasp_offset
    rel = grasp_point - eef
    yaw_err = _wrap_period(_yaw_of(can_mat) + op.yaw_offset - hand_yaw, jnp.pi / 4)
    dz = _descend_height(jnp.linalg.norm(rel[:2]), yaw_err, op.hover)
    approach = grasp_point + up * dz
    closing = (jnp.linalg.norm(rel) < 0.01) | ((opening < 0.075) & (dist < 0.02))
    # carry: up over the walls, across, down, release
    drop = jnp.asarray(CAN_DROP) + 3.0 * op.grasp_offset[:2]
    to_drop = drop - can[:2]
    near_drop = jnp.linalg.norm(to_drop) < 0.015
    high = can[2] > 0.93
    carry_xy = eef[:2] + jnp.where(high | near_drop, 1.0, 0.0) * to_drop
    carry_z = jnp.where(near_drop, eef[2] - 0.04, CAN_CARRY_Z)
    carry = jnp.concatenate([carry_xy, carry_z[None]])
    release = near_drop & (can[2] < CAN_RELEASE_Z)
    # after release: move away (success needs the gripper released and away)
    placed = (can[0] > 0.1) & (can[0] < 0.295) & (can[1] > 0.28) & (can[1] < 0.525) & (can[2] < 0.9)
    retreat = eef + up * 0.1
    target = jnp.where(held, carry, jnp.where(placed, retreat, approach))
    grip = jnp.where(held, jnp.where(release, -1.0, 1.0), jnp.where(closing & ~placed, 1.0, -1.0))
    yaw_cmd = jnp.where(held | placed, 0.0, yaw_err)
    return _pose_action(eef, hand, target, yaw_cmd, grip, op.speed), held & ~release


# --- Square ------------------------------------------------------------------
PEG_XY = (0.23, 0.1)
HANDLE_OFFSET = 0.054  # handle centre along the nut's x axis
NUT_CARRY_Z = 1.06  # nut centre height that clears the peg top (1.02)


def square_policy(obs, op: Operator):
    nut = obs[0:3]
    nut_mat = _obj_mat(obs[3:7])
    eef, hand, opening = _robot(obs, 14)
    hand_yaw = _yaw_of(hand)
    up = jnp.array([0.0, 0.0, 1.0])
    handle = nut + nut_mat @ jnp.array([HANDLE_OFFSET, 0.0, 0.0])
    hdist = jnp.linalg.norm(handle - eef)
    held = (opening < 0.03) & (opening > 0.01) & (hdist < 0.03)
    # approach the handle, fingers across its width (symmetric under a half turn)
    grasp_point = handle + jnp.array([0.0, 0.0, 0.008]) + op.grasp_offset * jnp.array([1.0, 0.4, 1.0])
    rel = grasp_point - eef
    nut_yaw = _yaw_of(nut_mat)
    yaw_err = _wrap_period(nut_yaw + op.yaw_offset - hand_yaw, jnp.pi)
    dz = _descend_height(jnp.linalg.norm(rel[:2]), yaw_err, op.hover)
    approach = grasp_point + up * dz
    closing = (jnp.linalg.norm(rel) < 0.01) | ((opening < 0.075) & (hdist < 0.02))
    # carry: lift above the peg, turn the nut square to the peg, centre, lower
    to_peg = jnp.asarray(PEG_XY) - nut[:2]
    off_peg = jnp.linalg.norm(to_peg)
    nut_turn = _wrap_period(-nut_yaw, jnp.pi / 2)
    on_peg_already = nut[2] < 1.03
    aligned = jnp.where(
        on_peg_already, (off_peg < 0.007) & (jnp.abs(nut_turn) < 0.1), (off_peg < 0.004) & (jnp.abs(nut_turn) < 0.05)
    )
    high = nut[2] > NUT_CARRY_Z - 0.015
    carry_xy = eef[:2] + jnp.where(high | aligned, 1.0, 0.0) * to_peg
    carry_z = jnp.where(aligned, eef[2] - 0.04, eef[2] + (NUT_CARRY_Z - nut[2]))
    carry = jnp.concatenate([carry_xy, carry_z[None]])
    release = aligned & (nut[2] < 0.88)
    placed = (off_peg < 0.03) & (nut[2] < 0.87)
    retreat = eef + up * 0.1
    target = jnp.where(held, carry, jnp.where(placed, retreat, approach))
    grip = jnp.where(held, jnp.where(release, -1.0, 1.0), jnp.where(closing & ~placed, 1.0, -1.0))
    yaw_cmd = jnp.where(held, nut_turn, jnp.where(placed, 0.0, yaw_err))
    return _pose_action(eef, hand, target, yaw_cmd, grip, op.speed), held & ~release


def _noisy(action, held, op: Operator, step, rng):
    """Apply an operator's imperfections to a clean action at control step `step`.

    Slow drift and hesitation bursts are functions of the step and the
    operator's phases (so they are temporally correlated without memory);
    white noise and drops come from `rng`.
    """
    k_noise, k_drop = jax.random.split(rng)
    t = step.astype(jnp.float32)
    # drift proportional to the commanded motion: curvy paths that still converge
    motion = jnp.clip(jnp.linalg.norm(action[:3]), 0.0, 1.0)
    drift = op.wobble * motion * jnp.sin(2 * jnp.pi * op.wobble_freq * t + op.wobble_phase)
    noisy = action.at[:3].add(drift).at[:6].add(op.noise * jax.random.normal(k_noise, (6,)))
    # a burst of zero actions when a slow sinusoid exceeds the level giving
    # `hesitate_frac` of the time above it
    level = jnp.cos(jnp.pi * op.hesitate_frac)
    hesitate = jnp.sin(2 * jnp.pi * 0.011 * t + op.hesitate_phase) > level
    noisy = jnp.where(hesitate, noisy.at[:6].set(0.0), noisy)
    drop = held & (jax.random.uniform(k_drop) < op.drop_prob)
    noisy = noisy.at[6].set(jnp.where(drop, -1.0, noisy[6]))
    return jnp.clip(noisy, -1.0, 1.0)


def operator_of(state, quality: str) -> Operator:
    """The episode's operator, drawn from the env's per-episode key."""
    if quality == "clean":
        return clean_operator()
    return sample_operator(jax.random.fold_in(state.info["episode_key"], 17))


def make_expert(policy, quality: str = "clean"):
    """The expert `(state, rng) -> action` of a task's clean `policy(obs, operator)` (its registry
    entry, configs/tasks.py) at `quality`: the clean operator, or each episode's MH operator."""
    if quality not in QUALITIES:
        raise ValueError(f"quality must be one of {QUALITIES}, got {quality!r}")

    def expert(state, rng):
        op = operator_of(state, quality)
        action, held = policy(state.obs, op)
        if quality == "clean":
            return action
        return _noisy(action, held, op, state.info["steps"], rng)

    return expert
