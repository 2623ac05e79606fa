"""Shared MJCF builder: physics options, the floating parallel-jaw hand, lights.

Every task scene is assembled from these pieces so that the hand, the timestep
and the solver settings are identical across Lift, Can and Square.

Why a floating hand: robosuite drives a 7-DoF Franka arm with an operational-
space controller (OSC_POSE) so that the end effector follows a Cartesian pose
target.  Simulating the arm in MJX costs many bodies and a Jacobian-based
controller per substep; the tasks only need the *hand* to follow the pose
target.  Here a Panda-like hand hangs from six position-controlled joints
(three slides, three hinges) whose set-points are that pose target, so the
action interface is the same while the arm (its reach limits, its inertia and
its collisions) is absent.  See docs/envs.md.

Physics choices (measured, see docs/envs.md):
  * timestep 0.01 s with 5 substeps per 0.05 s control step (20 Hz);
  * implicitfast integrator, Newton solver, few iterations, eulerdamp off;
  * contacts only through explicit <pair> lists (all geoms have
    contype=conaffinity=0), so MJX checks only the pairs that can touch.
"""

from __future__ import annotations

import dataclasses

# --- Timing --------------------------------------------------------------
PHYSICS_DT = 0.01  # s, one mjx.step
SUBSTEPS = 5  # physics steps per control step
CONTROL_DT = PHYSICS_DT * SUBSTEPS  # 0.05 s, 20 Hz

# --- Hand geometry (hand-local frame: +z points from the palm to the
# fingertips; at zero hinge angles the hand points straight down) ----------
FINGER_RANGE = 0.04  # m, travel of each finger (Panda: 0.04)
PAD_HALF = (0.008, 0.004, 0.016)  # finger pad box half-sizes (x, y thickness, z length)
PAD_Z = 0.105  # hand-local z of the pad centres
EEF_OFFSET = PAD_Z  # grip site (the end effector) sits between the pad centres
HAND_QUAT = "0 1 0 0"  # 180 deg about x: hand-local +z is world -z
# The pads do not collide with the table (saves 8 contacts per step); instead
# the eef target never goes lower than this above the table top, so the pad
# tips (PAD_HALF[2] below the eef) stay above it when the hand points down.
EEF_MIN_HEIGHT = 0.018

# Servo gains of the position-controlled joints (critically damped).
SLIDE_KP = 2000.0
HINGE_KP = 40.0
FINGER_KP = 300.0


@dataclasses.dataclass(frozen=True)
class PhysicsOptions:
  """Solver settings shared by the tasks (overridable via envs.make)."""

  cone: str = "elliptic"
  impratio: float = 1.0
  iterations: int = 4
  ls_iterations: int = 6


def option_xml(opts: PhysicsOptions) -> str:
  return f"""
  <option timestep="{PHYSICS_DT}" integrator="implicitfast" cone="{opts.cone}"
          impratio="{opts.impratio}" iterations="{opts.iterations}"
          ls_iterations="{opts.ls_iterations}" solver="Newton">
    <flag eulerdamp="disable"/>
  </option>
  <compiler angle="radian" autolimits="true"/>
  <default>
    <geom contype="0" conaffinity="0" solref="0.02 1" solimp="0.9 0.95 0.001"/>
  </default>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".25 .26 .28" rgb2=".3 .31 .33"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="table" rgba=".55 .45 .35 1"/>
    <material name="hand" rgba=".9 .9 .92 1"/>
    <material name="pad" rgba=".15 .15 .15 1"/>
  </asset>
"""


