"""MuJoCo's C engine as the physics of the hand tasks, called from compiled JAX (`engine="mujoco"`).

MJX on a 2-core CPU is slow; MuJoCo's C engine steps the same MJCF model much faster per env.
`MujocoPhysics` keeps the env's `step` a pure JAX function: the control step's physics (the
`scene.SUBSTEPS` substeps with the OSC_POSE law recomputed at each, as `HandTaskEnv.osc_forces`)
runs on the host through one `jax.pure_callback` per batch (`vmap_method="broadcast_all"`), so
the training and evaluation programs stay one compiled program whichever engine they use.

Host side (`HostPool`): one `mujoco.MjModel` copy and `mujoco.MjData` per env of the batch,
grown as needed. Each callback writes every env's whole physics state (qpos, qvel, act,
qacc_warmstart, time) and the episode's model fields into its own MjData / MjModel, so the
result depends on the inputs only (no history kept between calls: pure, deterministic, and any
env may be any slot). The substeps run in lockstep over the batch: the OSC law in numpy for
all envs at once (`osc_forces_np`, a port of `HandTaskEnv.osc_forces`), then `mj_step` per env
on a thread pool (MuJoCo releases the GIL in mj_step), one thread per core by default.

The env's `pipeline_state` under this engine is a `MujocoState`: the physics state (float32,
as JAX runs without x64: the C engine's float64 state is rounded to float32 at the end of every
control step) and the finger pads' contacts with every geom (what `pads_touching` reads).

Instability: MuJoCo's C engine does not go NaN; it resets the data to qpos0 and warns
(bad qpos / qvel / qacc / ctrl). An env whose control step raised any of these warnings, or
ended non-finite, comes back with a NaN qpos and qvel, so the env's own rule (a non-finite
state ends the episode as a failure on the last finite state) applies unchanged.
"""

from __future__ import annotations

import concurrent.futures
import copy
import os
import threading

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from envs import scene

NEAR_CONTACT = 1e-3  # m: a pad "touches" a geom where a contact's distance is below this (as MJX's)
INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
# Model fields a task may set per episode (HandTaskEnv._model_overrides) that this engine applies.
SUPPORTED_OVERRIDES = ("geom_size",)


@struct.dataclass
class MujocoState:
    """The env's pipeline_state under the mujoco engine (one env; batched under vmap).

    pad_contact[p, g]: finger pad p (left, right) had a contact closer than NEAR_CONTACT with
    geom g at the last substep's collision (the contacts MJX's Data holds after mjx.step).
    """

    qpos: jax.Array  # (nq,)
    qvel: jax.Array  # (nv,)
    act: jax.Array  # (na,)
    qacc_warmstart: jax.Array  # (nv,) the solver's warm start, part of the state as in MJX's Data
    ctrl: jax.Array  # (nu,) the last substep's controls
    time: jax.Array  # ()
    pad_contact: jax.Array  # (2, ngeom) bool


def default_threads() -> int:
    """One host thread per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# --- the OSC law in numpy (a port of HandTaskEnv.hand_pose / osc_forces, batched) ------------
# Written with elementwise arithmetic only (no einsum, no cross): each env's numbers then do not
# depend on how many envs share the array, so a thread's slice gives what the whole batch gives.
def _quat_mul(a, b):
    """Hamilton product of wxyz quaternions (n, 4)."""
    aw, ax, ay, az = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def _quat_axis(q, i: int):
    """Column i of the rotation matrix of wxyz quaternions q (n, 4): the rotated unit vector e_i."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    cols = (
        (1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)),
        (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)),
        (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)),
    )
    return np.stack(cols[i], axis=1)


