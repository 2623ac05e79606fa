"""Behaviour of the MJX task ports: interface, determinism, spawn ranges,
success predicates, agreement with classic MuJoCo.

Compiled functions are shared through module-scoped fixtures; batches are tiny.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from brax.envs.base import Env
from mujoco import mjx

import envs
from envs import rotations as rot
from envs import scene

OBS_SIZE = {"lift_mjx": 19, "can_mjx": 23, "square_mjx": 23}
HORIZON = {"lift_mjx": 300, "can_mjx": 300, "square_mjx": 400}


@pytest.fixture(scope="module")
def all_envs():
    return {n: envs.make(n) for n in envs.ENV_NAMES}


def test_make_rejects_unknown_names_and_overrides():
    with pytest.raises(ValueError, match="lift_mjx"):
        envs.make("lift")
    with pytest.raises(ValueError, match="reward"):
        envs.make("lift_mjx", rewrd="dense")
    with pytest.raises(ValueError, match="sparse"):
        envs.make("lift_mjx", reward="shaped")


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_interface_shapes_and_dtypes(all_envs, name):
    env = all_envs[name]
    assert isinstance(env, Env)
    assert env.observation_size == OBS_SIZE[name]
    assert env.action_size == 7
    assert env.max_episode_steps == HORIZON[name]
    assert env.control_dt == pytest.approx(0.05)
    assert isinstance(env.mj_model, mujoco.MjModel)
    assert mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, env.obj_body) >= 0
    # shapes without compiling: abstract evaluation of reset and step
    s = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    s2 = jax.eval_shape(env.step, s, jax.ShapeDtypeStruct((7,), jnp.float32))
    for st in (s, s2):
        assert st.obs.shape == (OBS_SIZE[name],) and st.obs.dtype == jnp.float32
        assert st.reward.shape == () and st.reward.dtype == jnp.float32
        assert st.done.shape == () and st.done.dtype == jnp.float32
        assert st.metrics["success"].dtype == jnp.float32
        assert st.info["steps"].dtype == jnp.int32
        assert st.info["truncation"].dtype == jnp.float32
        assert isinstance(st.pipeline_state, mjx.Data)


def test_brax_training_wrappers_accept_the_env(all_envs):
    """brax's Vmap/Episode/AutoReset wrappers trace reset and step unchanged."""
    from brax.envs.wrappers import training

    env = training.wrap(all_envs["can_mjx"], episode_length=300, action_repeat=1)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    s = jax.eval_shape(env.reset, keys)
    s2 = jax.eval_shape(env.step, s, jax.ShapeDtypeStruct((4, 7), jnp.float32))
    assert s2.obs.shape == (4, 23) and s2.done.shape == (4,)
    assert s2.metrics["success"].shape == (4,)


@pytest.fixture(scope="module")
def reset_batches(all_envs):
    """Per env: 64 reset states from one jitted vmapped reset (one compilation)."""
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    out = {}
    for n, e in all_envs.items():
        vreset = jax.jit(jax.vmap(e.reset))
        out[n] = (keys, vreset(keys), vreset)
    return out


