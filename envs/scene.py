"""Shared MJCF builder: physics options, the floating parallel-jaw hand, lights.

Every task scene is assembled from these pieces so that the hand, the timestep
and the solver settings are identical across Lift, Can and Square.

Why a floating hand: robosuite drives a 7-DoF Franka arm with an operational-
space controller (OSC_POSE) so that the end effector follows a Cartesian pose
target.  Simulating the arm in MJX costs many bodies and a Jacobian-based
controller per substep; the tasks only need the *hand* to behave as OSC makes
it behave.  Here a Panda-like hand hangs from six joints (three slides for the
eef position, three hinges pivoting at the eef for its orientation) driven by
the task-space PD law of OSC_POSE (see `osc_forces`), so the action interface
and the closed-loop response are robosuite's while the arm (its reach limits
and its collisions) is absent.  See docs/envs.md.

Physics choices (measured, see docs/envs.md):
  * timestep 0.005 s with 10 substeps per 0.05 s control step (20 Hz);
  * implicitfast integrator, Newton solver, few iterations, eulerdamp off;
  * contacts only through explicit <pair> lists (all geoms have
    contype=conaffinity=0), so MJX checks only the pairs that can touch;
    the palm and finger links are capsules (two contacts per pair in MJX).
"""

from __future__ import annotations

import dataclasses

# --- Timing --------------------------------------------------------------
PHYSICS_DT = 0.005  # s, one mjx.step
SUBSTEPS = 10  # physics steps per control step
CONTROL_DT = PHYSICS_DT * SUBSTEPS  # 0.05 s, 20 Hz

# --- Hand geometry. The hand body's origin is the end effector (the grip site,
# between the finger pads) and is also the pivot of the three hinges, so the
# three slides move the eef and the hinges turn the hand about it, the two
# halves of OSC_POSE's task space. Hand-local +z points from the palm to the
# fingertips; at zero hinge angles the hand points straight down. ----------
FINGER_RANGE = 0.04  # m, travel of each finger (Panda: 0.04)
FINGER_HALF_OPEN = 0.02083  # robosuite's finger qpos at reset (gripper command 0)
PAD_HALF = (0.008, 0.004, 0.016)  # finger pad box half-sizes (x, y thickness, z length)
LINK_RADIUS = 0.007  # finger link capsules, above the pads
LINK_Z = (-0.045, -0.02)  # hand-local z span of the finger link capsule axis
PALM_RADIUS = 0.025  # palm capsule along the finger travel (hand-local y)
PALM_HALF_LENGTH = 0.075
PALM_Z = -0.072  # hand-local z of the palm capsule axis
HAND_QUAT = "0 1 0 0"  # 180 deg about x: hand-local +z is world -z
# A safety margin only: the pads collide with the table, and the eef target is
# kept this far above it (the pad tips are PAD_HALF[2] = 1.6 cm below the eef).
EEF_MIN_HEIGHT = 0.01

# --- Mass properties. The slides carry HAND_MASS (the Panda hand is about
# 0.7 kg; a lighter hand means gentler contact forces at the same gains); its
# centre of mass sits at the pivot and its inertia is isotropic, so translation
# and rotation are decoupled and the hand's mass matrix does not depend on its
# orientation (what OSC achieves with the arm's task-space inertia). --------
HAND_MASS = 0.8  # kg, hand body (the slide base adds BASE_MASS)
BASE_MASS = 0.2
FINGER_MASS = 0.05
HAND_INERTIA = 2e-3  # kg m^2 about every axis through the eef
SLIDE_ARMATURE = 0.0
HINGE_ARMATURE = 1e-3

