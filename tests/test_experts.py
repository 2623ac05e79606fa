"""The scripted experts solve the tasks (few seeded episodes here; the
500-episode figures come from `python -m dlsrl_jax.data`, see docs/envs.md).

Rollouts go through `dlsrl_jax.data.collect`, whose compiled episode function
is cached per process, so tests/test_data.py reuses the Lift compilation.
"""

import jax
import numpy as np
import pytest

import envs
from dlsrl_jax import data
from envs import experts


# Square's MJX episodes cost about 4 minutes of the 2-core CI machine (compile and 4 episodes at
# full optimisation): they run with -m slow; the default run checks Square's clean expert on the
# mujoco engine with MJX's success predicate (tests/test_mujoco_engine.py).
@pytest.fixture(
    scope="module",
    params=[pytest.param(n, marks=pytest.mark.slow) if n == "square_mjx" else n for n in envs.ENV_NAMES],
)
def clean_demos(request):
    name = request.param
    return name, data.collect(name, episodes=4, quality="clean", seed=2024, chunk=2, progress=False)


def test_clean_expert_succeeds(clean_demos):
    name, d = clean_demos
    assert np.all(d["episode_success"]), f"{name}: {d['episode_success']}"
    assert np.all(np.isfinite(d["observations"]))
    assert np.all(np.abs(d["actions"]) <= 1.0)
    # episodes stop at success, well before the horizon
    lengths = np.diff(np.concatenate([[0], d["episode_ends"]]))
    assert np.all(lengths < envs.make(name).max_episode_steps)


def test_expert_rollouts_are_deterministic(clean_demos):
    name, d = clean_demos
    again = data.collect(name, episodes=4, quality="clean", seed=2024, chunk=2, progress=False)
    for k in ("observations", "actions", "episode_ends", "episode_success"):
        np.testing.assert_array_equal(d[k], again[k])


def test_expert_factory_validates_arguments():
    with pytest.raises(ValueError, match="lift_mjx"):
        envs.expert("nope")
    with pytest.raises(ValueError, match="clean"):
        envs.expert("lift_mjx", quality="expert")


def test_mh_operators_form_a_mixture():
    """MH operators differ per episode: tiers with different speeds and noise."""
    ops = jax.vmap(experts.sample_operator)(jax.random.split(jax.random.PRNGKey(0), 600))
    noise = np.asarray(ops.noise)
    levels, counts = np.unique(noise, return_counts=True)
    assert len(levels) == 3
    np.testing.assert_allclose(counts / counts.sum(), experts.MH_TIER_PROBS, atol=0.06)
    assert np.asarray(ops.speed).min() < 0.6 < np.asarray(ops.speed).max()
    assert float(experts.clean_operator().noise) == 0.0


def test_mh_expert_is_pure_and_differs_from_clean():
    env = envs.make("lift_mjx")
    s = jax.jit(env.reset)(jax.random.PRNGKey(1))
    clean = jax.jit(envs.expert("lift_mjx", "clean"))
    mh = jax.jit(envs.expert("lift_mjx", "mh"))
    k = jax.random.PRNGKey(3)
    a_mh = np.asarray(mh(s, k))
    np.testing.assert_array_equal(a_mh, np.asarray(mh(s, k)))
    assert not np.allclose(a_mh, np.asarray(clean(s, k)))
    assert np.all(np.abs(a_mh) <= 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", envs.ENV_NAMES)
def test_mh_demos_mostly_succeed_with_slower_operators(name):
    d = data.collect(name, episodes=32, quality="mh", seed=5, chunk=16, progress=False)
    assert d["episode_success"].mean() >= 0.8, d["episode_success"].mean()
    lengths = np.diff(np.concatenate([[0], d["episode_ends"]]))[d["episode_success"]]
    # sloppy operators take clearly longer than proficient ones
    assert lengths.max() > 2 * np.median(lengths)


# Square MH episodes (key fold_in(PRNGKey(0), i), the pretraining data's seed 0) that went
# non-finite before the fix (91, 200 on the CPU; 134, 237, 282 on the GPU, at dt 0.01 with the
# position-servoed hand) or, during the rebuild, ejected the nut at > 50 rad/s (72, 77, 144,
# 154, 172, 189, 193 with default pad contacts at dt 0.01): docs/envs.md, "Non-finite episodes".
NAN_SEEDS = (91, 134, 200, 237, 282, 72, 77, 144, 154, 172, 189, 193)


@pytest.mark.slow
def test_square_mh_expert_stays_finite_on_the_seeds_that_blew_up():
    import jax.numpy as jnp

    env, run = data._runner("square_mjx", "mh")
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(0), i) for i in NAN_SEEDS])
    obs, act, done, succ = jax.device_get(run(keys))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(act))
    # the nut stays on the table or in the hand: never flung off (z within the scene)
    assert obs[..., 2].min() > 0.75 and obs[..., 2].max() < 1.3
