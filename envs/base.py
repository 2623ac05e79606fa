"""brax-compatible base class shared by the hand tasks.

`HandTaskEnv` turns robomimic's 7-D OSC_POSE-like action into set-points of
the floating hand's position servos, runs `SUBSTEPS` MJX physics steps, and
assembles the robomimic low-dim observation:

  object (task specific) | eef_pos (3) | eef_quat (4, xyzw) | gripper_qpos (2)

Action semantics (as robosuite's OSC_POSE with `control_delta=True`):
  * a[0:3] * 0.05 m is added to the *current* end-effector position;
  * a[3:6] * 0.5 rad is an axis-angle rotation (world frame) applied to the
    *current* end-effector orientation;
  * sign(a[6]) moves the gripper command g in [-1 (open), 1 (closed)] by
    0.4 (0.2 of its range) per step; the finger set-points follow g.
The resulting targets are kept in `State.info` and held during the substeps.
"""

from __future__ import annotations

import abc
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from envs import rotations as rot
from envs import scene

MAX_DPOS = 0.05  # m per control step
MAX_DROT = 0.5  # rad per control step
GRIPPER_SPEED = 0.4  # change of g in [-1, 1] per step (0.2 of the range)


class HandTaskEnv(Env):
  """One robomimic-like task with the floating parallel-jaw hand.

  Subclasses set `name`, `obj_body`, `horizon`, `obs_object_size` and
  implement `_spawn`, `_object_obs`, `_success` and `_dense_reward`.
  """

  name: str = ""
  obj_body: str = ""
  horizon: int = 0
  obs_object_size: int = 0

  def __init__(self, xml: str, hand_start, workspace_lo, workspace_hi,
               reward: str = "sparse"):
    if reward not in ("sparse", "dense"):
      raise ValueError(f"reward must be 'sparse' or 'dense', got {reward!r}")
    self.reward_type = reward
    self.xml = xml
    self.mj_model = mujoco.MjModel.from_xml_string(xml)
    self.sys = mjx.put_model(self.mj_model, impl="jax")
    m = self.mj_model
    jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
    self._slide_adr = np.array([m.jnt_qposadr[jid(n)] for n in ("hand_x", "hand_y", "hand_z")])
    self._hinge_adr = np.array([m.jnt_qposadr[jid(n)] for n in ("hand_rx", "hand_ry", "hand_rz")])
    self._finger_adr = np.array([m.jnt_qposadr[jid(n)] for n in ("finger_left", "finger_right")])
    self._obj_qadr = int(m.jnt_qposadr[m.body_jntadr[self.body_id(self.obj_body)]])
    self._obj_vadr = int(m.jnt_dofadr[m.body_jntadr[self.body_id(self.obj_body)]])
    self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "grip_site")
    self._hand_body = self.body_id("hand")
    self._obj_id = self.body_id(self.obj_body)
    self._base_pos0 = np.asarray(hand_start, np.float32)
    self._ws_lo = jnp.asarray(workspace_lo, jnp.float32)
    self._ws_hi = jnp.asarray(workspace_hi, jnp.float32)
    # Rotation of the hand body at zero hinge angles (pointing down).
    self._hand_r0 = np.asarray(
        rot.quat_to_mat(jnp.asarray([float(v) for v in scene.HAND_QUAT.split()])))
    # geom ids of the finger pads (for grasp detection from contacts)
    gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
    self._pad_geoms = (gid("pad_left"), gid("pad_right"))

  # --- brax Env interface -------------------------------------------------
  @property
  def observation_size(self) -> int:
    return self.obs_object_size + 9

  @property
  def action_size(self) -> int:
    return 7

  @property
  def backend(self) -> str:
    return "mjx"

  @property
  def max_episode_steps(self) -> int:
    return self.horizon

  @property
  def control_dt(self) -> float:
    return scene.CONTROL_DT

  def body_id(self, name: str) -> int:
    i = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
    if i < 0:
      raise ValueError(f"no body named {name!r}")
    return i

  # --- task hooks (each task file implements all four) ---------------------
  @abc.abstractmethod
  def _spawn(self, rng):
    """Returns (object qpos (7,), task info dict) for a fresh episode."""

  @abc.abstractmethod
  def _object_obs(self, d, info, eef_pos, eef_quat):
    """The task's `object` part of the robomimic observation."""

  @abc.abstractmethod
  def _success(self, d, info):
    """1.0 where the task's success predicate holds in the simulated state."""

  @abc.abstractmethod
  def _dense_reward(self, d, info):
    """The staged reward (reach, grasp, lift, hover), behind reward="dense"."""

  def _model(self, info):
    """The mjx.Model for this episode (tasks may randomise fields via info)."""
    return self.sys

  # --- helpers --------------------------------------------------------------
  def eef_pos(self, d):
    return d.site_xpos[self._site]

  def eef_quat(self, d):
    """World wxyz quaternion of the end effector (= the hand body)."""
    return d.xquat[self._hand_body]

  def obj_pos(self, d):
    return d.xpos[self._obj_id]

  def obj_quat(self, d):
    return d.xquat[self._obj_id]

  def gripper_qpos(self, d):
    return d.qpos[self._finger_adr]

  def pads_touching(self, d, geom_ids) -> jax.Array:
    """(2,) bool: does each finger pad touch any geom in `geom_ids`?"""
    c = d._impl.contact
    g1, g2 = c.geom[:, 0], c.geom[:, 1]
    near = c.dist < 1e-3
    obj = jnp.isin(g1, jnp.asarray(geom_ids)) | jnp.isin(g2, jnp.asarray(geom_ids))
    out = []
    for pad in self._pad_geoms:
      out.append(jnp.any(near & obj & ((g1 == pad) | (g2 == pad))))
    return jnp.stack(out)

  def _hand_ctrl(self, pos_target, quat_target, hinge_prev, grip):
    """Actuator set-points for an eef pose target and gripper command g."""
    m = self._hand_r0.T @ rot.quat_to_mat(quat_target)
    euler = rot.mat_to_euler_xyz(m)
    # Rx(a)Ry(b)Rz(c) = Rx(a+pi)Ry(pi-b)Rz(c+pi): of the two Euler branches,
    # and of all 2 pi-equivalent angles, take the one nearest to the previous
    # set-point, so the servos never spin the hand round to reach the target.
    alt = euler + jnp.array([jnp.pi, 0.0, jnp.pi]) + jnp.array([0.0, jnp.pi - 2 * euler[1], 0.0])
    near = hinge_prev + rot.wrap_angle(euler - hinge_prev)
    near_alt = hinge_prev + rot.wrap_angle(alt - hinge_prev)
    use_alt = jnp.sum((near_alt - hinge_prev) ** 2) < jnp.sum((near - hinge_prev) ** 2)
    euler = jnp.where(use_alt, near_alt, near)
    origin = pos_target - rot.rotate(quat_target, jnp.array([0.0, 0.0, scene.EEF_OFFSET]))
    slide = origin - self._base_pos0
    finger = scene.FINGER_RANGE * (1.0 - grip) / 2.0
    ctrl = jnp.concatenate([slide, euler, jnp.stack([finger, -finger])])
    return ctrl, euler

  def _obs(self, d, info):
    eef_pos, eef_quat = self.eef_pos(d), self.eef_quat(d)
    obj = self._object_obs(d, info, eef_pos, eef_quat)
    return jnp.concatenate([obj, eef_pos, rot.wxyz_to_xyzw(eef_quat),
                            self.gripper_qpos(d)]).astype(jnp.float32)

  # --- reset / step -----------------------------------------------------------
  def reset(self, rng: jax.Array) -> State:
    rng_hand, rng_obj, rng_episode = jax.random.split(rng, 3)
    obj_qpos, task_info = self._spawn(rng_obj)
    info = dict(task_info)
    # per-episode key for anything episode-wide that is not physics (e.g. the
    # operator style of the MH expert, see envs/experts.py)
    info["episode_key"] = jax.random.key_data(rng_episode) if jnp.issubdtype(
        rng_episode.dtype, jax.dtypes.prng_key) else rng_episode
    hand_noise = jax.random.uniform(rng_hand, (3,), minval=-0.02, maxval=0.02)
    start = jnp.asarray(self._base_pos0) + hand_noise
    qpos = jnp.zeros(self.mj_model.nq)
    qpos = qpos.at[self._slide_adr].set(start - self._base_pos0)
    qpos = qpos.at[self._finger_adr].set(jnp.array([scene.FINGER_RANGE, -scene.FINGER_RANGE]))
    qpos = qpos.at[self._obj_qadr:self._obj_qadr + 7].set(obj_qpos)
    hinge0 = jnp.zeros(3)
    ctrl = jnp.concatenate([start - self._base_pos0, hinge0,
                            jnp.array([scene.FINGER_RANGE, -scene.FINGER_RANGE])])
    sys = self._model(info)
    d = mjx.make_data(sys, impl="jax").replace(qpos=qpos, ctrl=ctrl)
    # kinematics only (positions, frames): all the observation and the success
    # predicate need; the first step runs the full physics pipeline.  Much
    # cheaper to compile and run than mjx.forward.
    d = mjx.kinematics(sys, d)
    eef = self.eef_pos(d)
    info.update(
        steps=jnp.zeros((), jnp.int32),
        truncation=jnp.zeros(()),
        target_pos=eef,
        target_quat=self.eef_quat(d),
        hinge_target=hinge0,
        grip=-jnp.ones(()),
    )
    success = self._success(d, info)
    obs = self._obs(d, info)
    metrics = {"success": success}
    return State(pipeline_state=d, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()),
                 metrics=metrics, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    a = jnp.clip(action.astype(jnp.float32), -1.0, 1.0)
    d = state.pipeline_state
    info = dict(state.info)
    pos_target = jnp.clip(self.eef_pos(d) + MAX_DPOS * a[:3], self._ws_lo, self._ws_hi)
    quat_target = rot.quat_mul(rot.axis_angle_to_quat(MAX_DROT * a[3:6]), self.eef_quat(d))
    quat_target = quat_target / jnp.linalg.norm(quat_target)
    grip = jnp.clip(info["grip"] + GRIPPER_SPEED * jnp.sign(a[6]), -1.0, 1.0)
    ctrl, hinge = self._hand_ctrl(pos_target, quat_target, info["hinge_target"], grip)
    sys = self._model(info)
    d = d.replace(ctrl=ctrl)
    d = jax.lax.fori_loop(0, scene.SUBSTEPS, lambda _, x: mjx.step(sys, x), d)
    steps = info["steps"] + 1
    success = self._success(d, info)
    timeout = (steps >= self.horizon).astype(jnp.float32)
    done = jnp.maximum(success, timeout)
    info.update(steps=steps, truncation=timeout * (1.0 - success), target_pos=pos_target,
                target_quat=quat_target, hinge_target=hinge, grip=grip)
    if self.reward_type == "sparse":
      reward = success
    else:
      reward = jnp.maximum(self._dense_reward(d, info), success)
    obs = self._obs(d, info)
    metrics = dict(state.metrics, success=success)
    return state.replace(pipeline_state=d, obs=obs, reward=reward.astype(jnp.float32),
                         done=done, metrics=metrics, info=info)