def _index(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


@pytest.fixture(scope="module")
def lift_fns(all_envs, reset_batches):
    env = all_envs["lift_mjx"]
    keys, states, _ = reset_batches["lift_mjx"]
    reset = lambda i: _index(states, i)  # reset state of keys[i]
    return env, reset, jax.jit(env.step), jax.jit(jax.vmap(env.step))


def test_batch_equals_single_runs(lift_fns):
    env, reset, step, vstep = lift_fns
    actions = jax.random.uniform(jax.random.PRNGKey(2), (2, 3, 7), minval=-1, maxval=1)
    batch = jax.tree.map(lambda *x: jnp.stack(x), *[reset(i) for i in range(3)])
    for t in range(2):
        batch = vstep(batch, actions[t])
    for i in range(3):
        single = reset(i)
        for t in range(2):
            single = step(single, actions[t, i])
        np.testing.assert_allclose(np.asarray(batch.obs[i]), np.asarray(single.obs), atol=1e-5)
        np.testing.assert_allclose(
            np.asarray(batch.pipeline_state.qpos[i]), np.asarray(single.pipeline_state.qpos), atol=1e-5
        )


def test_same_key_same_trajectory_bitwise(lift_fns, reset_batches):
    env, reset, step, vstep = lift_fns
    a = jnp.array([0.3, -0.2, -0.5, 0.1, 0.0, 0.4, 1.0])
    # reset itself: same key, same state, bit for bit
    keys, states, vreset = reset_batches["lift_mjx"]
    again = vreset(keys)
    np.testing.assert_array_equal(np.asarray(again.obs), np.asarray(states.obs))

    def run(i):
        s = reset(i)
        obs = [s.obs]
        for _ in range(3):
            s = step(s, a)
            obs.append(s.obs)
        return np.stack([np.asarray(o) for o in obs])

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_reset_within_spawn_ranges(all_envs, reset_batches, name):
    env = all_envs[name]
    _, states, _ = reset_batches[name]
    p = np.asarray(states.pipeline_state.xpos[:, env._obj_id])
    q = np.asarray(states.pipeline_state.xquat[:, env._obj_id])
    yaw = 2 * np.arctan2(q[:, 3], q[:, 0])
    assert np.all(np.abs(q[:, 1:3]) < 1e-6)  # upright, only yaw
    assert np.ptp(np.mod(yaw, 2 * np.pi)) > 4.0  # yaw spread over the circle
    if name == "lift_mjx":
        half = np.asarray(states.info["cube_half"])
        assert half.min() >= 0.020 and half.max() <= 0.022
        assert np.all(np.abs(p[:, :2]) <= 0.03 + 1e-6)
        np.testing.assert_allclose(p[:, 2], 0.8 + 0.01 + half[:, 2], atol=1e-6)  # dropped from 1 cm
    elif name == "can_mjx":
        # robosuite's range minus its horizontal radius of the can (0.0354), resting on the floor
        assert np.all(np.abs(p[:, 0] - 0.1) <= 0.145 - 0.0354 + 1e-6)
        assert np.all(np.abs(p[:, 1] + 0.25) <= 0.195 - 0.0354 + 1e-6)
        assert np.ptp(p[:, 1]) > 0.2  # the range is used
        np.testing.assert_allclose(p[:, 2], 0.82 + 0.04, atol=1e-6)
    else:
        assert np.all((p[:, 0] >= -0.115 - 1e-6) & (p[:, 0] <= -0.11 + 1e-6))
        assert np.all((p[:, 1] >= 0.11 - 1e-6) & (p[:, 1] <= 0.225 + 1e-6))
        np.testing.assert_allclose(p[:, 2], 0.89, atol=1e-6)  # dropped as robosuite's sampler does
    # nothing succeeded at reset; the gripper starts half open (robosuite's finger qpos)
    assert np.all(np.asarray(states.metrics["success"]) == 0)
    np.testing.assert_allclose(np.asarray(states.obs[:, -2:]), [[0.02083, -0.02083]] * 64, atol=1e-6)


def _placed_impl(env, state, obj_pos, eef_pos):
    """A state with the object at obj_pos (upright) and the eef at eef_pos."""
    d = state.pipeline_state
    qpos = d.qpos.at[env._obj_qadr : env._obj_qadr + 7].set(
        jnp.concatenate([jnp.asarray(obj_pos), jnp.array([1.0, 0, 0, 0])])
    )
    qpos = qpos.at[env._hand_qadr[:3]].set(jnp.asarray(eef_pos) - env._base_pos0)
    qpos = qpos.at[env._hand_qadr[3:]].set(0.0)
    return mjx.kinematics(env._model(state.info), d.replace(qpos=qpos))


@pytest.fixture(scope="module")
def placers(all_envs, reset_batches):
    """Per env: a reset state and jitted (state, obj_pos, eef_pos) -> (data, success)."""
    out = {}
    for name, env in all_envs.items():

        def place(state, obj_pos, eef_pos, env=env):
            d = _placed_impl(env, state, obj_pos, eef_pos)
            return d, env._success(d, state.info)

        out[name] = (_index(reset_batches[name][1], 0), jax.jit(place))
    return out


@pytest.mark.parametrize(
    "name,obj,eef,expected",
    [
        ("lift_mjx", (0.0, 0.0, 0.86), (0.0, 0.0, 0.86), 1.0),  # lifted (held)
        ("lift_mjx", (0.0, 0.0, 0.83), (0.0, 0.0, 0.83), 0.0),  # only just off the table
        ("can_mjx", (0.2, 0.4, 0.86), (0.2, 0.4, 1.0), 1.0),  # in the quadrant, released
        ("can_mjx", (0.2, 0.4, 0.86), (0.2, 0.4, 0.865), 0.0),  # in the quadrant, still held
        ("can_mjx", (0.05, 0.4, 0.86), (0.05, 0.4, 1.0), 0.0),  # target bin, other quadrant
        ("can_mjx", (0.2, 0.2, 0.86), (0.2, 0.2, 1.0), 0.0),  # target bin, y below the divider
        ("can_mjx", (0.2, 0.4, 0.95), (0.2, 0.4, 1.1), 0.0),  # above the quadrant
        ("square_mjx", (0.23, 0.1, 0.83), (0.28, 0.1, 0.84), 1.0),  # on the peg
        ("square_mjx", (0.23, 0.1, 0.95), (0.28, 0.1, 0.96), 0.0),  # above the peg
        ("square_mjx", (0.30, 0.1, 0.83), (0.35, 0.1, 0.84), 0.0),  # beside the peg
        ("square_mjx", (0.23, 0.1, 0.83), (0.23, 0.1, 0.84), 0.0),  # gripper at the nut centre
    ],
)
def test_success_predicates(placers, name, obj, eef, expected):
    state, place = placers[name]
    _, success = place(state, jnp.asarray(obj), jnp.asarray(eef))
    assert float(success) == expected


def test_done_reward_and_truncation_follow_success_and_horizon(lift_fns, placers):
    env, reset, step, _ = lift_fns
    s = reset(4)
    # at the last step of the horizon without success: done and truncated
    s = s.replace(info=dict(s.info, steps=jnp.int32(env.max_episode_steps - 1)))
    s = step(s, jnp.zeros(7))
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    assert float(s.reward) == 0.0
    # success: reward 1, done, not truncated
    s = reset(4)
    d, _ = placers["lift_mjx"][1](s, jnp.array([0.0, 0.0, 0.9]), jnp.array([0.0, 0.0, 0.9]))
    s = step(s.replace(pipeline_state=d), jnp.zeros(7))
    assert float(s.metrics["success"]) == 1.0 and float(s.reward) == 1.0
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 0.0


def test_a_step_whose_physics_goes_non_finite_ends_the_episode_on_the_last_finite_state(lift_fns):
    """A NaN command drives the simulation non-finite: the episode ends, truncated and failed,
    the state stays the last finite one, and `unstable` says why; a finite step is untouched."""
    env, reset, step, _ = lift_fns
    s0 = step(reset(5), jnp.zeros(7))
    assert float(s0.metrics["unstable"]) == 0.0 and float(s0.done) == 0.0
    s1 = step(s0, jnp.full(7, jnp.nan))
    assert float(s1.metrics["unstable"]) == 1.0
    assert float(s1.done) == 1.0 and float(s1.info["truncation"]) == 1.0
    assert float(s1.metrics["success"]) == 0.0 and np.isfinite(float(s1.reward))
    assert np.all(np.isfinite(np.asarray(s1.obs)))
    np.testing.assert_array_equal(np.asarray(s1.pipeline_state.qpos), np.asarray(s0.pipeline_state.qpos))
    np.testing.assert_array_equal(np.asarray(s1.pipeline_state.qvel), np.asarray(s0.pipeline_state.qvel))


def test_mjx_agrees_with_classic_mujoco(lift_fns):
    """The MJX model is a real MuJoCo model: same ctrl sequence, same motion."""
    env, reset, step, _ = lift_fns
    s = reset(5)
    # classic model with this episode's cube size
    m = env.mj_model
    size = np.asarray(s.info["cube_half"])
    m.geom_size[env._cube_geom] = size
    data = mujoco.MjData(m)
    data.qpos[:] = np.asarray(s.pipeline_state.qpos)
    data.qvel[:] = 0.0
    mujoco.mj_forward(m, data)
    a = jnp.array([0.4, 0.2, -0.6, 0.0, 0.0, 0.3, -1.0])
    osc = jax.jit(env.osc_forces)
    for t in range(8):
        s = step(s, a if t < 6 else jnp.array([0, 0, 0, 0, 0, 0, 1.0]))
        fingers = np.asarray(s.pipeline_state.ctrl)[6:]
        for _ in range(scene.SUBSTEPS):  # the OSC law, recomputed every substep as in env.step
            hand = osc(jnp.asarray(data.qpos), jnp.asarray(data.qvel), s.info["target_pos"], s.info["target_quat"])
            data.ctrl[:] = np.concatenate([np.asarray(hand), fingers])
            mujoco.mj_step(m, data)
    np.testing.assert_allclose(np.asarray(s.pipeline_state.qpos), data.qpos, atol=2e-3)
    np.testing.assert_allclose(np.asarray(s.pipeline_state.xpos), data.xpos, atol=2e-3)
    m.geom_size[env._cube_geom] = 0.021


def test_rotations_round_trip():
    key = jax.random.PRNGKey(0)
    rv = jax.random.normal(key, (16, 3)) * 0.8
    q = rot.axis_angle_to_quat(rv)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(q), axis=-1), 1.0, atol=1e-6)
    m = rot.quat_to_mat(q)
    e = rot.mat_to_euler_xyz(m)
    rx = rot.axis_angle_to_quat(jnp.stack([e[:, 0], 0 * e[:, 0], 0 * e[:, 0]], -1))
    ry = rot.axis_angle_to_quat(jnp.stack([0 * e[:, 1], e[:, 1], 0 * e[:, 1]], -1))
    rz = rot.axis_angle_to_quat(jnp.stack([0 * e[:, 2], 0 * e[:, 2], e[:, 2]], -1))
    back = rot.quat_to_mat(rot.quat_mul(rot.quat_mul(rx, ry), rz))
    np.testing.assert_allclose(np.asarray(back), np.asarray(m), atol=1e-5)


