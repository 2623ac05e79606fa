"""brax-compatible base class shared by the hand tasks.

`HandTaskEnv` turns robomimic's 7-D OSC_POSE action into a pose target of the
floating hand, runs `SUBSTEPS` MJX physics steps with the OSC law of
`scene.OSC_KP` driving the hand towards it (forces recomputed every substep),
and assembles the robomimic low-dim observation:

  object (task specific) | eef_pos (3) | eef_quat (4, xyzw) | gripper_qpos (2)

Action semantics (as robosuite's OSC_POSE with `control_delta=True`):
  * a[0:3] * 0.05 m is added to the *current* end-effector position;
  * a[3:6] * 0.5 rad is an axis-angle rotation (world frame) applied to the
    *current* end-effector orientation;
  * sign(a[6]) moves the gripper command g in [-1 (open), 1 (closed)] by
    0.2 per step (g = 0, half open, at reset); the finger servos follow g.
The resulting targets are kept in `State.info` and held during the substeps.
The observation and the success predicates read the pose of the hand and of
the object from `qpos` (exact at the current state), not from the frames of
the last forward pass (one substep old).

Physics engines (`engine`): "mjx" (MuJoCo MJX, the default and the engine of
every committed result; `MjxPhysics` below) or "mujoco" (MuJoCo's C engine on
the host, called from the compiled program by a callback, for the CPU:
envs/mujoco_engine.py). Both step the same MJCF model under the same OSC law;
the tasks read the state only through `qpos`, `qvel` and `pads_touching`, so
their observations, predicates and rewards are the same functions on both.
"""

from __future__ import annotations

import abc
import contextlib
import io
import sys


def _import_mjx_quietly():
    """Import mujoco.mjx without the two "Failed to import warp" lines it prints when the optional
    Warp backend is not installed (this project uses MJX's JAX implementation); anything else it
    prints is passed on."""
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        import mujoco.mjx  # noqa: F401
    for line in captured.getvalue().splitlines():
        if not line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:")):
            print(line, file=sys.stdout)


_import_mjx_quietly()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from brax.envs.base import Env, State  # noqa: E402
from mujoco import mjx  # noqa: E402

from configs.tasks import PHYSICS_ENGINES  # noqa: E402
from envs import rotations as rot  # noqa: E402
from envs import scene  # noqa: E402

MAX_DPOS = 0.05  # m per control step
MAX_DROT = 0.5  # rad per control step
ENGINES = PHYSICS_ENGINES  # HandTaskEnv's `engine` (configs/tasks.py)


class MjxPhysics:
    """The physics of a HandTaskEnv on MJX: pipeline_state is an mjx.Data."""

    name = "mjx"

    def init(self, env, qpos, ctrl, info):
        """The reset state: make_data at qpos and ctrl, kinematics only.

        The observation and the success predicate read qpos; the first step runs the full
        physics pipeline. Much cheaper to compile and run than mjx.forward.
        """
        sys = env._model(info)
        d = mjx.make_data(sys, impl="jax").replace(qpos=qpos, ctrl=ctrl)
        return mjx.kinematics(sys, d)

    def advance(self, env, d, info, target_pos, target_quat, fingers):
        """One control step: SUBSTEPS mjx.step with the OSC law recomputed at each."""
        sys = env._model(info)

        def substep(_, x):
            hand = env.osc_forces(x.qpos, x.qvel, target_pos, target_quat)
            return mjx.step(sys, x.replace(ctrl=jnp.concatenate([hand, fingers])))

        return jax.lax.fori_loop(0, scene.SUBSTEPS, substep, d)

    def pads_touching(self, env, d, geom_ids) -> jax.Array:
        """(2,) bool: does each finger pad touch any geom in `geom_ids`? (MJX's contacts)."""
        c = d._impl.contact
        g1, g2 = c.geom[:, 0], c.geom[:, 1]
        near = c.dist < 1e-3
        obj = jnp.isin(g1, jnp.asarray(geom_ids)) | jnp.isin(g2, jnp.asarray(geom_ids))
        out = []
        for pad in env._pad_geoms:
            out.append(jnp.any(near & obj & ((g1 == pad) | (g2 == pad))))
        return jnp.stack(out)


