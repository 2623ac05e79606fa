"""The scripted experts solve the tasks (few seeded episodes here; the
500-episode figures come from `python -m dlsrl_jax.data`, see docs/envs.md)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import experts


def _rollout_fn(env, policy):
  """Jitted vmapped full-horizon episodes; returns (success per step, obs, actions)."""

  def episode(key):
    k_reset, k_pol = jax.random.split(key)
    s = env.reset(k_reset)

    def body(s, k):
      a = policy(s, k)
      s2 = env.step(s, a)
      return s2, (s2.metrics["success"], s2.obs, a)

    _, out = jax.lax.scan(body, s, jax.random.split(k_pol, env.max_episode_steps))
    return out

  return jax.jit(jax.vmap(episode))


@pytest.fixture(scope="module", params=envs.ENV_NAMES)
def clean_rollouts(request):
  name = request.param
  env = envs.make(name)
  run = _rollout_fn(env, envs.expert(name, "clean"))
  keys = jax.random.split(jax.random.PRNGKey(2024), 3)
  return name, env, run, keys, jax.device_get(run(keys))


def test_clean_expert_succeeds(clean_rollouts):
  name, env, run, keys, (success, obs, actions) = clean_rollouts
  assert np.all(success.max(axis=1) == 1.0), f"{name}: {success.max(axis=1)}"
  assert np.all(np.isfinite(obs))
  # actions are valid env actions
  assert actions.shape[-1] == 7 and np.all(np.abs(actions) <= 1.0)


def test_expert_rollouts_are_deterministic(clean_rollouts):
  name, env, run, keys, (success, obs, actions) = clean_rollouts
  success2, obs2, actions2 = jax.device_get(run(keys))
  np.testing.assert_array_equal(obs, obs2)
  np.testing.assert_array_equal(actions, actions2)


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
  frac = counts / counts.sum()
  np.testing.assert_allclose(frac, experts.MH_TIER_PROBS, atol=0.06)
  assert np.asarray(ops.speed).min() < 0.6 < np.asarray(ops.speed).max()
  assert np.all(np.asarray(experts.clean_operator().noise) == 0)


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
def test_mh_expert_mostly_succeeds_but_not_always_fast(name):
  env = envs.make(name)
  run = _rollout_fn(env, envs.expert(name, "mh"))
  success, _, _ = jax.device_get(run(jax.random.split(jax.random.PRNGKey(5), 32)))
  rate = success.max(axis=1).mean()
  assert rate >= 0.6, rate
  first = np.argmax(success, axis=1)[success.max(axis=1) > 0]
  # sloppy operators take clearly longer than proficient ones
  assert first.max() > 2 * np.median(first)