def hand_pose_np(hand_q, base_pos0, hand_q0):
    """(eef position (n, 3), eef wxyz quaternion (n, 4), hinge world axes (n, 3, 3) as columns).

    The same chain as HandTaskEnv.hand_pose: q0 * Rx(a) * Ry(b) * Rz(c), hand_q (n, 6) the
    hand joints' positions (three slides, three hinges).
    """
    n = hand_q.shape[0]
    pos = base_pos0 + hand_q[:, :3]
    quat = np.repeat(hand_q0[None], n, axis=0)
    axes = []
    for i in range(3):
        axes.append(_quat_axis(quat, i))
        half = 0.5 * hand_q[:, 3 + i]
        turn = np.zeros((n, 4))
        turn[:, 0], turn[:, 1 + i] = np.cos(half), np.sin(half)
        quat = _quat_mul(quat, turn)
    return pos, quat, np.stack(axes, axis=2)


def osc_forces_np(hand_q, hand_dq, target_pos, target_quat, consts) -> np.ndarray:
    """Hand joint forces (n, 6) of OSC_POSE's law, as HandTaskEnv.osc_forces (see there for the law).

    consts: dict of base_pos0 (3,), hand_q0 (4,), mass, inertia, kp, kd.
    """
    pos, quat, axes = hand_pose_np(hand_q, consts["base_pos0"], consts["hand_q0"])
    kp, kd = consts["kp"], consts["kd"]
    err_q = _quat_mul(target_quat, quat * np.array([1.0, -1.0, -1.0, -1.0]))
    e_rot = np.where(err_q[:, :1] < 0, -1.0, 1.0) * err_q[:, 1:]
    force = consts["mass"] * (kp * (target_pos - pos) - kd * hand_dq[:, :3])
    w = hand_dq[:, 3:]
    omega = axes[:, :, 0] * w[:, :1] + axes[:, :, 1] * w[:, 1:2] + axes[:, :, 2] * w[:, 2:]
    v = consts["inertia"] * (kp * e_rot - kd * omega)
    torque = axes[:, 0, :] * v[:, :1] + axes[:, 1, :] * v[:, 1:2] + axes[:, 2, :] * v[:, 2:]
    return np.concatenate([force, torque], axis=1)


# --- the host pool ---------------------------------------------------------------------------
class _Slot:
    """One env's MjModel copy and MjData, with cached views of the arrays written every substep."""

    def __init__(self, model: mujoco.MjModel):
        self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        self.qpos, self.qvel, self.ctrl = self.data.qpos, self.data.qvel, self.data.ctrl

    def load(self, qpos, qvel, act, warm, time, overrides):
        """Write one env's whole physics state and its episode's model fields; clear the warnings."""
        for value in overrides.values():  # geom_size, the one field `advance` lets through
            _apply_geom_size(self.model, value)
        d = self.data
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.time = qpos, qvel, warm, time
        if self.model.na:
            d.act[:] = act
        for w in INSTABILITY_WARNINGS:
            d.warning[w].number = 0

    def unstable(self) -> bool:
        """Whether MuJoCo warned of an unstable simulation, or the state is not finite."""
        d = self.data
        warned = any(d.warning[w].number for w in INSTABILITY_WARNINGS)
        return warned or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))


def _apply_geom_size(model: mujoco.MjModel, value: np.ndarray) -> None:
    """Set an episode's geom sizes (SUPPORTED_OVERRIDES, checked when `advance` is traced); for box
    geoms keep the bounding sphere and box consistent."""
    model.geom_size[:] = value
    box = model.geom_type == mujoco.mjtGeom.mjGEOM_BOX
    model.geom_rbound[box] = np.linalg.norm(value[box], axis=-1)
    model.geom_aabb[box, 3:] = value[box]