@pytest.mark.slow
def test_grasp_holds_through_200_steps_of_carrying(all_envs):
    """Lift the cube with the expert, then carry it around for 200 steps."""
    env = all_envs["lift_mjx"]
    pol = envs.expert("lift_mjx", "clean")

    def episode(key):
        s = env.reset(key)

        def body(s, t):
            wiggle = 0.3 * jnp.array(
                [jnp.cos(t / 10.0), jnp.sin(t / 10.0), 0.2 * jnp.sin(t / 7.0), 0.0, 0.0, 0.2 * jnp.sin(t / 5.0), 1.0]
            )
            a = jnp.where(t < 30, pol(s, key), wiggle)
            s = env.step(s, a)
            return s, (s.obs[0:3] - s.obs[10:13], s.obs[2])

        _, (rel, z) = jax.lax.scan(body, s, jnp.arange(230))
        return rel, z

    rel, z = jax.device_get(jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(0), 4)))
    assert np.all(np.isfinite(rel))
    drift = np.abs(rel[:, 30:] - rel[:, 30:31]).max(axis=(1, 2))
    assert np.all(drift < 0.015), drift  # measured ~0.010 (slow creep of soft contacts)
    assert np.all(z[:, 30:] > 0.88)  # never dropped


@pytest.mark.slow
@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_random_actions_stay_finite_and_bounded(all_envs, name):
    env = all_envs[name]

    def episode(key):
        s = env.reset(key)

        def body(s, k):
            s = env.step(s, jax.random.uniform(k, (7,), minval=-1.0, maxval=1.0))
            return s, (s.obs, s.pipeline_state.qvel)

        _, out = jax.lax.scan(body, s, jax.random.split(key, 200))
        return out

    obs, qvel = jax.device_get(jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(1), 8)))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(qvel))
    # no interpenetration blow-ups: the object is never shot away
    obj_lin = qvel[..., env._obj_vadr : env._obj_vadr + 3]
    assert np.linalg.norm(obj_lin, axis=-1).max() < 5.0
    assert np.all(obs[..., 2] > 0.7) and np.all(obs[..., 2] < 1.5)  # object stays in the scene


