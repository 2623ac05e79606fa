"""NutAssemblySquare (robomimic / robosuite 1.5): fit the square nut onto the peg.

Scene: table top at z = 0.82; a square peg (box, half-size 0.016 x 0.016 x
0.1) standing at (0.23, 0.1), its centre at z = 0.85, so its top is at 0.95,
13 cm above the table.  The square nut is robosuite's composite of boxes: a
ring of four 2 cm thick bars (outer half-width 0.04375, hole half-width
0.02275, so 6.75 mm clearance each side of the peg) and a handle bar
(half-size 0.02525 x 0.015875 x 0.01) along the nut's x axis centred at
x = 0.054.  Density 100.  Spawn: x in [-0.115, -0.11], y in [0.11, 0.225],
uniform yaw, dropped from where robosuite's sampler puts it (centre at
z = 0.89, 6 cm above resting).

Success (robosuite's on_peg and r_reach < 0.6): nut centre within 0.03 m of
the peg axis in x and y, below z = 0.87, and the eef farther than 0.0424 m
from the nut centre.
Observation `object` (14): nut pos (3), quat (4, xyzw), then the nut's pose
in the eef frame, R_eef^T (p_nut - p_eef) (3) and q_eef^-1 * q_nut (4, xyzw)
(robosuite 1.5's `SquareNut_to_robot0_eef_pos/quat`).

Contacts (to keep MJX fast): the nut rests on the table through its two
x-aligned ring bars; all four ring bars collide with the peg; every hand part
(pads, finger links, palm) collides with the table, the peg, the handle and
the ring bar next to it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from envs import rotations as rot
from envs import scene
from envs.base import HandTaskEnv
from envs.can import object_in_eef_obs

TABLE_Z = 0.82
PEG_XY = (0.23, 0.1)
PEG_HALF = (0.016, 0.016, 0.1)
PEG_CENTER_Z = 0.85  # fixed in robosuite's pegs arena: the top is at 0.95
NUT_OUTER = 0.04375
NUT_HOLE = 0.02275
NUT_HALF_THICK = 0.01
HANDLE_CENTER = 0.054
HANDLE_HALF = (0.02525, 0.015875, NUT_HALF_THICK)
SPAWN_X = (-0.115, -0.11)
SPAWN_Y = (0.11, 0.225)
SPAWN_Z = 0.89  # robosuite: table top + z_offset 0.02 - the nut's bottom offset (-0.05)
SUCCESS_XY = 0.03
SUCCESS_Z = 0.87
RELEASE_DIST = 0.0424
MAX_CONTACTS = 40  # contacts kept per step (scene.PhysicsOptions.max_contacts)
EEF_START = (-0.1, 0.0, 1.0)
TABLE_FRICTION = (1.0, 1.0, 5e-3, 1e-4, 1e-4)
NUT_SPIN_FRICTION = 0.3  # robosuite's square-nut friction (0.95, 0.3, 0.1), condim 4


def square_xml(opts: scene.PhysicsOptions):
    bar = (NUT_OUTER - NUT_HOLE) / 2  # half width of a ring bar
    mid = NUT_HOLE + bar  # distance of a bar centre from the nut centre
    t = NUT_HALF_THICK
    hx, hy, hz = HANDLE_HALF
    px, py, pz = PEG_HALF
    world = f"""
    <geom name="table_visual" type="box" size="0.4 0.4 {TABLE_Z / 2}" pos="0 0 {TABLE_Z / 2}"
          material="table"/>
    <geom name="table_top" type="plane" size="0.4 0.4 0.01" pos="0 0 {TABLE_Z}"
          rgba="0 0 0 0" group="3"/>
    <geom name="peg" type="box" size="{px} {py} {pz}" pos="{PEG_XY[0]} {PEG_XY[1]} {PEG_CENTER_Z}"
          rgba=".5 .5 .55 1"/>
    <body name="nut" pos="-0.11 0.15 {TABLE_Z + t}">
      <freejoint name="nut"/>
      <geom name="nut_ypos" type="box" size="{NUT_OUTER} {bar} {t}" pos="0 {mid} 0" density="100"
            rgba=".8 .6 .1 1"/>
      <geom name="nut_yneg" type="box" size="{NUT_OUTER} {bar} {t}" pos="0 {-mid} 0" density="100"
            rgba=".8 .6 .1 1"/>
      <geom name="nut_xpos" type="box" size="{bar} {NUT_HOLE} {t}" pos="{mid} 0 0" density="100"
            rgba=".8 .6 .1 1"/>
      <geom name="nut_xneg" type="box" size="{bar} {NUT_HOLE} {t}" pos="{-mid} 0 0" density="100"
            rgba=".8 .6 .1 1"/>
      <geom name="nut_handle" type="box" size="{hx} {hy} {hz}" pos="{HANDLE_CENTER} 0 0"
            density="100" rgba=".85 .7 .2 1"/>
    </body>"""
    pairs = [scene.pair_xml(g, "table_top", TABLE_FRICTION) for g in ("nut_ypos", "nut_yneg")]
    peg_condim = 1 if opts.cone == "pyramidal" else 3
    pairs += [
        scene.pair_xml(g, "peg", TABLE_FRICTION, condim=peg_condim)
        for g in ("nut_ypos", "nut_yneg", "nut_xpos", "nut_xneg")
    ]
    pairs += scene.hand_pairs(["table_top", "peg"], ["nut_handle", "nut_xpos"], pad_spin=NUT_SPIN_FRICTION)
    return scene.assemble("square_mjx", opts, EEF_START, "", world, pairs), EEF_START


class Square(HandTaskEnv):
    name = "square_mjx"
    obj_body = "nut"
    horizon = 400
    obs_object_size = 14

    def __init__(
        self,
        reward: str = "sparse",
        physics: scene.PhysicsOptions | None = None,
        engine: str = "mjx",
        threads: int | None = None,
    ):
        physics = scene.with_max_contacts(physics or scene.PhysicsOptions(), MAX_CONTACTS)
        xml, hand_start = square_xml(physics)
        super().__init__(
            xml,
            hand_start,
            workspace_lo=(-0.35, -0.35, TABLE_Z + scene.EEF_MIN_HEIGHT),
            workspace_hi=(0.4, 0.4, TABLE_Z + 0.45),
            reward=reward,
            physics=physics,
            engine=engine,
            threads=threads,
        )
        gid = lambda n: mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, n)
        self._nut_geoms = [gid(n) for n in ("nut_ypos", "nut_yneg", "nut_xpos", "nut_xneg", "nut_handle")]

    def _spawn(self, rng):
        k_x, k_y, k_yaw = jax.random.split(rng, 3)
        x = jax.random.uniform(k_x, (), minval=SPAWN_X[0], maxval=SPAWN_X[1])
        y = jax.random.uniform(k_y, (), minval=SPAWN_Y[0], maxval=SPAWN_Y[1])
        yaw = jax.random.uniform(k_yaw, (), minval=0.0, maxval=2 * jnp.pi)
        pos = jnp.stack([x, y, jnp.asarray(SPAWN_Z)])
        return jnp.concatenate([pos, rot.yaw_quat(yaw)]), {}

    def _object_obs(self, d, info, eef_pos, eef_quat):
        p, q = self.obj_pos(d), self.obj_quat(d)
        return jnp.concatenate([p, rot.wxyz_to_xyzw(q), object_in_eef_obs(p, q, eef_pos, eef_quat)])

    def on_peg(self, p):
        return (jnp.abs(p[0] - PEG_XY[0]) < SUCCESS_XY) & (jnp.abs(p[1] - PEG_XY[1]) < SUCCESS_XY) & (p[2] < SUCCESS_Z)

    def _success(self, d, info):
        p = self.obj_pos(d)
        released = jnp.linalg.norm(self.eef_pos(d) - p) > RELEASE_DIST
        return (self.on_peg(p) & released).astype(jnp.float32)

    def grasped(self, d):
        return jnp.all(self.pads_touching(d, self._nut_geoms))

    def _dense_reward(self, d, info):
        """Staged as robosuite's NutAssembly: reach 0.1, grasp 0.35, lift 0.5, hover 0.7."""
        p, eef = self.obj_pos(d), self.eef_pos(d)
        handle = p + rot.rotate(self.obj_quat(d), jnp.array([HANDLE_CENTER, 0.0, 0.0]))
        reach = 0.1 * (1.0 - jnp.tanh(10.0 * jnp.linalg.norm(eef - handle)))
        grasp = self.grasped(d)
        peg_top = PEG_CENTER_Z + PEG_HALF[2]
        lifted = p[2] > peg_top + 0.01
        lift = 0.35 + 0.15 * (1.0 - jnp.tanh(15.0 * jnp.maximum(peg_top + 0.03 - p[2], 0.0)))
        hover = 0.5 + 0.2 * (1.0 - jnp.tanh(10.0 * jnp.linalg.norm(p[:2] - jnp.asarray(PEG_XY))))
        staged = jnp.where(grasp, jnp.where(lifted, hover, lift), reach)
        return jnp.where(self.on_peg(p), 0.7, staged)
