"""PickPlaceCan (robomimic / robosuite 1.5, single can): move the can into its bin.

Scene (robosuite's bins arena): two bins, source centred at (0.1, -0.25),
target at (0.1, 0.28), floors 0.4 x 0.5 m with their top at z = 0.82, walls
2 cm thick reaching 8 cm above the floor (top z = 0.90), and a cross-shaped
divider (same walls) splitting the target bin into four compartments. The
can (0.08 m tall, about 0.05 m across, density 100) is an octagonal prism
convex mesh, because MJX has no cylinder-box / cylinder-mesh collision. It
rests on the source floor, x within +-0.145 and y within +-0.195 of the bin
centre minus robosuite's horizontal radius of the can (0.0354 m), uniform yaw.

Success: can centre in x (0.1, 0.295), y (0.28, 0.525), z (0.8, 0.9) (a
quadrant of the target bin) and the gripper released (eef farther than
0.0424 m from the can centre, robosuite's r_reach < 0.6).

Observation `object` (14): can pos (3), can quat (4, xyzw), then the can's
pose in the eef frame (robosuite 1.5's `Can_to_robot0_eef_pos/quat`):
R_eef^T (p_can - p_eef) (3) and q_eef^-1 * q_can (4, xyzw).

Contacts: the can with the floor, the four outer walls (planes at their
inner faces, cheap against a mesh) and the wall between the bins and the
cross divider (boxes); every hand part with the floor, the wall between the
bins, the cross divider and the can. The hand does not collide with the
outer walls: the eef workspace keeps it 5 cm inside them (docs/envs.md).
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
FLOOR_TOP = 0.82  # bin floors' top surface
SOURCE_BIN = (0.1, -0.25)
TARGET_BIN = (0.1, 0.28)
BIN_HALF = (0.2, 0.25)  # floor half-extent; walls are centred on its edges
WALL_HALF_THICK = 0.01
WALL_TOP = 0.90  # 8 cm above the floor top
CAN_RADIUS = 0.0265  # circumradius of the octagon (0.049 m across flats)
CAN_HALF_HEIGHT = 0.04
CAN_SIDES = 8
SPAWN_HALF = (0.145, 0.195)
SPAWN_OBJECT_RADIUS = 0.0354  # robosuite's horizontal radius of the can (placement margin)
SUCCESS_X = (0.1, 0.295)
SUCCESS_Y = (0.28, 0.525)
SUCCESS_Z = (0.8, 0.9)
RELEASE_DIST = 0.0424  # 1 - tanh(10 d) < 0.6
MAX_CONTACTS = 32  # contacts kept per step (scene.PhysicsOptions.max_contacts)
EEF_START = (0.0, -0.1, 1.05)
CAN_FRICTION = (0.95, 0.95, 0.3, 0.1, 0.1)
WORKSPACE_MARGIN = 0.05  # eef kept this far inside the outer walls' inner faces


def can_mesh_vertices() -> str:
    ang = np.arange(CAN_SIDES) * 2 * np.pi / CAN_SIDES + np.pi / CAN_SIDES
    pts = []
    for z in (-CAN_HALF_HEIGHT, CAN_HALF_HEIGHT):
        for a in ang:
            pts += [CAN_RADIUS * np.cos(a), CAN_RADIUS * np.sin(a), z]
    return " ".join(f"{v:.5f}" for v in pts)


def wall_boxes() -> dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """name -> (centre, half-size) of the walls the can and the hand can cross.

    robosuite's walls are 2 cm boxes centred on the floor edges; the two walls
    between the bins (source y+ and target y-, 1 cm apart) are one box here.
    """
    bx, by = BIN_HALF
    sx, sy = SOURCE_BIN
    tx, ty = TARGET_BIN
    t = WALL_HALF_THICK
    hz = (WALL_TOP - TABLE_Z) / 2
    z = TABLE_Z + hz
    mid_lo, mid_hi = sy + by - t, ty - by + t
    return {
        "wall_middle": ((sx, (mid_lo + mid_hi) / 2, z), (bx + t, (mid_hi - mid_lo) / 2, hz)),
        "divider_x": ((tx, ty, z), (t, by, hz)),  # along y, at the target bin's centre x
        "divider_y": ((tx, ty, z), (bx, t, hz)),  # along x, at the target bin's centre y
    }


def outer_wall_faces() -> dict[str, tuple[tuple[float, float, float], str]]:
    """name -> (point, inward normal) of the outer walls' inner faces."""
    bx, by = BIN_HALF
    sx, sy = SOURCE_BIN
    t = WALL_HALF_THICK
    z = (TABLE_Z + WALL_TOP) / 2
    return {
        "wall_xlo_c": ((sx - bx + t, 0.0, z), "1 0 0"),
        "wall_xhi_c": ((sx + bx - t, 0.0, z), "-1 0 0"),
        "wall_ylo_c": ((sx, sy - by + t, z), "0 1 0"),
        "wall_yhi_c": ((sx, TARGET_BIN[1] + by - t, z), "0 -1 0"),
    }


