"""Lift (robomimic / robosuite 1.5): pick the cube up off the table.

Scene: table top at z = 0.8 (0.8 x 0.8 m, friction (1, 5e-3, 1e-4)); a cube of
half-size uniform in [0.020, 0.022] per axis, spawned at x, y in
[-0.03, 0.03] with uniform yaw and dropped from 1 cm above the table (as
robosuite's placement sampler, z_offset 0.01).  Success: cube centre z > 0.84.
Contacts: the cube with the table; every hand part (pads, finger links, palm)
with the table and with the cube.
Observation `object` (10): cube pos (3), cube quat (4, xyzw), eef - cube (3).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from envs import rotations as rot
from envs import scene
from envs.base import HandTaskEnv

TABLE_Z = 0.8
CUBE_HALF_RANGE = (0.020, 0.022)
SPAWN_XY = 0.03
SUCCESS_HEIGHT = TABLE_Z + 0.04
MAX_CONTACTS = 20  # contacts kept per step (scene.PhysicsOptions.max_contacts)
EEF_START = (-0.1, 0.0, 1.0)
CUBE_DENSITY = 1000.0
DROP_HEIGHT = 0.01  # robosuite's z_offset for the cube


def lift_xml(opts: scene.PhysicsOptions) -> str:
    h = 0.021  # nominal half-size; the episode's size is set through the model
    world = f"""
    <geom name="table_visual" type="box" size="0.4 0.4 {TABLE_Z / 2}" pos="0 0 {TABLE_Z / 2}"
          material="table"/>
    <geom name="table_top" type="plane" size="0.4 0.4 0.01" pos="0 0 {TABLE_Z}"
          rgba="0 0 0 0" group="3"/>
    <body name="cube" pos="0 0 {TABLE_Z + h}">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="{h} {h} {h}" density="{CUBE_DENSITY}"
            rgba=".8 .15 .15 1"/>
    </body>"""
    table_friction = (1.0, 1.0, 5e-3, 1e-4, 1e-4)
    pairs = [scene.pair_xml("cube", "table_top", table_friction)]
    pairs += scene.hand_pairs(["table_top"], ["cube"])
    return scene.assemble("lift_mjx", opts, EEF_START, "", world, pairs), EEF_START


class Lift(HandTaskEnv):
    name = "lift_mjx"
    obj_body = "cube"
    horizon = 300
    obs_object_size = 10

    def __init__(
        self,
        reward: str = "sparse",
        physics: scene.PhysicsOptions | None = None,
        engine: str = "mjx",
        threads: int | None = None,
    ):
        physics = scene.with_max_contacts(physics or scene.PhysicsOptions(), MAX_CONTACTS)
        xml, hand_start = lift_xml(physics)
        super().__init__(
            xml,
            hand_start,
            workspace_lo=(-0.35, -0.35, TABLE_Z + scene.EEF_MIN_HEIGHT),
            workspace_hi=(0.35, 0.35, TABLE_Z + 0.45),
            reward=reward,
            physics=physics,
            engine=engine,
            threads=threads,
        )
        self._cube_geom = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "cube")

    def _model_overrides(self, info):
        """The episode's cube size (its mass stays the nominal cube's)."""
        return {"geom_size": self.sys.geom_size.at[self._cube_geom].set(info["cube_half"])}

    def _spawn(self, rng):
        k_size, k_xy, k_yaw = jax.random.split(rng, 3)
        half = jax.random.uniform(k_size, (3,), minval=CUBE_HALF_RANGE[0], maxval=CUBE_HALF_RANGE[1])
        xy = jax.random.uniform(k_xy, (2,), minval=-SPAWN_XY, maxval=SPAWN_XY)
        yaw = jax.random.uniform(k_yaw, (), minval=0.0, maxval=2 * jnp.pi)
        pos = jnp.concatenate([xy, jnp.array([TABLE_Z + DROP_HEIGHT]) + half[2]])
        return jnp.concatenate([pos, rot.yaw_quat(yaw)]), {"cube_half": half}

    def _object_obs(self, d, info, eef_pos, eef_quat):
        p = self.obj_pos(d)
        return jnp.concatenate([p, rot.wxyz_to_xyzw(self.obj_quat(d)), eef_pos - p])

    def _success(self, d, info):
        return (self.obj_pos(d)[2] > SUCCESS_HEIGHT).astype(jnp.float32)

    def grasped(self, d):
        return jnp.all(self.pads_touching(d, [self._cube_geom]))

    def _dense_reward(self, d, info):
        """Staged reward as robosuite's Lift: reach (<=0.1), grasp (0.25), lift (<=0.75)."""
        dist = jnp.linalg.norm(self.eef_pos(d) - self.obj_pos(d))
        reach = 0.1 * (1.0 - jnp.tanh(10.0 * dist))
        grasp = self.grasped(d)
        height = jnp.clip((self.obj_pos(d)[2] - TABLE_Z - info["cube_half"][2]) / 0.02, 0.0, 1.0)
        return jnp.where(grasp, 0.25 + 0.5 * height, reach)