class HostPool:
    """MjModel / MjData slots stepping a batch of envs, the host side of MujocoPhysics."""

    def __init__(self, model: mujoco.MjModel, consts: dict, hand_qadr, hand_vadr, pad_geoms, threads: int):
        self.model, self.consts = model, consts
        self.hand_qadr, self.hand_vadr = np.asarray(hand_qadr), np.asarray(hand_vadr)
        self.pad_geoms = tuple(int(g) for g in pad_geoms)
        self.threads = threads
        self.slots: list[_Slot] = []
        self._lock = threading.Lock()
        self._executor = concurrent.futures.ThreadPoolExecutor(threads) if threads > 1 else None

    def _grow(self, n: int) -> None:
        while len(self.slots) < n:
            self.slots.append(_Slot(self.model))

    def _map(self, fn, n: int) -> None:
        """fn(lo, hi) over contiguous slices of range(n), one per thread."""
        if self._executor is None or n < 2:
            fn(0, n)
            return
        bounds = np.linspace(0, n, min(self.threads, n) + 1).astype(int)
        futures = [self._executor.submit(fn, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]
        for f in futures:
            f.result()

    def step(self, qpos, qvel, act, warm, time, target_pos, target_quat, fingers, overrides):
        """One control step of n envs (inputs (n, ...) float arrays); the new state, ctrl and pad contacts.

        Each thread runs a contiguous slice of the envs through all the substeps (one hand-off
        per thread and control step, the OSC law vectorised over its slice).
        """
        n = qpos.shape[0]
        out = self._outputs(n)
        with self._lock:
            self._grow(n)

            def run(lo, hi):
                slots = self.slots[lo:hi]
                for i, s in zip(range(lo, hi), slots):
                    s.load(qpos[i], qvel[i], act[i], warm[i], time[i], {k: v[i] for k, v in overrides.items()})
                for _ in range(scene.SUBSTEPS):
                    self._substep(slots, target_pos[lo:hi], target_quat[lo:hi], fingers[lo:hi])
                self._collect(slots, {k: v[lo:hi] for k, v in out.items()})

            self._map(run, n)
        return out

    def _outputs(self, n: int) -> dict:
        """Empty output arrays of n envs (float32 state, bool pad contacts)."""
        m = self.model
        shapes = dict(qpos=(m.nq,), qvel=(m.nv,), act=(m.na,), qacc_warmstart=(m.nv,), ctrl=(m.nu,), time=())
        out = {k: np.empty((n,) + v, np.float32) for k, v in shapes.items()}
        out["pad_contact"] = np.zeros((n, 2, m.ngeom), bool)
        return out

    def _substep(self, slots, target_pos, target_quat, fingers) -> None:
        """The OSC law for the slice's envs at once, then mj_step per env."""
        q = np.stack([s.qpos for s in slots])
        dq = np.stack([s.qvel for s in slots])
        hand = osc_forces_np(q[:, self.hand_qadr], dq[:, self.hand_vadr], target_pos, target_quat, self.consts)
        ctrl = np.concatenate([hand, fingers], axis=1)
        for s, c in zip(slots, ctrl):
            s.ctrl[:] = c
            mujoco.mj_step(s.model, s.data)

    def _collect(self, slots, out: dict) -> None:
        """Write the slice's new state (float32; NaN qpos/qvel where unstable) and pad contacts into out."""
        for i, s in enumerate(slots):
            d = s.data
            out["qpos"][i], out["qvel"][i], out["act"][i] = d.qpos, d.qvel, d.act
            out["qacc_warmstart"][i], out["ctrl"][i], out["time"][i] = d.qacc_warmstart, d.ctrl, d.time
            if s.unstable():
                out["qpos"][i], out["qvel"][i] = np.nan, np.nan
            out["pad_contact"][i] = self._pad_contact(s)

    def _pad_contact(self, slot: _Slot) -> np.ndarray:
        """(2, ngeom) bool: which geoms each pad had a contact closer than NEAR_CONTACT with."""
        out = np.zeros((2, slot.model.ngeom), bool)
        con = slot.data.contact
        if len(con) == 0:
            return out
        g, near = np.asarray(con.geom), np.asarray(con.dist) < NEAR_CONTACT
        for p, pad in enumerate(self.pad_geoms):
            out[p, g[near & (g[:, 0] == pad), 1]] = True
            out[p, g[near & (g[:, 1] == pad), 0]] = True
        return out


# --- the JAX side ----------------------------------------------------------------------------
class MujocoPhysics:
    """The physics of a HandTaskEnv on MuJoCo's C engine (see the module docstring)."""

    name = "mujoco"

    def __init__(self, env, threads: int | None = None):
        threads = default_threads() if threads is None else threads
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads={threads!r}: the mujoco engine needs a whole number of host threads >= 1")
        m = env.mj_model
        consts = dict(
            base_pos0=np.asarray(env._base_pos0, np.float64),
            hand_q0=np.asarray(env._hand_q0, np.float64),
            mass=env._osc_mass,
            inertia=env._osc_inertia,
            kp=env.physics.osc_kp,
            kd=env.physics.osc_kd,
        )
        self.sizes = dict(nq=m.nq, nv=m.nv, na=m.na, nu=m.nu, ngeom=m.ngeom)
        self.pool = HostPool(m, consts, env._hand_qadr, env._hand_vadr, env._pad_geoms, threads)

    def init(self, env, qpos, ctrl, info) -> MujocoState:
        """The reset state: at rest at qpos, time 0, no contacts (MJX's make_data + kinematics)."""
        s = self.sizes
        del env, info
        return MujocoState(
            qpos=qpos.astype(jnp.float32),
            qvel=jnp.zeros(s["nv"], jnp.float32),
            act=jnp.zeros(s["na"], jnp.float32),
            qacc_warmstart=jnp.zeros(s["nv"], jnp.float32),
            ctrl=ctrl.astype(jnp.float32),
            time=jnp.zeros((), jnp.float32),
            pad_contact=jnp.zeros((2, s["ngeom"]), bool),
        )

    def advance(self, env, d: MujocoState, info, target_pos, target_quat, fingers) -> MujocoState:
        """One control step (SUBSTEPS physics steps under the OSC law) by one host callback."""
        s = self.sizes
        chex.assert_shape(
            [d.qpos, d.qvel, target_pos, target_quat, fingers], [(s["nq"],), (s["nv"],), (3,), (4,), (2,)]
        )
        overrides = env._model_overrides(info)
        args = (d.qpos, d.qvel, d.act, d.qacc_warmstart, d.time, target_pos, target_quat, fingers)
        f32 = lambda *shape: jax.ShapeDtypeStruct(shape, jnp.float32)  # noqa: E731
        result = MujocoState(
            qpos=f32(s["nq"]),
            qvel=f32(s["nv"]),
            act=f32(s["na"]),
            qacc_warmstart=f32(s["nv"]),
            ctrl=f32(s["nu"]),
            time=f32(),
            pad_contact=jax.ShapeDtypeStruct((2, s["ngeom"]), jnp.bool_),
        )
        names = tuple(sorted(overrides))
        unsupported = [k for k in names if k not in SUPPORTED_OVERRIDES]
        if unsupported:  # at trace time, before any step runs on the host
            raise ValueError(
                f"the mujoco engine cannot set the model field(s) {unsupported} per episode; "
                f"supported: {SUPPORTED_OVERRIDES}; use --physics=mjx for this task"
            )
        values = tuple(overrides[k].astype(jnp.float32) for k in names)
        host = lambda *a: self._host_step(names, *a)  # noqa: E731
        return jax.pure_callback(host, result, *args, *values, vmap_method="broadcast_all")

    def _host_step(self, names, *arrays):
        """The callback: any leading batch dims (vmap's broadcast_all) flattened to one batch of n envs."""
        lead = np.shape(arrays[0])[:-1]
        n = int(np.prod(lead, dtype=int))
        flat = [np.asarray(x, np.float64).reshape((n,) + np.shape(x)[len(lead) :]) for x in arrays]
        out = self.pool.step(*flat[:8], dict(zip(names, flat[8:])))
        return MujocoState(**{k: v.reshape(lead + v.shape[1:]) for k, v in out.items()})

    def pads_touching(self, env, d: MujocoState, geom_ids) -> jax.Array:
        """(2,) bool: does each finger pad touch any geom in `geom_ids`? (HandTaskEnv.pads_touching)."""
        del env
        return jnp.any(d.pad_contact[:, jnp.asarray(geom_ids)], axis=-1)