def make_physics(env, engine: str, threads: int | None):
    """The physics engine object of `env` (MjxPhysics or mujoco_engine.MujocoPhysics)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown physics engine {engine!r}; allowed: {', '.join(ENGINES)}")
    if engine == "mjx":
        if threads is not None:
            raise ValueError(f"threads={threads!r} is for engine='mujoco' (host threads); MJX takes none")
        return MjxPhysics()
    from envs import mujoco_engine

    return mujoco_engine.MujocoPhysics(env, threads)


class HandTaskEnv(Env):
    """One robomimic-like task with the floating parallel-jaw hand.

    Subclasses set `name`, `obj_body`, `horizon`, `obs_object_size` and
    implement `_spawn`, `_object_obs`, `_success` and `_dense_reward`.
    """

    name: str = ""
    obj_body: str = ""
    horizon: int = 0
    obs_object_size: int = 0

    def __init__(
        self,
        xml: str,
        hand_start,
        workspace_lo,
        workspace_hi,
        reward: str = "sparse",
        physics: scene.PhysicsOptions | None = None,
        engine: str = "mjx",
        threads: int | None = None,
    ):
        if reward not in ("sparse", "dense"):
            raise ValueError(f"reward must be 'sparse' or 'dense', got {reward!r}")
        self.reward_type = reward
        self.physics = physics or scene.PhysicsOptions()
        self.xml = xml
        self.mj_model = mujoco.MjModel.from_xml_string(xml)
        self.sys = mjx.put_model(self.mj_model, impl="jax")
        m = self.mj_model
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
        self._hand_qadr = np.array([m.jnt_qposadr[jid(n)] for n in scene.HAND_JOINTS])
        self._hand_vadr = np.array([m.jnt_dofadr[jid(n)] for n in scene.HAND_JOINTS])
        self._finger_adr = np.array([m.jnt_qposadr[jid(n)] for n in ("finger_left", "finger_right")])
        self._obj_qadr = int(m.jnt_qposadr[m.body_jntadr[self.body_id(self.obj_body)]])
        self._obj_vadr = int(m.jnt_dofadr[m.body_jntadr[self.body_id(self.obj_body)]])
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "grip_site")
        self._hand_body = self.body_id("hand")
        self._obj_id = self.body_id(self.obj_body)
        self._base_pos0 = np.asarray(hand_start, np.float32)
        self._ws_lo = jnp.asarray(workspace_lo, jnp.float32)
        self._ws_hi = jnp.asarray(workspace_hi, jnp.float32)
        self._hand_q0 = np.asarray([float(v) for v in scene.HAND_QUAT.split()], np.float32)
        self._osc_mass, self._osc_inertia = osc_inertias(m, self._hand_vadr)
        # geom ids of the finger pads (for grasp detection from contacts)
        gid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
        self._pad_geoms = (gid("pad_left"), gid("pad_right"))
        self.engine = engine
        self._physics = make_physics(self, engine, threads)

    # --- brax Env interface -------------------------------------------------
    @property
    def observation_size(self) -> int:
        return self.obs_object_size + 9

    @property
    def action_size(self) -> int:
        return 7

    @property
    def backend(self) -> str:
        return self.engine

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

    def _model_overrides(self, info) -> dict:
        """Model fields this episode sets (name -> the whole field's array), from `info`.

        Both engines apply them: MJX through `_model`, the mujoco engine on each env's MjModel
        (the fields it supports: envs/mujoco_engine.SUPPORTED_OVERRIDES).
        """
        return {}

    def _model(self, info):
        """The mjx.Model for this episode (tasks may randomise fields via `_model_overrides`)."""
        overrides = self._model_overrides(info)
        return self.sys.replace(**overrides) if overrides else self.sys

    # --- helpers --------------------------------------------------------------
    def hand_pose(self, qpos):
        """(eef position (3,), eef wxyz quaternion (4,), world hinge axes (3, 3) as columns).

        Exact from the joint positions: the eef is the hinges' pivot, so its
        position is the slides' displacement, and its orientation is the chain
        q0 * Rx(a) * Ry(b) * Rz(c) of the hand body (MuJoCo's order for several
        joints in one body).
        """
        q = qpos[self._hand_qadr]
        pos = jnp.asarray(self._base_pos0) + q[:3]
        quat = jnp.asarray(self._hand_q0)
        axes = []
        for i in range(3):
            unit = jnp.zeros(3).at[i].set(1.0)
            axes.append(rot.rotate(quat, unit))
            quat = rot.quat_mul(quat, rot.axis_angle_to_quat(unit * q[3 + i]))
        return pos, quat, jnp.stack(axes, axis=1)

    def eef_pos(self, d):
        return self.hand_pose(d.qpos)[0]

    def eef_quat(self, d):
        """World wxyz quaternion of the end effector (= the hand body)."""
        return self.hand_pose(d.qpos)[1]

    def obj_pos(self, d):
        return d.qpos[self._obj_qadr : self._obj_qadr + 3]

    def obj_quat(self, d):
        return d.qpos[self._obj_qadr + 3 : self._obj_qadr + 7]

    def obj_angvel(self, d):
        """The object's angular velocity (rad/s; a free joint's last 3 dofs), batched or not."""
        return d.qvel[..., self._obj_vadr + 3 : self._obj_vadr + 6]

    def gripper_qpos(self, d):
        return d.qpos[self._finger_adr]

    def pads_touching(self, d, geom_ids) -> jax.Array:
        """(2,) bool: does each finger pad touch any geom in `geom_ids`?

        A contact closer than 1 mm at the last substep's collision, read from the engine's
        contacts (MJX's Data, or the mujoco engine's pad_contact).
        """
        return self._physics.pads_touching(self, d, geom_ids)

    def osc_forces(self, qpos, qvel, target_pos, target_quat) -> jax.Array:
        """Hand joint forces (6,) of OSC_POSE's law for the current state (one substep).

        F = m (kp e_p - kd v) on the slides (their Jacobian is the identity) and
        tau = A^T I (kp e_r - kd w) on the hinges (A: their world axes, w = A qdot),
        with m, I the hand's inertia (`osc_inertias`), kp, kd from PhysicsOptions,
        e_p the position error and e_r the vector part of q_target * q^-1 (shortest
        way round). Gravity is compensated by the bodies' gravcomp.
        """
        pos, quat, axes = self.hand_pose(qpos)
        dq = qvel[self._hand_vadr]
        kp, kd = self.physics.osc_kp, self.physics.osc_kd
        err_q = rot.quat_mul(target_quat, rot.quat_conj(quat))
        e_rot = jnp.where(err_q[0] < 0, -1.0, 1.0) * err_q[1:]
        force = self._osc_mass * (kp * (target_pos - pos) - kd * dq[:3])
        torque = axes.T @ (self._osc_inertia * (kp * e_rot - kd * (axes @ dq[3:])))
        return jnp.concatenate([force, torque])

    def finger_ctrl(self, grip) -> jax.Array:
        """Finger servo set-points (2,) for the gripper command g in [-1, 1]."""
        q = scene.FINGER_RANGE * (1.0 - grip) / 2.0
        return jnp.stack([q, -q])

    def _obs(self, d, info):
        eef_pos, eef_quat = self.eef_pos(d), self.eef_quat(d)
        obj = self._object_obs(d, info, eef_pos, eef_quat)
        return jnp.concatenate([obj, eef_pos, rot.wxyz_to_xyzw(eef_quat), self.gripper_qpos(d)]).astype(jnp.float32)

    # --- reset / step -----------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        rng_hand, rng_obj, rng_episode = jax.random.split(rng, 3)
        obj_qpos, task_info = self._spawn(rng_obj)
        info = dict(task_info)
        # per-episode key for anything episode-wide that is not physics (e.g. the
        # operator style of the MH expert, see envs/experts.py)
        info["episode_key"] = (
            jax.random.key_data(rng_episode) if jnp.issubdtype(rng_episode.dtype, jax.dtypes.prng_key) else rng_episode
        )
        hand_noise = jax.random.uniform(rng_hand, (3,), minval=-0.02, maxval=0.02)
        grip = jnp.zeros(())  # robosuite: the gripper starts half open
        qpos = jnp.zeros(self.mj_model.nq)
        qpos = qpos.at[self._hand_qadr[:3]].set(hand_noise)
        qpos = qpos.at[self._finger_adr].set(jnp.array([scene.FINGER_HALF_OPEN, -scene.FINGER_HALF_OPEN]))
        qpos = qpos.at[self._obj_qadr : self._obj_qadr + 7].set(obj_qpos)
        ctrl = jnp.zeros(self.mj_model.nu).at[6:8].set(self.finger_ctrl(grip))
        d = self._physics.init(self, qpos, ctrl, info)
        pos, quat, _ = self.hand_pose(qpos)
        info.update(
            steps=jnp.zeros((), jnp.int32),
            truncation=jnp.zeros(()),
            target_pos=pos,
            target_quat=quat,
            grip=grip,
        )
        success = self._success(d, info)
        obs = self._obs(d, info)
        metrics = {"success": success, "unstable": jnp.zeros(())}
        return State(pipeline_state=d, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()), metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        a = jnp.clip(action.astype(jnp.float32), -1.0, 1.0)
        d = state.pipeline_state
        info = dict(state.info)
        pos, quat, _ = self.hand_pose(d.qpos)
        pos_target = jnp.clip(pos + MAX_DPOS * a[:3], self._ws_lo, self._ws_hi)
        quat_target = rot.quat_mul(rot.axis_angle_to_quat(MAX_DROT * a[3:6]), quat)
        quat_target = quat_target / jnp.linalg.norm(quat_target)
        grip = jnp.clip(info["grip"] + scene.GRIPPER_SPEED * jnp.sign(a[6]), -1.0, 1.0)
        fingers = self.finger_ctrl(grip)
        d_new = self._physics.advance(self, d, info, pos_target, quat_target, fingers)
        # A simulation that went non-finite (MuJoCo's "unstable simulation") ends the episode
        # as a failure, truncated, and keeps the last finite physics state, as robomimic's
        # rollouts end an episode on robosuite's instability error; every finite step is unchanged.
        stable = (jnp.all(jnp.isfinite(d_new.qpos)) & jnp.all(jnp.isfinite(d_new.qvel))).astype(jnp.float32)
        d = jax.tree.map(lambda new, old: jnp.where(stable > 0, new, old), d_new, d)
        steps = info["steps"] + 1
        success = self._success(d, info) * stable
        timeout = jnp.maximum((steps >= self.horizon).astype(jnp.float32), 1.0 - stable)
        done = jnp.maximum(success, timeout)
        info.update(
            steps=steps, truncation=timeout * (1.0 - success), target_pos=pos_target, target_quat=quat_target, grip=grip
        )
        if self.reward_type == "sparse":
            reward = success
        else:
            reward = jnp.maximum(self._dense_reward(d, info), success)
        obs = self._obs(d, info)
        metrics = dict(state.metrics, success=success, unstable=1.0 - stable)
        return state.replace(
            pipeline_state=d, obs=obs, reward=reward.astype(jnp.float32), done=done, metrics=metrics, info=info
        )


def osc_inertias(mj_model, hand_dofs) -> tuple[float, float]:
    """(mass seen by the slides, rotational inertia seen by the hinges) of the hand.

    Read off MuJoCo's joint-space inertia matrix at the model's reference pose
    (hand pointing down): the slides' diagonal is the whole hand's mass, the
    hinges' the hand's inertia about the eef plus armature. With the centre of
    mass at the pivot and an isotropic inertia (scene.py) both are the same in
    every orientation, so OSC's task-space inertia reduces to these two numbers.
    """
    data = mujoco.MjData(mj_model)
    mujoco.mj_forward(mj_model, data)
    full = np.zeros((mj_model.nv, mj_model.nv))
    try:  # mujoco >= 4: mj_fullM(m, d, dst)
        mujoco.mj_fullM(mj_model, data, full)
    except TypeError:  # mujoco 3.x: mj_fullM(m, dst, qM)
        mujoco.mj_fullM(mj_model, full, data.qM)
    diag = np.diag(full)[np.asarray(hand_dofs)]
    return float(np.mean(diag[:3])), float(np.mean(diag[3:]))
