"""The floating hand behaves as robosuite's Panda + OSC_POSE does, and collides.

Reference figures are robosuite 1.5.2's own measured closed-loop response
(`docs/data/robosuite_response_*.json`, printed by
a closed-loop measurement of robosuite 1.5.2). One jitted rollout per task is
shared by the tests of that task (module-scoped fixtures), always of
ROLLOUT_STEPS control steps so that it compiles once per task: the commands
are padded and the trace cut back to their length (a rollout is causal).
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

import envs
from envs import can as can_mod
from envs import rotations as rot
from envs import scene

DATA = os.path.join(os.path.dirname(__file__), "..", "docs", "data")
TOLERANCE = 0.2  # the "within about 20 %"
ROLLOUT_STEPS = 25  # the longest command sequence below


def _reference(task):
    with open(os.path.join(DATA, f"robosuite_response_{task}.json")) as f:
        return json.load(f)


def _command(i=None, value=1.0, grip=-1.0, steps=1):
    a = np.zeros((steps, 7), np.float32)
    if i is not None:
        a[:, i] = value
    a[:, 6] = grip
    return a


@pytest.fixture(scope="module")
def roller():
    """name -> (env, reset state, jitted rollout(state, actions) -> (eef pos, eef quat, fingers))."""
    out = {}

    def make(name):
        if name not in out:
            env = envs.make(name)

            def rollout(state, actions):
                def body(s, a):
                    s = env.step(s, a)
                    d = s.pipeline_state
                    return s, (env.eef_pos(d), env.eef_quat(d), env.gripper_qpos(d), s.info["grip"])

                _, trace = jax.lax.scan(body, state, actions)
                return trace

            compiled = jax.jit(rollout)

            def padded(state, actions):
                actions = np.asarray(actions, np.float32)
                assert len(actions) <= ROLLOUT_STEPS, len(actions)
                pad = np.zeros((ROLLOUT_STEPS - len(actions), 7), np.float32)
                trace = compiled(state, jnp.asarray(np.concatenate([actions, pad])))
                return jax.tree.map(lambda x: x[: len(actions)], trace)

            out[name] = (env, jax.jit(env.reset)(jax.random.PRNGKey(0)), padded)
        return out[name]

    return make


def _travel(roller, name, actions, axis):
    env, s0, roll = roller(name)
    eef = np.asarray(roll(s0, jnp.asarray(actions))[0])
    return np.diff(np.concatenate([np.asarray(env.eef_pos(s0.pipeline_state))[None], eef]), axis=0)[:, axis]


def test_held_translation_matches_robosuite(roller):
    ref = np.asarray(_reference("lift")["x_held_10_then_release_dx"])
    dx = _travel(roller, "lift_mjx", np.concatenate([_command(0, steps=10), _command(steps=10)]), 0)
    assert dx[0] == pytest.approx(ref[0], rel=TOLERANCE)  # first step: 0.0055 m in robosuite
    np.testing.assert_allclose(dx[4:10], ref[4:10], rtol=TOLERANCE)  # up to speed: ~0.0125 m
    assert dx[10] == pytest.approx(ref[10], rel=TOLERANCE)  # the step after the command stops
    assert abs(dx[-1]) < 1e-3  # and the hand comes to rest


def test_single_command_matches_robosuite(roller):
    ref = _reference("lift")
    dx = _travel(roller, "lift_mjx", np.concatenate([_command(0), _command(steps=15)]), 0)
    assert dx.sum() == pytest.approx(ref["x_single_step_total"], rel=TOLERANCE)
    np.testing.assert_allclose(dx[:2], ref["x_single_step_dx"][:2], rtol=TOLERANCE)


def test_held_rotation_matches_robosuite(roller):
    ref = np.asarray(_reference("lift")["rz_held_5_then_release_rad"])
    env, s0, roll = roller("lift_mjx")
    quats = np.asarray(roll(s0, jnp.asarray(np.concatenate([_command(5, steps=5), _command(steps=10)])))[1])
    quats = np.concatenate([np.asarray(env.eef_quat(s0.pipeline_state))[None], quats])
    angle = 2 * np.arccos(np.clip(np.abs(np.sum(quats[1:] * quats[:-1], axis=1)), 0, 1))
    np.testing.assert_allclose(angle[1:5], ref[1:5], rtol=TOLERANCE)  # ~0.06 rad per step
    assert angle[-1] < 5e-3


def test_gripper_starts_half_open_and_closes_as_robosuite(roller):
    ref = _reference("lift")
    env, s0, roll = roller("lift_mjx")
    np.testing.assert_allclose(np.asarray(s0.obs[-2:]), ref["gripper_qpos_at_reset"], atol=1e-4)
    _, _, fingers, grip = roll(s0, jnp.asarray(_command(grip=1.0, steps=20)))
    # the command moves 0.2 per step from 0 (half open) to 1 (closed)
    np.testing.assert_allclose(np.asarray(grip)[:6], [0.2, 0.4, 0.6, 0.8, 1.0, 1.0], atol=1e-6)
    left = np.concatenate([[ref["gripper_qpos_at_reset"][0]], np.asarray(fingers)[:, 0]])
    ref_left = ref["gripper_qpos_at_reset"][0] + np.cumsum(ref["gripper_close_from_reset_left_per_step"])
    closed_90 = lambda q: int(np.argmax(q < 0.1 * q[0]))  # noqa: E731
    assert abs(closed_90(left) - closed_90(np.concatenate([[left[0]], ref_left]))) <= 1
    np.testing.assert_allclose(left[1:9], ref_left[:8], atol=6e-4)


def test_pads_rest_on_the_table(roller):
    """Pushed down with fingers pointing down, the pads stop the hand at the table."""
    _, s0, roll = roller("lift_mjx")
    s = s0.replace(pipeline_state=_moved_hand(roller("lift_mjx")[0], s0, (0.15, 0.15, 0.84), 0.0))
    eef = np.asarray(roll(s, jnp.asarray(_command(2, value=-1.0, grip=1.0, steps=20)))[0])
    lowest = eef[:, 2].min()
    pad_tip = scene.PAD_HALF[2]
    assert 0.8 + pad_tip - 3e-3 < lowest < 0.8 + pad_tip + 5e-3, lowest


def _moved_hand(env, state, eef_pos, finger_q):
    """state's physics with the eef at eef_pos (pointing down) and the fingers at +-finger_q."""
    d = state.pipeline_state
    qpos = d.qpos.at[env._hand_qadr[:3]].set(jnp.asarray(eef_pos) - env._base_pos0)
    qpos = qpos.at[env._hand_qadr[3:]].set(0.0)
    qpos = qpos.at[env._finger_adr].set(jnp.array([finger_q, -finger_q]))
    return mjx.kinematics(env._model(state.info), d.replace(qpos=qpos))