# --- OSC_POSE's closed loop. robosuite's OSC (kp 150, critically damped)
# sets the target relative to the current pose at every control step and
# tracks it through the arm's dynamics. Per substep the hand gets
# F = m (kp e_pos - kd v) and tau = I (kp e_rot - kd w), gravity compensated
# (gravcomp): unit-inertia task-space PD dynamics, as OSC's decoupling
# intends. The orientation error is the vector part of the error quaternion
# (sin(theta/2) times the axis). The default gains are robosuite's *measured*
# closed loop at this port's 5 ms substep, fitted to the per-step eef travel
# that robosuite 1.5.2's own closed loop shows (docs/envs.md, "Hand
# dynamics"): robosuite's nominal kp = 150, zeta = 1 on a unit mass moves the
# hand 20 % (continuous time) to 40 % (explicit, 5-10 ms steps) too far in
# the first step, since robosuite's arm responds slower than an ideal
# unit-mass loop; these gains match robosuite's held, single and rotation
# responses within 20 %. PhysicsOptions(osc_kp=150, osc_kd=24.49) gives the
# nominal gains instead.
OSC_KP = 90.3  # 1/s^2 per unit inertia
OSC_KD = 16.3  # 1/s per unit inertia (damping ratio 0.86)
SLIDE_FORCE_LIMIT = 60.0  # N
HINGE_TORQUE_LIMIT = 5.0  # N m

# --- Gripper (robosuite's Panda gripper): the command g in [-1 open, 1 closed]
# moves GRIPPER_SPEED per control step towards the commanded side, g = 0 at
# reset (half open); each finger is a position servo on FINGER_RANGE (1 - g)/2,
# force-limited (20 N, robosuite's Panda gripper), over-damped; kp/kv fitted to
# robosuite's measured closing from half open (docs/envs.md).
GRIPPER_SPEED = 0.2
FINGER_KP = 1000.0
FINGER_KV = 115.0
FINGER_FORCE_LIMIT = 20.0  # N


@dataclasses.dataclass(frozen=True)
class PhysicsOptions:
    """Solver settings shared by the tasks (overridable via envs.make)."""

    cone: str = "elliptic"
    impratio: float = 1.0
    iterations: int = 4
    ls_iterations: int = 6
    # None: "sparse" on the CPU, "dense" on accelerators. On the CPU a dense mass
    # matrix adds a second batched LAPACK Cholesky per step, and two of them
    # running at once deadlock jaxlib's CPU kernels at batch >= 256.
    jacobian: str | None = None
    osc_kp: float = OSC_KP  # hand PD gains per unit inertia (see OSC_KP above)
    osc_kd: float = OSC_KD
    # MJX keeps at most this many contacts per condim group, the deepest (its
    # `max_contact_points`): the solver's cost grows with every candidate contact
    # while only a few touch at once. None: the task's MAX_CONTACTS; -1: keep all.
    max_contacts: int | None = None


def with_max_contacts(opts: PhysicsOptions, task_default: int) -> PhysicsOptions:
    """opts with max_contacts set to the task's default where the user left it None."""
    if opts.max_contacts is not None:
        return opts
    return dataclasses.replace(opts, max_contacts=task_default)


def jacobian_for_backend(opts: PhysicsOptions) -> str:
    """The MJCF `jacobian` option: the user's, else sparse on CPU and dense elsewhere."""
    if opts.jacobian is not None:
        if opts.jacobian not in ("dense", "sparse", "auto"):
            raise ValueError(f"jacobian={opts.jacobian!r}; allowed: 'dense', 'sparse', 'auto' or None")
        return opts.jacobian
    import jax

    return "sparse" if jax.default_backend() == "cpu" else "dense"