def test_cpu_models_use_the_sparse_mass_matrix(all_envs):
    """On the CPU a dense mass matrix adds a second batched LAPACK Cholesky per
    physics step (beside the Newton solver's); two running at once deadlock
    jaxlib's CPU kernels at batch >= 256 (see test_batch_256_rollout_finishes)."""
    from mujoco.mjx._src import support

    for env in all_envs.values():
        assert scene.jacobian_for_backend(env.physics) == ("sparse" if jax.default_backend() == "cpu" else "dense")
        if jax.default_backend() == "cpu":
            assert support.is_sparse(env.sys)
    with pytest.raises(ValueError, match="jacobian"):
        scene.jacobian_for_backend(scene.PhysicsOptions(jacobian="diagonal"))


_BATCH_ROLLOUT = """
import jax, envs
env = envs.make("lift_mjx")
keys = jax.random.split(jax.random.PRNGKey(0), 256)
s = jax.jit(jax.vmap(env.reset))(keys)
def roll(s, k):
  body = lambda s, k: (env.step(s, jax.random.uniform(k, (7,), minval=-1, maxval=1)), None)
  return jax.lax.scan(body, s, jax.random.split(k, 3))[0].obs
print(float(jax.jit(jax.vmap(roll))(s, keys).sum()))
"""


@pytest.mark.slow
def test_batch_256_rollout_finishes():
    """Regression: with a dense mass matrix this rollout hung (both cores idle) on
    the 2-core CPU: two lapack_spotrf_ffi thunks each waiting in ParallelBatchMap
    for the other's thread. Run in a subprocess so that a hang fails the test."""
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(
        [sys.executable, "-c", _BATCH_ROLLOUT], env=env, cwd=root, timeout=900, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert np.isfinite(float(out.stdout.strip().splitlines()[-1]))
