"""The evaluation protocol: reporting vs selection episodes of an eval seed, paired across methods."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import shared_env, shared_policy, tiny_config

from dlsrl_jax import episodes as ep
from dlsrl_jax import loop as loop_lib
from dlsrl_jax.algos.hparams import stack_hparams

H = 4


def _initial_obs(episodes: ep.EvalEpisodes) -> np.ndarray:
    return np.asarray(jax.vmap(shared_env().reset)(episodes.reset_keys).obs)


def test_episode_i_depends_on_seed_family_and_index_only():
    few = ep.family_episodes(7, ep.REPORTING, 3)
    many = ep.family_episodes(7, ep.REPORTING, 10)
    np.testing.assert_array_equal(np.asarray(few.reset_keys), np.asarray(many.reset_keys[:3]))
    np.testing.assert_array_equal(np.asarray(few.act_keys), np.asarray(many.act_keys[:3]))
    both = ep.evaluation_episodes(7, 3, 5)
    sel = ep.family_episodes(7, ep.SELECTION, 5)
    np.testing.assert_array_equal(np.asarray(both.reset_keys[3:]), np.asarray(sel.reset_keys))
    rep, rest = ep.split_families(np.arange(8), 3)
    assert rep.tolist() == [0, 1, 2] and rest.tolist() == [3, 4, 5, 6, 7]


def test_reporting_selection_and_other_seeds_start_elsewhere():
    rep = _initial_obs(ep.family_episodes(0, ep.REPORTING, 50))
    sel = _initial_obs(ep.family_episodes(0, ep.SELECTION, 50))
    other = _initial_obs(ep.family_episodes(1, ep.REPORTING, 50))
    as_set = lambda obs: {tuple(np.round(o, 6)) for o in obs}  # noqa: E731
    assert len(as_set(rep)) == 50  # distinct initial states within a family
    assert not as_set(rep) & as_set(sel)  # the two families share no initial state
    assert not as_set(rep) & as_set(other)
    # and none is the initial state of the training envs of seed 0 (loop.init_one's stream)
    k_env = jax.random.split(jax.random.PRNGKey(0), 4)[1]
    train = np.asarray(jax.vmap(shared_env().reset)(jax.random.split(k_env, 50)).obs)
    assert not as_set(rep) & as_set(train)


def test_bad_protocol_arguments_are_clear_errors():
    with pytest.raises(ValueError, match="unknown episode family"):
        ep.family_episodes(0, "test", 3)
    with pytest.raises(ValueError, match="eval_seed=-1 is out of range"):
        ep.family_episodes(-1, ep.REPORTING, 3)
    with pytest.raises(ValueError, match="num_reporting=0"):
        ep.evaluation_episodes(0, 0, 3)


def _towards_goal(obs, keys):
    """The toy task's scripted policy: one chunk covers the way to the goal (at most full speed)."""
    step = jnp.clip((obs[:, 2:4] - obs[:, 0:2]) / (shared_env().speed * H), -1.0, 1.0)
    return jnp.broadcast_to(jnp.pad(step, ((0, 0), (0, 5)))[:, None], (obs.shape[0], H, 7))


def test_rollout_runs_any_acting_policy_on_the_episodes():
    """A scripted acting policy (heads for the goal) evaluated with the same helper as the agents."""
    env = shared_env()
    episodes = ep.evaluation_episodes(3, 8, 4)

    out = jax.jit(lambda e: loop_lib.rollout_episodes(env, _towards_goal, e, H))(episodes)
    assert out["success"].shape == (12,) and bool(jnp.all(out["success"] == 1.0))
    assert bool(jnp.all((out["length"] >= 1) & (out["length"] <= env.max_episode_steps)))
    idle = loop_lib.rollout_episodes(env, lambda o, k: jnp.zeros((o.shape[0], H, 7)), episodes, H)
    np.testing.assert_array_equal(np.asarray(idle["length"])[idle["success"] == 0], env.max_episode_steps)


@pytest.fixture(scope="module")
def two_programs():
    """The dlsrl program of test_loop (cached) and a dsrl one, each with its own training seed."""
    out = {}
    for algo, seed in (("dlsrl", 0), ("dsrl", 3)):
        cfg = tiny_config(algo=algo, seed=seed)
        programs = loop_lib.cached_programs(cfg, shared_env(), shared_policy())
        hp = stack_hparams([cfg.float_hparams()])
        states = programs.init(loop_lib.agent_keys([seed]), hp)
        out[algo] = (programs, *loop_lib.commit_to_device((states, hp)))
    return out