def option_xml(opts: PhysicsOptions) -> str:
    return f"""
  <option timestep="{PHYSICS_DT}" integrator="implicitfast" cone="{opts.cone}" jacobian="{jacobian_for_backend(opts)}"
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


def _finger_xml(side: str, sign: int) -> str:
    """One finger: a slide along hand-local y, a link capsule and the collision pad.

    The pad's inner face sits at hand-local y = finger qpos, so the opening
    between the pads is q_left - q_right.
    """
    px, py, pz = PAD_HALF
    lo, hi = (0, FINGER_RANGE) if sign > 0 else (-FINGER_RANGE, 0)
    ly = sign * LINK_RADIUS
    return f"""
        <body name="finger_{side}" gravcomp="1">
          <joint name="finger_{side}" type="slide" axis="0 1 0" range="{lo} {hi}" armature="0.01"/>
          <inertial pos="0 {sign * py:.4f} 0" mass="{FINGER_MASS}" diaginertia="2e-5 2e-5 1e-5"/>
          <geom name="link_{side}" type="capsule" size="{LINK_RADIUS}"
                fromto="0 {ly:.4f} {LINK_Z[0]} 0 {ly:.4f} {LINK_Z[1]}" material="hand"/>
          <geom name="pad_{side}" type="box" size="{px} {py} {pz}" pos="0 {sign * py:.4f} 0"
                material="pad"/>
        </body>"""


def world_xml(hand_start: tuple[float, float, float]) -> str:
    """Lights, floor, cameras and the floating hand with its eef at `hand_start`."""
    x, y, z = hand_start
    r, hl = PALM_RADIUS, PALM_HALF_LENGTH
    inertia = f"{HAND_INERTIA} {HAND_INERTIA} {HAND_INERTIA}"
    return f"""
    <light pos="0 -0.6 2.5" dir="0 0.2 -1" diffuse=".8 .8 .8" castshadow="true"/>
    <light pos="1 1 2.5" dir="-0.3 -0.3 -1" diffuse=".4 .4 .4" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 .1" material="floor"/>
    <camera name="frontview" pos="1.3 0 1.45" xyaxes="0 1 0 -0.45 0 0.9"/>
    <camera name="agentview" pos="0.9 -0.9 1.4" xyaxes="0.7 0.7 0 -0.35 0.35 0.87"/>
    <body name="hand_base" pos="{x} {y} {z}" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0" armature="{SLIDE_ARMATURE}"/>
      <joint name="hand_y" type="slide" axis="0 1 0" armature="{SLIDE_ARMATURE}"/>
      <joint name="hand_z" type="slide" axis="0 0 1" armature="{SLIDE_ARMATURE}"/>
      <inertial pos="0 0 0" mass="{BASE_MASS}" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="hand" quat="{HAND_QUAT}" gravcomp="1">
        <joint name="hand_rx" type="hinge" axis="1 0 0" armature="{HINGE_ARMATURE}"/>
        <joint name="hand_ry" type="hinge" axis="0 1 0" armature="{HINGE_ARMATURE}"/>
        <joint name="hand_rz" type="hinge" axis="0 0 1" armature="{HINGE_ARMATURE}"/>
        <inertial pos="0 0 0" mass="{HAND_MASS}" diaginertia="{inertia}"/>
        <geom name="palm" type="capsule" size="{r}" fromto="0 {-hl} {PALM_Z} 0 {hl} {PALM_Z}"
              material="hand"/>
        <site name="grip_site" pos="0 0 0" size="0.004" rgba="1 0 0 .6"/>
        {_finger_xml("left", 1)}
        {_finger_xml("right", -1)}
      </body>
    </body>
