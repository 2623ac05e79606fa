"""JSRL (--algo=jsrl): the guide's share of each episode, the curriculum over it, evaluation, runs."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import (
    ToyReachEnv,
    interrupted_and_resumed_rows,
    shared_env,
    shared_policy,
    tiny_config,
    without_wall_time,
)

import train
from configs import presets
from configs import train as config_lib
from dlsrl_jax import driver
from dlsrl_jax import episodes as episodes_lib
from dlsrl_jax import loop as loop_lib
from dlsrl_jax.algos import jsrl
from dlsrl_jax.algos import jsrl_curriculum as cur_lib
from dlsrl_jax.algos.hparams import hparams_from_dict, stack_hparams

H = 4


JSRL = config_lib.JsrlConfig(stages=3, window=4)


def jsrl_config(**overrides):
    base = dict(algo="jsrl", jsrl=JSRL, initial_rollout_iterations=2, target_entropy=-28.0)
    return tiny_config(**{**base, **overrides})


# ----------------------------------------------------------------------------
# The guide acts for exactly h steps of an episode, the agent for the rest.
# ----------------------------------------------------------------------------


def _single_agent_state(cfg, env, policy, h: int):
    """An unbatched TrainState of one JSRL agent whose episodes give the guide h steps."""
    algo = jsrl.make(cfg, env, policy)
    hp = hparams_from_dict(cfg.float_hparams())
    params, opt, buffer, algo_state = algo.init(jax.random.PRNGKey(0), hp, policy.params)
    algo_state = algo_state.replace(episode_guide_steps=jnp.full((cfg.num_envs,), h, jnp.int32))
    env_state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), cfg.num_envs))
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    state = loop_lib.TrainState(
        params=params,
        opt=opt,
        buffer=buffer,
        env_state=env_state,
        key=jax.random.PRNGKey(2),
        iteration=i32(50),
        env_steps=i32(0),
        updates=i32(0),
        nonfinite_iteration=i32(-1),
        algo_state=algo_state,
    )
    return algo, hp, state


def test_guide_acts_for_exactly_h_steps_and_the_agent_for_the_rest():
    env = ToyReachEnv(radius=0.0)  # never succeeds: every episode lasts max_episode_steps = 12
    policy, cfg, h = shared_policy(), jsrl_config(num_envs=3), 5  # h not a multiple of H = 4
    algo, hp, state = _single_agent_state(cfg, env, policy, h)
    spec = jsrl.sac_spec(cfg, policy)

    @jax.jit
    def chunk_step(state, key):
        k_agent, k_guide = jax.random.split(key)
        obs = state.env_state.obs
        actions, aux = algo.act(state, hp, policy.params, obs, (k_agent, k_guide), jnp.asarray(False))
        guide = jsrl.guide_chunk(policy, policy.params, obs, k_guide)
        agent = jsrl.agent_chunk(spec, state.params.actor, hp, obs, k_agent)
        env_state, chunk = loop_lib.execute_chunk(env, state.env_state, actions, 1.0 - state.env_state.done, -1.0)
        transition = dict(
            obs=obs,
            actions=actions,
            reward=chunk["reward"],
            next_obs=env_state.obs,
            discount_steps=chunk["steps"],
            terminal=jnp.zeros(3),
            done=chunk["done"],
            success=chunk["success"],
            episode_steps=env_state.info["steps"],
        )
        state = algo.store(state, hp, transition, aux).replace(env_state=env_state)
        return state, actions, guide, agent

    by_guide, by_agent = np.zeros(3), np.zeros(3)
    for i in range(env.max_episode_steps // H):
        state, actions, guide, agent = chunk_step(state, jax.random.PRNGKey(10 + i))
        is_guide = np.all(np.asarray(actions == guide), axis=-1)
        is_agent = np.all(np.asarray(actions == agent), axis=-1)
        assert np.all(is_guide ^ is_agent)  # every step is exactly one policy's action
        by_guide += is_guide.sum(axis=1)
        by_agent += is_agent.sum(axis=1)
        # the replay holds every executed chunk, the guide's steps and the agent's alike
        stored = state.buffer.data["actions"][3 * i : 3 * i + 3]
        np.testing.assert_array_equal(np.asarray(stored), np.asarray(actions))
    np.testing.assert_array_equal(by_guide, [h] * 3)
    np.testing.assert_array_equal(by_agent, [env.max_episode_steps - h] * 3)
    assert float(np.asarray(state.env_state.done).min()) == 1.0  # the whole episode was covered


def test_guide_mask_counts_from_the_episodes_own_step():
    mask = np.asarray(jsrl.guide_mask(jnp.array([0, 3, 5, 8]), jnp.array([5, 5, 5, 0]), H))
    np.testing.assert_array_equal(mask, [[1, 1, 1, 1], [1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])


# ----------------------------------------------------------------------------
# The curriculum
# ----------------------------------------------------------------------------

SPEC = cur_lib.CurriculumSpec(stages=4, tolerance=0.9, window=4, start_steps=0, max_episode_steps=300)
N = 6


def _record(cur, finished, success, lengths=None, ends=False, spec=SPEC):
    f = jnp.asarray(finished, jnp.float32)
    lengths = jnp.full((N,), 100.0) if lengths is None else jnp.asarray(lengths, jnp.float32)
    return cur_lib.record_episodes(spec, cur, f, jnp.asarray(success, jnp.float32), lengths, jnp.asarray(ends))


def _stage(cur, spec=SPEC):
    return int(cur.stage), int(cur_lib.guide_steps(spec, cur))


def test_curriculum_starts_from_the_guides_own_episodes():
    cur = cur_lib.init_curriculum(SPEC)
    assert _stage(cur) == (-1, 300)  # the guide acts alone over the initial iterations
    cur = _record(cur, [1, 1, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0], lengths=[100, 300, 5, 5, 5, 5])
    assert _stage(cur) == (-1, 300)
    cur = _record(cur, [0, 0, 1, 1, 0, 0], [0, 0, 1, 0, 0, 0], lengths=[5, 5, 140, 300, 5, 5], ends=True)
    # stage 0: h_0 = mean length of the guide's 4 episodes, reference = their success rate 2/4
    assert _stage(cur) == (0, 210) and float(cur.reference) == 0.5 and int(cur.filled) == 0
    fixed = dataclasses.replace(SPEC, start_steps=120)
    cur = _record(cur_lib.init_curriculum(fixed), [1] * N, [1] * N, ends=True, spec=fixed)
    assert _stage(cur, fixed) == (0, 120)  # an explicit h_0 overrides the measured one


def _at_stage_0(reference=0.5):
    cur = cur_lib.init_curriculum(SPEC)
    return cur.replace(stage=jnp.int32(0), start_steps=jnp.int32(200), reference=jnp.float32(reference))


def test_curriculum_lowers_h_when_recent_success_reaches_the_previous_stage():
    cur = _record(_at_stage_0(), [1, 1, 1, 1, 0, 0], [1, 1, 0, 0, 0, 0])  # window full: 2/4 >= 0.9 x 0.5
    assert _stage(cur) == (1, 150)  # h_i = round(h_0 (n - i) / n), n = 4
    assert float(cur.reference) == 0.5 and int(cur.filled) == 0  # this stage's rate is the next reference
    for stage, h in [(2, 100), (3, 50), (4, 0)]:
        cur = _record(cur, [1, 1, 1, 1, 0, 0], [1, 1, 0, 0, 0, 0])
        assert _stage(cur) == (stage, h)
    cur = _record(cur, [1, 1, 1, 1, 0, 0], [1, 1, 1, 1, 0, 0])
    assert _stage(cur) == (4, 0)  # the last stage (the agent alone) is final


def test_curriculum_keeps_h_when_its_condition_does_not_hold():
    # too few episodes in the window (3 < 4), although all succeeded
    cur = _record(_at_stage_0(), [1, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 0])
    assert _stage(cur) == (0, 200) and int(cur.filled) == 3
    # window full but 1/4 < 0.9 x 0.5
    cur = _record(_at_stage_0(), [1, 1, 1, 1, 0, 0], [1, 0, 0, 0, 0, 0])
    assert _stage(cur) == (0, 200)
    # the window slides: the next 3 episodes succeed, the recent 4 are 3/4 -> now it moves on
    cur = _record(cur, [1, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 0])
    assert _stage(cur) == (1, 150) and abs(float(cur.reference) - 0.75) < 1e-6


def test_window_keeps_the_last_episodes_when_many_finish_at_once():
    cur = cur_lib.push_episodes(_at_stage_0(), jnp.ones(N), jnp.array([0, 0, 1, 1, 1, 1.0]))
    assert int(cur.filled) == 4 and float(cur_lib.recent_success(cur)) == 1.0


# ----------------------------------------------------------------------------
# Runs on the toy task: evaluation is the agent alone, outputs, reproducibility, resume
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def jsrl_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("jsrl")
    return out, driver.run_training(jsrl_config(), shared_env(), shared_policy(), out, progress=False)


def test_run_logs_h_and_resumes_exactly(jsrl_run, tmp_path):
    _, first = jsrl_run
    rows = first.rows["seed=0"]
    assert [r["env_steps"] for r in rows] == [0, 32, 64, 96] and first.compile_counts == {
        "train_interval": 1,
        "evaluate": 1,
    }
    assert all(r["algo"] == "jsrl" and "guide_steps" in r and "curriculum_stage" in r for r in rows[1:])
    assert rows[1]["curriculum_stage"] == 0.0 and 0 < rows[1]["guide_steps"] <= shared_env().max_episode_steps
    assert rows[-1]["updates"] == 2 * 4 and rows[-1]["critic_loss"] > 0
    assert interrupted_and_resumed_rows(jsrl_config(), tmp_path) == without_wall_time(rows)


def test_evaluation_runs_the_agent_alone(jsrl_run):
    cfg = jsrl_config()
    programs = loop_lib.cached_programs(cfg, shared_env(), shared_policy())
    hp = stack_hparams([cfg.float_hparams()])
    states = programs.init(loop_lib.agent_keys([0]), hp)
    gen = shared_policy().params
    episodes = loop_lib.commit_to_device(episodes_lib.evaluation_episodes(0, 6, 4))
    guide_all = states.algo_state.episode_guide_steps  # stage -1: the guide would act throughout
    agent_all = states.algo_state.replace(episode_guide_steps=jnp.zeros_like(guide_all))
    ev_a = programs.evaluate(states, hp, gen, episodes)
    ev_b = programs.evaluate(states.replace(algo_state=agent_all), hp, gen, episodes)
    for k in ("success", "length"):  # h plays no part: the agent acts alone (h = 0)
        np.testing.assert_array_equal(np.asarray(ev_a[k]), np.asarray(ev_b[k]))
    algo, spec, policy = programs.algorithm, jsrl.sac_spec(cfg, shared_policy()), shared_policy()
    obs = jax.vmap(shared_env().reset)(jax.random.split(jax.random.PRNGKey(4), 5)).obs
    keys = jax.random.split(jax.random.PRNGKey(5), 5)

    @jax.jit
    def actions(one, hp0):
        got = algo.eval_act(one, hp0, gen, obs, keys, jnp.asarray(False))
        base = algo.eval_act(one, hp0, gen, obs, keys, jnp.asarray(True))
        agent = jax.vmap(lambda o, k: jsrl.agent_chunk(spec, one.params.actor, hp0, o[None], k)[0])(obs, keys)
        guide = jax.vmap(lambda o, k: jsrl.guide_chunk(policy, gen, o[None], k)[0])(obs, keys)
        return got, agent, base, guide

    got, agent, base, guide = actions(loop_lib.slice_agent(states, 0), loop_lib.slice_agent(hp, 0))
    np.testing.assert_allclose(np.asarray(got), np.asarray(agent), atol=1e-6)
    np.testing.assert_allclose(np.asarray(base), np.asarray(guide), atol=1e-6)
    assert not np.allclose(np.asarray(agent), np.asarray(guide))


def test_presets_and_cli_values():
    for preset in ("cpu", "gpu"):
        cfg = config_lib.resolve("lift_mjx", preset, algo="jsrl")
        assert cfg.target_entropy == -28.0 and cfg.jsrl.stages == presets.ALGO_PRESETS["jsrl"].get(preset, {}).get(
            "jsrl_stages", 10
        )
    assert config_lib.resolve("lift_mjx", "cpu", algo="jsrl", jsrl_stages=7).jsrl.stages == 7
    # the CLI: the baselines evaluate as their papers (mean) unless --eval-mode says otherwise
    parse = lambda argv: train.config_from_args(train.build_parser().parse_args(argv))  # noqa: E731
    assert parse(["--algo=jsrl", "--preset=cpu"]).eval_mode == "mean"
    assert parse(["--algo=dppo", "--preset=gpu"]).eval_mode == "mean"
    assert parse(["--algo=jsrl", "--preset=cpu", "--eval-mode=sample"]).eval_mode == "sample"
    assert parse(["--preset=cpu"]).eval_mode == "sample"  # DLSRL's default is unchanged
    assert parse(["--algo=jsrl", "--preset=cpu", "--jsrl-window=3"]).jsrl.window == 3
    with pytest.raises(ValueError, match="jsrl_tolerance=1.5 is out of range"):
        config_lib.resolve("lift_mjx", "cpu", algo="jsrl", jsrl_tolerance=1.5)


@pytest.mark.slow
def test_learns_on_the_toy_task(tmp_path):
    """The agent alone (h = 0 at evaluation) ends well above the random guide's success."""
    cfg = jsrl_config(
        steps=12288,
        eval_every=1024,
        eval_episodes=64,
        num_envs=8,
        utd=8,
        batch_size=64,
        hidden_width=64,
        hidden_layers=2,
        buffer_size=8192,
        initial_rollout_iterations=16,
        init_alpha=0.1,
        target_entropy=-8.0,
        actor_lr=1e-3,
        critic_lr=1e-3,
        tau=0.02,
        jsrl=dataclasses.replace(JSRL, window=16),
        eval_mode="mean",
        checkpoints=False,
    )
    rows = driver.run_training(cfg, shared_env(), shared_policy(), tmp_path, progress=False).rows["seed=0"]
    base, final = rows[0]["success_rate"], max(r["success_rate"] for r in rows[-2:])
    assert final >= base + 0.2, [(r["success_rate"], r.get("guide_steps")) for r in rows]