def test_base_policy_is_paired_across_algorithms_and_training_seeds(two_programs):
    # per-agent episodes of one training seed (the layout training runs pass, so these calls share
    # test_loop's compiled evaluation and its no-recompilation count holds in a whole-suite run)
    episodes = loop_lib.commit_to_device(ep.agent_episodes(11, [0], 6, 4))
    results = [
        jax.device_get(p.evaluate_base(s, h, shared_policy().params, episodes)) for p, s, h in two_programs.values()
    ]
    for key in ("success", "length"):
        np.testing.assert_array_equal(results[0][key], results[1][key])
    other_seed = jax.device_get(
        two_programs["dsrl"][0].evaluate_base(
            two_programs["dsrl"][1],
            two_programs["dsrl"][2],
            shared_policy().params,
            loop_lib.commit_to_device(ep.agent_episodes(12, [0], 6, 4)),
        )
    )
    assert not np.array_equal(other_seed["length"], results[0]["length"])


def test_an_episode_does_not_depend_on_its_batch(two_programs):
    """Reporting episodes 0-5 beside selection episodes or beside reporting episodes 6-7: the same
    outcomes, since each episode acts on its own keys (same batch size: one compiled program)."""
    env = shared_env()

    def hesitant(obs, keys):  # heads for the goal at a speed drawn from the episode's chunk key
        speed = jax.vmap(lambda k: jax.random.uniform(k, (), minval=0.0, maxval=0.5))(keys)
        return speed[:, None, None] * _towards_goal(obs, keys)

    rollout = jax.jit(lambda e: loop_lib.rollout_episodes(env, hesitant, e, H)["length"])
    a, b = np.asarray(rollout(ep.evaluation_episodes(5, 6, 4))), np.asarray(rollout(ep.evaluation_episodes(5, 8, 2)))
    np.testing.assert_array_equal(a[:6], b[:6])
    assert len(set(a.tolist())) > 2  # the outcomes do depend on the keys
    programs, states, hp = two_programs["dlsrl"]
    agent = [
        np.asarray(
            programs.evaluate(
                states, hp, shared_policy().params, loop_lib.commit_to_device(ep.agent_episodes(5, [0], n_r, n_s))
            )["length"]
        )
        for n_r, n_s in ((6, 4), (8, 2))
    ]
    np.testing.assert_array_equal(agent[0][:, :6], agent[1][:, :6])


def test_each_training_seed_has_its_own_episodes_shared_by_every_method():
    """Training runs score seed k on seed k's families: other initial states than seed j's (and
    than the seed-independent family), the same for every method or sweep setting of seed k."""
    as_set = lambda e: {tuple(np.round(o, 6)) for o in _initial_obs(e)}  # noqa: E731
    seed0, seed1 = (ep.family_episodes(0, ep.REPORTING, 30, training_seed=k) for k in (0, 1))
    assert not as_set(seed0) & as_set(seed1)
    assert not as_set(seed0) & as_set(ep.family_episodes(0, ep.REPORTING, 30))
    assert not as_set(seed0) & as_set(ep.family_episodes(0, ep.SELECTION, 30, training_seed=0))
    stacked = ep.agent_episodes(0, [0, 1, 0], 30, 0)  # e.g. two sweep settings of seed 0
    assert stacked.reset_keys.shape == (3, 30, 2)
    for i, k in enumerate((0, 1, 0)):
        mine = ep.evaluation_episodes(0, 30, 0, training_seed=k)
        np.testing.assert_array_equal(np.asarray(stacked.reset_keys[i]), np.asarray(mine.reset_keys))
        np.testing.assert_array_equal(np.asarray(stacked.act_keys[i]), np.asarray(mine.act_keys))
    with pytest.raises(ValueError, match="training_seed"):
        ep.family_episodes(0, ep.REPORTING, 3, training_seed=-1)


def test_per_agent_episodes_evaluate_each_agent_on_its_own(two_programs):
    """Episodes with an agent axis ((agents, n, 2) keys, what training runs pass) give each agent
    the results of evaluating it alone on its seed's episodes."""
    programs, states, hp = two_programs["dsrl"]
    params = shared_policy().params
    mine = ep.evaluation_episodes(11, 6, 4, training_seed=3)
    alone = jax.device_get(programs.evaluate_base(states, hp, params, loop_lib.commit_to_device(mine)))
    stacked = jax.device_get(
        programs.evaluate_base(states, hp, params, loop_lib.commit_to_device(ep.agent_episodes(11, [3], 6, 4)))
    )
    for key in ("success", "length"):
        np.testing.assert_array_equal(alone[key], stacked[key])
