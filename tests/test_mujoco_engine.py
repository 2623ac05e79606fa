"""The mujoco physics engine (MuJoCo's C engine by a host callback, envs/mujoco_engine.py) against MJX.

Agreement is checked on Lift (3 envs): 20 control steps of a fixed random action sequence
(the hand moving in free space, the cube settling: measured max |qpos difference| 3.2e-6,
bound 2e-5) and the first 30 steps of the clean expert's actions (reach, grasp, lift: the
contacts of the grasp make the engines drift apart, measured 5e-4, bound 3e-3; over 60 steps
the difference grows to about 4 mm, so the horizon stops at 30), with the same success and
grasp flags at every step. One compiled MJX step serves both (the whole file ran in 72 s on
the 2-core CPU less loaded; beside another job the MJX compilation alone took 90-150 s). The success predicates are checked on the mujoco engine's own expert episodes of every
task against MJX's predicate on the same qpos. Batches are tiny; the mujoco engine's programs
compile in seconds.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

import envs
from configs import train as config_lib
from envs import mujoco_engine

B = 3
RANDOM_STEPS, RANDOM_TOL = 20, 2e-5
EXPERT_STEPS, EXPERT_TOL = 30, 3e-3


@pytest.fixture(scope="module")
def lift():
    """Lift on both engines, B seeded resets, jitted vmapped steps (one MJX compilation, the program
    of tests/test_envs.py's batch of 3, so a run of both compiles it once through the cache)."""
    keys = jax.random.split(jax.random.PRNGKey(0), B)
    out = {}
    for engine in ("mjx", "mujoco"):
        env = envs.make("lift_mjx", engine=engine)
        out[engine] = (env, jax.jit(jax.vmap(env.reset))(keys), jax.jit(jax.vmap(env.step)))
    return out


def _roll(step, state, actions):
    """States after each action (a Python loop over one compiled step)."""
    states = []
    for a in actions:
        state = step(state, a)
        states.append(state)
    return states


def _stack(states, read):
    return np.stack([np.asarray(read(s)) for s in states])


def _expert_run(env, state, step, steps, seed=5):
    """The clean expert closed loop: (actions (steps, n, 7), states)."""
    expert = jax.jit(jax.vmap(envs.expert(env.name, "clean")))
    actions, states = [], []
    for k in jax.random.split(jax.random.PRNGKey(seed), steps):
        a = expert(state, jax.random.split(k, state.obs.shape[0]))
        state = step(state, a)
        actions.append(a)
        states.append(state)
    return jnp.stack(actions), states


def test_bad_engine_names_and_threads_are_clear_errors():
    with pytest.raises(ValueError, match="unknown physics engine 'bullet'; allowed: mjx, mujoco"):
        envs.make("lift_mjx", engine="bullet")
    with pytest.raises(ValueError, match="for engine='mujoco'"):
        envs.make("lift_mjx", threads=2)
    with pytest.raises(ValueError, match="threads=0"):
        envs.make("lift_mjx", engine="mujoco", threads=0)
    with pytest.raises(ValueError, match="unknown physics engine 'bullet'"):
        config_lib.resolve("lift_mjx", preset="cpu", physics="bullet")
    assert config_lib.resolve("lift_mjx", preset="cpu").physics == "mjx"
    assert config_lib.resolve("lift_mjx", preset="cpu", physics="mujoco").physics == "mujoco"


def test_train_flag_and_the_driver_check():
    import train
    from dlsrl_jax import driver

    args = train.build_parser().parse_args(["--physics=mujoco"])
    assert train.config_from_args(args).physics == "mujoco"
    with pytest.raises(SystemExit):
        train.build_parser().parse_args(["--physics=bullet"])
    env = envs.make("lift_mjx")
    with pytest.raises(ValueError, match="engine='mujoco'"):
        driver.check_engine(config_lib.resolve("lift_mjx", preset="cpu", physics="mujoco"), env)
    # committed runs (mjx) keep their identity: the default is left out of it; a mujoco run's
    # identity names its engine, so neither engine's run folder resumes as the other's
    mjx_cfg = config_lib.resolve("lift_mjx", preset="cpu")
    mujoco_cfg = config_lib.resolve("lift_mjx", preset="cpu", physics="mujoco")
    assert "physics" not in driver.config_identity(mjx_cfg)
    assert driver.config_identity(mujoco_cfg)["physics"] == "mujoco"
    assert not driver.identity_matches(driver.config_identity(mujoco_cfg), mjx_cfg)
    assert not driver.identity_matches(driver.config_identity(mjx_cfg), mujoco_cfg)


def test_random_actions_agree_with_mjx(lift):
    actions = jax.random.uniform(jax.random.PRNGKey(1), (RANDOM_STEPS, B, 7), minval=-1, maxval=1)
    q = {e: _stack(_roll(step, s0, actions), lambda s: s.pipeline_state.qpos) for e, (_, s0, step) in lift.items()}
    assert np.abs(q["mujoco"] - q["mjx"]).max() < RANDOM_TOL


def test_expert_grasp_and_lift_agree_with_mjx(lift):
    """The mujoco engine's expert episodes replayed open loop on MJX: same motion, same rewards."""
    env, s0, step = lift["mujoco"]
    actions, states = _expert_run(env, s0, step, EXPERT_STEPS)
    _, s0_mjx, step_mjx = lift["mjx"]
    replay = _roll(step_mjx, s0_mjx, actions)
    q = _stack(states, lambda s: s.pipeline_state.qpos)
    assert np.abs(q - _stack(replay, lambda s: s.pipeline_state.qpos)).max() < EXPERT_TOL
    success = _stack(states, lambda s: s.metrics["success"])
    assert success[-1].all()  # every episode lifted the cube within 30 steps (they take 27-28)
    np.testing.assert_array_equal(success, _stack(replay, lambda s: s.metrics["success"]))
    # the grasp (pads_touching, from each engine's own contacts) reads the same
    grasped = {e: jax.jit(jax.vmap(lift[e][0].grasped)) for e in lift}
    ours = _stack(states, lambda s: grasped["mujoco"](s.pipeline_state))
    theirs = _stack(replay, lambda s: grasped["mjx"](s.pipeline_state))
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("name, steps", [("lift_mjx", 40), ("can_mjx", 170), ("square_mjx", 140)])
def test_success_predicate_reads_the_same_on_both_engines(name, steps):
    """The expert succeeds on the mujoco engine, and MJX's predicate on its qpos says the same
    at every step (MJX's env evaluated on an mjx.Data holding the mujoco state's qpos)."""
    env_mj, env_mjx = envs.make(name, engine="mujoco"), envs.make(name)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    s0 = jax.jit(jax.vmap(env_mj.reset))(keys)
    _, states = _expert_run(env_mj, s0, jax.jit(jax.vmap(env_mj.step)), steps)
    data = mjx.make_data(env_mjx.sys, impl="jax")

    @jax.jit
    def mjx_success(qpos, info):
        return jax.vmap(lambda q, i: env_mjx._success(data.replace(qpos=q), i))(qpos, info)

    ours = _stack(states, lambda s: s.metrics["success"])
    theirs = _stack(states, lambda s: mjx_success(s.pipeline_state.qpos, s.info))
    assert ours.any(axis=0).all(), "the clean expert should succeed in every episode"
    np.testing.assert_array_equal(ours, theirs)


def test_a_seed_gives_the_same_numbers_twice_whatever_the_threads_and_batch_layout(lift):
    """Bitwise: a second run, one host thread instead of several, and a (2, 2) vmap nest of the
    same four episodes give the same state and observations."""
    keys = jax.random.split(jax.random.PRNGKey(7), 4)
    actions = jax.random.uniform(jax.random.PRNGKey(8), (6, 4, 7), minval=-1, maxval=1)
    env = lift["mujoco"][0]

    def run(env, nest):
        reset, step = jax.vmap(env.reset), jax.vmap(env.step)
        if nest:
            reset, step = jax.vmap(reset), jax.vmap(step)
            shape = lambda x: x.reshape((2, 2) + x.shape[1:])  # noqa: E731
            s = jax.jit(reset)(shape(keys))
            return [np.asarray(x.obs).reshape(4, -1) for x in _roll(jax.jit(step), s, [shape(a) for a in actions])]
        return [np.asarray(x.obs) for x in _roll(jax.jit(step), jax.jit(reset)(keys), actions)]

    first = run(env, nest=False)
    np.testing.assert_array_equal(first, run(env, nest=False))
    np.testing.assert_array_equal(first, run(envs.make("lift_mjx", engine="mujoco", threads=1), nest=False))
    np.testing.assert_array_equal(first, run(env, nest=True))


def test_a_non_finite_step_ends_the_episode_on_the_last_finite_state(lift):
    """As under MJX: a NaN command (MuJoCo's C engine warns and resets; the engine reports it as
    non-finite) ends the episode as a truncated failure on the last finite state."""
    env, s0, step = lift["mujoco"]
    s1 = step(s0, jnp.zeros((B, 7)))
    bad = jnp.zeros((B, 7)).at[1].set(jnp.nan)
    s2 = step(s1, bad)
    np.testing.assert_array_equal(np.asarray(s2.metrics["unstable"]), [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(s2.done), [0.0, 1.0, 0.0])
    assert float(s2.info["truncation"][1]) == 1.0 and float(s2.metrics["success"][1]) == 0.0
    np.testing.assert_array_equal(np.asarray(s2.pipeline_state.qpos[1]), np.asarray(s1.pipeline_state.qpos[1]))
    assert np.all(np.isfinite(np.asarray(s2.obs)))


def test_the_episodes_cube_size_reaches_the_c_model(lift):
    """Lift sets the cube's size per episode: the cube settles at its own half height."""
    env, s0, step = lift["mujoco"]
    s = _roll(step, s0, [jnp.zeros((B, 7))] * 10)[-1]
    z = np.asarray(s.pipeline_state.qpos[:, env._obj_qadr + 2])
    half = np.asarray(s0.info["cube_half"][:, 2])
    np.testing.assert_allclose(z - 0.8, half, atol=2e-4)
    assert mujoco_engine.SUPPORTED_OVERRIDES == ("geom_size",)
