"""PickPlaceCan (robomimic / robosuite 1.5, single can): move the can into its bin.

Scene: two bins on a table (floor plane z = 0.8): the source bin centred at
(0.1, -0.25), the target bin at (0.1, 0.28), floors 0.4 x 0.5 m, with shared
outer walls and one divider between them.  The can (0.08 m tall, about
0.05 m across, density 100) is an octagonal prism convex mesh, because MJX has
no cylinder-box / cylinder-mesh collision.  Spawn: x within +-0.145 and y
within +-0.195 of the source bin centre, uniform yaw.

Success: can centre in x (0.1, 0.295), y (0.28, 0.525), z (0.8, 0.9) (a
quadrant of the target bin) and the gripper released (eef farther than
0.0424 m from the can centre, robosuite's r_reach < 0.6).

Observation `object` (14): can pos (3), can quat (4, xyzw), eef position in
the can frame (3), eef orientation relative to the can (4, xyzw).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs import rotations as rot
from envs import scene
from envs.base import HandTaskEnv

TABLE_Z = 0.8
SOURCE_BIN = (0.1, -0.25)
TARGET_BIN = (0.1, 0.28)
BIN_HALF = (0.2, 0.25)
WALL_TOP = TABLE_Z + 0.06
CAN_RADIUS = 0.0265  # circumradius of the octagon (0.049 m across flats)
CAN_HALF_HEIGHT = 0.04
CAN_SIDES = 8
SPAWN_HALF = (0.145, 0.195)
SUCCESS_X = (0.1, 0.295)
SUCCESS_Y = (0.28, 0.525)
SUCCESS_Z = (0.8, 0.9)
RELEASE_DIST = 0.0424  # 1 - tanh(10 d) < 0.6
EEF_START = (0.0, -0.1, 1.05)
CAN_FRICTION = (0.95, 0.95, 0.3, 0.1, 0.1)
PAD_FRICTION = (2.0, 2.0, 5e-3, 1e-4, 1e-4)


def can_mesh_vertices() -> str:
  ang = np.arange(CAN_SIDES) * 2 * np.pi / CAN_SIDES + np.pi / CAN_SIDES
  pts = []
  for z in (-CAN_HALF_HEIGHT, CAN_HALF_HEIGHT):
    for a in ang:
      pts += [CAN_RADIUS * np.cos(a), CAN_RADIUS * np.sin(a), z]
  return " ".join(f"{v:.5f}" for v in pts)


def can_xml(opts: scene.PhysicsOptions):
  bx, by = BIN_HALF
  sx, sy = SOURCE_BIN
  tx, ty = TARGET_BIN
  wall_hz = (WALL_TOP - TABLE_Z) / 2
  wz = TABLE_Z + wall_hz
  y_lo, y_hi = sy - by, ty + by
  walls = {
      "wall_xlo": ((sx - bx - 0.005, (y_lo + y_hi) / 2, wz), (0.005, (y_hi - y_lo) / 2, wall_hz)),
      "wall_xhi": ((sx + bx + 0.005, (y_lo + y_hi) / 2, wz), (0.005, (y_hi - y_lo) / 2, wall_hz)),
      "wall_ylo": ((sx, y_lo - 0.005, wz), (bx, 0.005, wall_hz)),
      "wall_yhi": ((tx, y_hi + 0.005, wz), (bx, 0.005, wall_hz)),
      "divider": ((sx, (sy + by + ty - by) / 2, wz), (bx, (ty - by - (sy + by)) / 2, wall_hz)),
  }
  wall_xml = "".join(
      f'<geom name="{n}" type="box" pos="{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" '
      f'size="{s[0]:.4f} {s[1]:.4f} {s[2]:.4f}" rgba=".45 .35 .25 1"/>'
      for n, (p, s) in walls.items())
  # Collision of the can with the walls: the four outer walls are half-spaces
  # (planes, cheap against a convex mesh in MJX) at their inner faces; only the
  # divider between the bins is a box.  The can cannot leave the two bins
  # sideways (robosuite's could be thrown over a wall, which no task needs).
  planes = {
      "wall_xlo_c": ((sx - bx, 0, wz), "1 0 0"),
      "wall_xhi_c": ((sx + bx, 0, wz), "-1 0 0"),
      "wall_ylo_c": ((0.1, y_lo, wz), "0 1 0"),
      "wall_yhi_c": ((0.1, y_hi, wz), "0 -1 0"),
  }
  wall_xml += "".join(
      f'<geom name="{n}" type="plane" size="0.3 0.3 0.01" pos="{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" '
      f'zaxis="{z}" rgba="0 0 0 0" group="3"/>' for n, (p, z) in planes.items())
  wall_contacts = list(planes) + ["divider"]
  world = f"""
    <geom name="table_visual" type="box" size="0.4 0.6 {TABLE_Z / 2 - 0.001}"
          pos="0.1 0.015 {TABLE_Z / 2 - 0.001}" material="table"/>
    <geom name="bin_floor_source" type="box" size="{bx} {by} 0.001" pos="{sx} {sy} {TABLE_Z - 0.001}"
          rgba=".35 .3 .25 1"/>
    <geom name="bin_floor_target" type="box" size="{bx} {by} 0.001" pos="{tx} {ty} {TABLE_Z - 0.001}"
          rgba=".3 .35 .25 1"/>
    <geom name="floor_collision" type="plane" size="0.5 0.6 0.01" pos="0.1 0 {TABLE_Z}"
          rgba="0 0 0 0" group="3"/>
    {wall_xml}
    <body name="can" pos="{sx} {sy} {TABLE_Z + CAN_HALF_HEIGHT}">
      <freejoint name="can"/>
      <geom name="can" type="mesh" mesh="can" density="100" rgba=".75 .1 .1 1"/>
    </body>"""
  assets = f'<mesh name="can" vertex="{can_mesh_vertices()}"/>'
  pairs = [scene.pair_xml("can", "floor_collision", CAN_FRICTION)]
  # frictionless walls (condim 1, one constraint row per contact) where the
  # cone allows it (MJX has condim 1 only with pyramidal cones)
  wall_condim = 1 if opts.cone == "pyramidal" else 3
  pairs += [scene.pair_xml("can", w, CAN_FRICTION, condim=wall_condim) for w in wall_contacts]
  pairs += [scene.pair_xml(p, "can", PAD_FRICTION) for p in ("pad_left", "pad_right")]
  hand_start = (EEF_START[0], EEF_START[1], EEF_START[2] + scene.EEF_OFFSET)
  return scene.assemble("can_mjx", opts, hand_start, assets, world, pairs), hand_start


def relative_pose_obs(obj_pos, obj_quat, eef_pos, eef_quat):
  """eef position in the object frame (3) and q_obj^-1 * q_eef (4, xyzw)."""
  inv = rot.quat_conj(obj_quat)
  rel_pos = rot.rotate(inv, eef_pos - obj_pos)
  rel_quat = rot.quat_mul(inv, eef_quat)
  return jnp.concatenate([rel_pos, rot.wxyz_to_xyzw(rel_quat)])


class Can(HandTaskEnv):
  name = "can_mjx"
  obj_body = "can"
  horizon = 300
  obs_object_size = 14

  def __init__(self, reward: str = "sparse", physics: scene.PhysicsOptions | None = None):
    xml, hand_start = can_xml(physics or scene.PhysicsOptions())
    super().__init__(xml, hand_start,
                     workspace_lo=(-0.2, -0.55, TABLE_Z + scene.EEF_MIN_HEIGHT),
                     workspace_hi=(0.4, 0.6, TABLE_Z + 0.45), reward=reward)
    self._can_geom = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "can")

  def _spawn(self, rng):
    k_xy, k_yaw = jax.random.split(rng)
    xy = jnp.asarray(SOURCE_BIN) + jax.random.uniform(
        k_xy, (2,), minval=-1.0, maxval=1.0) * jnp.asarray(SPAWN_HALF)
    yaw = jax.random.uniform(k_yaw, (), minval=0.0, maxval=2 * jnp.pi)
    pos = jnp.concatenate([xy, jnp.array([TABLE_Z + CAN_HALF_HEIGHT])])
    return jnp.concatenate([pos, rot.yaw_quat(yaw)]), {}

  def _object_obs(self, d, info, eef_pos, eef_quat):
    p, q = self.obj_pos(d), self.obj_quat(d)
    return jnp.concatenate([p, rot.wxyz_to_xyzw(q), relative_pose_obs(p, q, eef_pos, eef_quat)])

  def in_target(self, p):
    return ((p[0] > SUCCESS_X[0]) & (p[0] < SUCCESS_X[1]) & (p[1] > SUCCESS_Y[0])
            & (p[1] < SUCCESS_Y[1]) & (p[2] > SUCCESS_Z[0]) & (p[2] < SUCCESS_Z[1]))

  def _success(self, d, info):
    p = self.obj_pos(d)
    released = jnp.linalg.norm(self.eef_pos(d) - p) > RELEASE_DIST
    return (self.in_target(p) & released).astype(jnp.float32)

  def grasped(self, d):
    return jnp.all(self.pads_touching(d, [self._can_geom]))

  def _dense_reward(self, d, info):
    """Staged as robosuite's PickPlace: reach 0.1, grasp 0.35, lift 0.5, hover 0.7."""
    p, eef = self.obj_pos(d), self.eef_pos(d)
    reach = 0.1 * (1.0 - jnp.tanh(10.0 * jnp.linalg.norm(eef - p)))
    grasp = self.grasped(d)
    target = jnp.array([(SUCCESS_X[0] + SUCCESS_X[1]) / 2, (SUCCESS_Y[0] + SUCCESS_Y[1]) / 2])
    lifted = p[2] > WALL_TOP + 0.02
    lift = 0.35 + 0.15 * (1.0 - jnp.tanh(15.0 * jnp.maximum(WALL_TOP + 0.05 - p[2], 0.0)))
    hover = 0.5 + 0.2 * (1.0 - jnp.tanh(10.0 * jnp.linalg.norm(p[:2] - target)))
    staged = jnp.where(grasp, jnp.where(lifted, hover, lift), reach)
    return jnp.where(self.in_target(p), 0.7, staged)