def _visual_walls() -> str:
    """All of robosuite's bin walls as visual boxes (no collision)."""
    bx, by = BIN_HALF
    t = WALL_HALF_THICK
    hz = (WALL_TOP - TABLE_Z) / 2
    z = TABLE_Z + hz
    out = []
    for cx, cy in (SOURCE_BIN, TARGET_BIN):
        out += [
            ((cx, cy + by, z), (bx + t, t, hz)),
            ((cx, cy - by, z), (bx + t, t, hz)),
            ((cx + bx, cy, z), (t, by, hz)),
            ((cx - bx, cy, z), (t, by, hz)),
        ]
    out += [(p, s) for p, s in list(wall_boxes().values())[1:]]
    return "".join(
        f'<geom type="box" pos="{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" '
        f'size="{s[0]:.4f} {s[1]:.4f} {s[2]:.4f}" rgba=".45 .35 .25 1"/>'
        for p, s in out
    )


def can_xml(opts: scene.PhysicsOptions):
    bx, by = BIN_HALF
    sx, sy = SOURCE_BIN
    tx, ty = TARGET_BIN
    boxes = "".join(
        f'<geom name="{n}" type="box" pos="{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" '
        f'size="{s[0]:.4f} {s[1]:.4f} {s[2]:.4f}" rgba="0 0 0 0" group="3"/>'
        for n, (p, s) in wall_boxes().items()
    )
    planes = "".join(
        f'<geom name="{n}" type="plane" size="0.3 0.3 0.01" pos="{p[0]:.4f} {p[1]:.4f} {p[2]:.4f}" '
        f'zaxis="{z}" rgba="0 0 0 0" group="3"/>'
        for n, (p, z) in outer_wall_faces().items()
    )
    fz = (FLOOR_TOP + TABLE_Z) / 2 - 0.01
    world = f"""
    <geom name="table_visual" type="box" size="0.4 0.6 {(TABLE_Z - 0.02) / 2}"
          pos="0.1 0.015 {(TABLE_Z - 0.02) / 2}" material="table"/>
    <geom name="bin_floor_source" type="box" size="{bx} {by} 0.02" pos="{sx} {sy} {fz + 0.01}"
          rgba=".35 .3 .25 1"/>
    <geom name="bin_floor_target" type="box" size="{bx} {by} 0.02" pos="{tx} {ty} {fz + 0.01}"
          rgba=".3 .35 .25 1"/>
    <geom name="floor_collision" type="plane" size="0.5 0.6 0.01" pos="0.1 0 {FLOOR_TOP}"
          rgba="0 0 0 0" group="3"/>
    {_visual_walls()}{boxes}{planes}
    <body name="can" pos="{sx} {sy} {FLOOR_TOP + CAN_HALF_HEIGHT}">
      <freejoint name="can"/>
      <geom name="can" type="mesh" mesh="can" density="100" rgba=".75 .1 .1 1"/>
    </body>"""
    assets = f'<mesh name="can" vertex="{can_mesh_vertices()}"/>'
    pairs = [scene.pair_xml("can", "floor_collision", CAN_FRICTION)]
    # frictionless outer walls (condim 1, one constraint row per contact) where the
    # cone allows it (MJX has condim 1 only with pyramidal cones)
    wall_condim = 1 if opts.cone == "pyramidal" else 3
    pairs += [scene.pair_xml("can", w, CAN_FRICTION, condim=wall_condim) for w in outer_wall_faces()]
    pairs += [scene.pair_xml("can", w, CAN_FRICTION) for w in wall_boxes()]
    pairs += scene.hand_pairs(["floor_collision"] + list(wall_boxes()), ["can"], pad_spin=CAN_FRICTION[2])
    return scene.assemble("can_mjx", opts, EEF_START, assets, world, pairs), EEF_START