"""


HAND_JOINTS = ("hand_x", "hand_y", "hand_z", "hand_rx", "hand_ry", "hand_rz")


def actuator_xml() -> str:
    """Force/torque motors on the six hand joints (the OSC law sets them every
    substep) and force-limited position servos on the fingers."""
    motor = lambda j, lim: f'<motor name="{j}" joint="{j}" ctrlrange="{-lim} {lim}"/>'  # noqa: E731
    finger = lambda j: (
        f'<position name="{j}" joint="{j}" kp="{FINGER_KP}" kv="{FINGER_KV}" '  # noqa: E731
        f'forcerange="{-FINGER_FORCE_LIMIT} {FINGER_FORCE_LIMIT}"/>'
    )
    return (
        "<actuator>"
        + "".join(motor(j, SLIDE_FORCE_LIMIT) for j in HAND_JOINTS[:3])
        + "".join(motor(j, HINGE_TORQUE_LIMIT) for j in HAND_JOINTS[3:])
        + finger("finger_left")
        + finger("finger_right")
        + "</actuator>"
    )


PAIR_SOLIMP = "0.9 0.95 0.001"  # MuJoCo's pair default; stiffer blew up grasps at dt 0.01
PAIR_SOLREF = "0.02 1"  # MuJoCo's default (time constant >= 2 timesteps)
PADS = ("pad_left", "pad_right")
HAND_GEOMS = PADS + ("link_left", "link_right", "palm")  # every colliding part of the hand
# Finger pads against an object: robosuite's pad friction (2, 0.05, 1e-4) combined
# with the object's by MuJoCo's max rule, with torsional friction (condim 4, as
# robosuite's condim-4 objects give): it resists the object turning about the
# pinch axis, without which a nut held by its handle creeps round under its own
# weight. Objects pass their own torsional coefficient (`pad_spin`).
PAD_FRICTION = (2.0, 2.0, 0.05, 1e-4, 1e-4)
PAD_CONDIM = 4
PAD_SOLIMP = PAIR_SOLIMP
# robosuite's pad solref (time constant 0.01 s = 2 timesteps): stiffer than the
# default, so a 16-20 N squeeze sinks the pads ~2 mm instead of ~4.5 mm into a
# 15-20 g nut or can; the energy stored in deeper contacts ejected such objects
# spinning at 50-100 rad/s, which the explicit gyroscopic term then blew up to
# NaN (docs/envs.md, "Non-finite episodes").
PAD_SOLREF = "0.01 1"
HAND_FRICTION = (1.0, 1.0, 5e-3, 1e-4, 1e-4)  # any hand part against the scene


def pair_xml(
    geom1: str,
    geom2: str,
    friction=(1.0, 1.0, 0.005, 1e-4, 1e-4),
    condim: int = 3,
    solimp: str | None = None,
    solref: str | None = None,
) -> str:
    fr = " ".join(f"{v:g}" for v in friction)
    return (
        f'<pair geom1="{geom1}" geom2="{geom2}" condim="{condim}" friction="{fr}" '
        f'solimp="{solimp or PAIR_SOLIMP}" solref="{solref or PAIR_SOLREF}"/>'
    )


def hand_pairs(scene_geoms, object_geoms, hand_geoms=HAND_GEOMS, pad_spin: float = 0.05) -> list[str]:
    """Contact pairs of the hand's parts with fixed scene geoms and with the object's.

    The pads grip the object with PAD_FRICTION (torsional coefficient
    max(0.05, pad_spin), condim 4); every other pair uses HAND_FRICTION.
    Only the pairs listed by a task exist (explicit pairs).
    """
    pad = PAD_FRICTION[:2] + (max(PAD_FRICTION[2], pad_spin),) + PAD_FRICTION[3:]
    pairs = [pair_xml(h, g, HAND_FRICTION) for h in hand_geoms for g in scene_geoms]
    for h in hand_geoms:
        pairs += [
            pair_xml(h, g, pad, condim=PAD_CONDIM, solimp=PAD_SOLIMP, solref=PAD_SOLREF)
            if h in PADS
            else pair_xml(h, g, HAND_FRICTION)
            for g in object_geoms
        ]
    return pairs


def assemble(name: str, opts: PhysicsOptions, hand_start, assets: str, world: str, pairs: list[str]) -> str:
    """Full MJCF of one task: options, assets, world bodies, contacts, actuators."""
    custom = (
        ""
        if opts.max_contacts is None or opts.max_contacts < 0
        else (f'<custom><numeric name="max_contact_points" data="{opts.max_contacts}"/></custom>')
    )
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
  {custom}
</mujoco>"""