def world_xml(hand_start: tuple[float, float, float]) -> str:
  """Lights, floor, cameras and the floating hand at `hand_start` (its origin)."""
  x, y, z = hand_start
  px, py, pz = PAD_HALF
  # Fingers: visual links (no collision) and collision pads.  Each pad's
  # inner face sits at hand-local y = finger qpos, so the opening between the
  # pads is q_left - q_right.
  finger = lambda side, sign: f"""
        <body name="finger_{side}" pos="0 0 0.06" gravcomp="1">
          <joint name="finger_{side}" type="slide" axis="0 1 0"
                 range="{0 if sign > 0 else -FINGER_RANGE} {FINGER_RANGE if sign > 0 else 0}"
                 damping="2" armature="0.01"/>
          <inertial pos="0 0 0.03" mass="0.05" diaginertia="2e-5 2e-5 1e-5"/>
          <geom name="finger_{side}_link" type="box" size="0.009 0.006 0.028"
                pos="0 {sign * 0.01:.4f} 0.02" material="hand"/>
          <geom name="pad_{side}" type="box" size="{px} {py} {pz}"
                pos="0 {sign * py:.4f} {PAD_Z - 0.06:.4f}" material="pad"/>
        </body>"""
  return f"""
    <light pos="0 -0.6 2.5" dir="0 0.2 -1" diffuse=".8 .8 .8" castshadow="true"/>
    <light pos="1 1 2.5" dir="-0.3 -0.3 -1" diffuse=".4 .4 .4" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 .1" material="floor"/>
    <camera name="frontview" pos="1.3 0 1.45" xyaxes="0 1 0 -0.45 0 0.9"/>
    <camera name="agentview" pos="0.9 -0.9 1.4" xyaxes="0.7 0.7 0 -0.35 0.35 0.87"/>
    <body name="hand_base" pos="{x} {y} {z}" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0" armature="0.2"/>
      <joint name="hand_y" type="slide" axis="0 1 0" armature="0.2"/>
      <joint name="hand_z" type="slide" axis="0 0 1" armature="0.2"/>
      <inertial pos="0 0 0" mass="0.4" diaginertia="1e-3 1e-3 1e-3"/>
      <body name="hand" quat="{HAND_QUAT}" gravcomp="1">
        <joint name="hand_rx" type="hinge" axis="1 0 0" armature="0.01"/>
        <joint name="hand_ry" type="hinge" axis="0 1 0" armature="0.01"/>
        <joint name="hand_rz" type="hinge" axis="0 0 1" armature="0.01"/>
        <inertial pos="0 0 0.03" mass="0.6" diaginertia="2e-3 1e-3 2e-3"/>
        <geom name="palm" type="box" size="0.02 0.1 0.03" pos="0 0 0.03" material="hand"/>
        <site name="grip_site" pos="0 0 {EEF_OFFSET}" size="0.004" rgba="1 0 0 .6"/>
        {finger("left", 1)}
        {finger("right", -1)}
      </body>
    </body>
"""


def actuator_xml() -> str:
  """Position servos driving the hand joints to the commanded targets."""
  s = lambda j: (f'<position name="{j}" joint="{j}" kp="{SLIDE_KP}" dampratio="1" '
                 f'forcerange="-300 300"/>')
  h = lambda j: (f'<position name="{j}" joint="{j}" kp="{HINGE_KP}" dampratio="1" '
                 f'forcerange="-30 30"/>')
  f = lambda j: (f'<position name="{j}" joint="{j}" kp="{FINGER_KP}" dampratio="1" '
                 f'forcerange="-20 20"/>')
  return ("<actuator>" + "".join(s(j) for j in ("hand_x", "hand_y", "hand_z"))
          + "".join(h(j) for j in ("hand_rx", "hand_ry", "hand_rz"))
          + f("finger_left") + f("finger_right") + "</actuator>")


PAIR_SOLIMP = "0.9 0.95 0.001"  # MuJoCo's pair default; stiffer blew up grasps at dt 0.01


def pair_xml(geom1: str, geom2: str, friction=(1.0, 1.0, 0.005, 1e-4, 1e-4),
             condim: int = 3, solimp: str | None = None) -> str:
  fr = " ".join(f"{v:g}" for v in friction)
  return (f'<pair geom1="{geom1}" geom2="{geom2}" condim="{condim}" friction="{fr}" '
          f'solimp="{solimp or PAIR_SOLIMP}"/>')


def assemble(name: str, opts: PhysicsOptions, hand_start, assets: str, world: str,
             pairs: list[str]) -> str:
  """Full MJCF of one task: options, assets, world bodies, contacts, actuators."""
  return f"""<mujoco model="{name}">
  {option_xml(opts)}
  <asset>{assets}</asset>
  <worldbody>
    {world_xml(hand_start)}
    {world}
  </worldbody>
  <contact>
    {"".join(pairs)}
  </contact>
  {actuator_xml()}
</mujoco>"""