def workspace() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The eef target's box: inside the outer walls by WORKSPACE_MARGIN, above the floor."""
    (xlo, *_), (xhi, *_) = outer_wall_faces()["wall_xlo_c"][0], outer_wall_faces()["wall_xhi_c"][0]
    ylo, yhi = outer_wall_faces()["wall_ylo_c"][0][1], outer_wall_faces()["wall_yhi_c"][0][1]
    m = WORKSPACE_MARGIN
    return ((xlo + m, ylo + m, FLOOR_TOP + scene.EEF_MIN_HEIGHT), (xhi - m, yhi - m, TABLE_Z + 0.45))


def object_in_eef_obs(obj_pos, obj_quat, eef_pos, eef_quat):
    """The object's pose in the eef frame, robosuite 1.5's `<obj>_to_robot0_eef_pos/quat`.

    position R_eef^T (p_obj - p_eef) (3) and orientation q_eef^-1 * q_obj (4, xyzw),
    with R_eef the eef's rotation matrix (quaternions wxyz inside, xyzw out).
    """
    inv = rot.quat_conj(eef_quat)
    rel_pos = rot.rotate(inv, obj_pos - eef_pos)
    rel_quat = rot.quat_mul(inv, obj_quat)
    return jnp.concatenate([rel_pos, rot.wxyz_to_xyzw(rel_quat)])


class Can(HandTaskEnv):
    name = "can_mjx"
    obj_body = "can"
    horizon = 300
    obs_object_size = 14

    def __init__(
        self,
        reward: str = "sparse",
        physics: scene.PhysicsOptions | None = None,
        engine: str = "mjx",
        threads: int | None = None,
    ):
        physics = scene.with_max_contacts(physics or scene.PhysicsOptions(), MAX_CONTACTS)
        xml, hand_start = can_xml(physics)
        lo, hi = workspace()
        super().__init__(
            xml,
            hand_start,
            workspace_lo=lo,
            workspace_hi=hi,
            reward=reward,
            physics=physics,
            engine=engine,
            threads=threads,
        )
        self._can_geom = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "can")

    def _spawn(self, rng):
        k_xy, k_yaw = jax.random.split(rng)
        half = jnp.asarray(SPAWN_HALF) - SPAWN_OBJECT_RADIUS
        xy = jnp.asarray(SOURCE_BIN) + jax.random.uniform(k_xy, (2,), minval=-1.0, maxval=1.0) * half
        yaw = jax.random.uniform(k_yaw, (), minval=0.0, maxval=2 * jnp.pi)
        pos = jnp.concatenate([xy, jnp.array([FLOOR_TOP + CAN_HALF_HEIGHT])])
        return jnp.concatenate([pos, rot.yaw_quat(yaw)]), {}

    def _object_obs(self, d, info, eef_pos, eef_quat):
        p, q = self.obj_pos(d), self.obj_quat(d)
        return jnp.concatenate([p, rot.wxyz_to_xyzw(q), object_in_eef_obs(p, q, eef_pos, eef_quat)])

    def in_target(self, p):
        return (
            (p[0] > SUCCESS_X[0])
            & (p[0] < SUCCESS_X[1])
            & (p[1] > SUCCESS_Y[0])
            & (p[1] < SUCCESS_Y[1])
            & (p[2] > SUCCESS_Z[0])
            & (p[2] < SUCCESS_Z[1])
        )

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