def _closed_hand_push(roller, name, eef_pos, axis, sign, steps=25):
    env, s0, roll = roller(name)
    d = _moved_hand(env, s0, eef_pos, 0.0)
    s = s0.replace(pipeline_state=d, info=dict(s0.info, grip=jnp.ones(())))
    return np.asarray(roll(s, jnp.asarray(_command(axis, value=sign, grip=1.0, steps=steps)))[0])


def test_closed_hand_is_stopped_by_the_peg(roller):
    """Pushed along +x into the Square peg at mid height, the hand stops at its face."""
    from envs import square

    face = square.PEG_XY[0] - square.PEG_HALF[0]
    eef = _closed_hand_push(roller, "square_mjx", (face - 0.06, square.PEG_XY[1], 0.90), 0, 1.0)
    assert eef[:, 0].max() < face, eef[:, 0].max()  # no part of the hand passes into the peg
    assert eef[-1, 0] > face - 0.03  # it did travel up to the peg


def test_closed_hand_is_stopped_by_a_bin_wall(roller):
    """Pushed along +y against the wall between the bins, the hand stops at it."""
    (_, wy, _), (_, half_y, _) = can_mod.wall_boxes()["wall_middle"]
    face = wy - half_y
    eef = _closed_hand_push(roller, "can_mjx", (0.1, face - 0.07, 0.86), 1, 1.0)
    assert eef[:, 1].max() < face, eef[:, 1].max()
    assert eef[-1, 1] > face - 0.03


@pytest.mark.parametrize("name", ["can_mjx", "square_mjx"])
def test_object_pose_in_the_eef_frame(name):
    """obs[7:14] = (R_eef^T (p_obj - p_eef), q_eef^-1 q_obj) as robosuite 1.5's <obj>_to_robot0_eef."""
    env = envs.make(name)
    s = jax.jit(env.reset)(jax.random.PRNGKey(4))
    d = s.pipeline_state
    hinge = jnp.array([0.3, -0.2, 1.1])
    qpos = d.qpos.at[env._hand_qadr[3:]].set(hinge)
    obs = np.asarray(jax.jit(env._obs)(d.replace(qpos=qpos), s.info))
    p_obj, q_obj = obs[0:3], np.concatenate([obs[6:7], obs[3:6]])  # wxyz
    p_eef, q_eef = obs[-9:-6], np.concatenate([obs[-3:-2], obs[-6:-3]])
    r_eef = np.asarray(rot.quat_to_mat(jnp.asarray(q_eef)))
    np.testing.assert_allclose(obs[7:10], r_eef.T @ (p_obj - p_eef), atol=1e-5)
    rel = np.asarray(rot.quat_mul(rot.quat_conj(jnp.asarray(q_eef)), jnp.asarray(q_obj)))
    np.testing.assert_allclose(obs[10:14], np.concatenate([rel[1:], rel[:1]]), atol=1e-5)
    # and the orientation is the hinge chain's: not the identity here
    assert abs(abs(q_eef[0]) - 1.0) > 1e-2
