"""The injection ramp (--inj-ramp-updates): lambda_t rises from 0 to lambda_inj after the actor's delay."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import shared_env, shared_policy, tiny_config

from configs import train as config_lib
from configs.train import TrainConfig
from dlsrl_jax import driver
from dlsrl_jax import loop as loop_lib
from dlsrl_jax.algos.dlsrl import family as dlsrl_family
from dlsrl_jax.algos.dlsrl.injection import ramped_scale
from dlsrl_jax.algos.hparams import hparams_from_dict


def _hp(**kw):
    return hparams_from_dict({**TrainConfig().float_hparams(), **kw})


def test_injection_ramp_rises_from_zero_after_the_actor_delay():
    """inj_ramp_updates R: lambda_t = lambda_inj * clip((n - delay) / R, 0, 1); R = 0 is Eq. 8's constant."""
    hp = _hp(lambda_inj=0.04, inj_ramp_updates=100.0)
    scale = lambda n: float(ramped_scale(hp, jnp.int32(n), 1000))  # noqa: E731
    assert scale(0) == 0.0 and scale(1000) == 0.0  # nothing is injected before the actor moves
    assert scale(1050) == pytest.approx(0.02) and scale(1100) == pytest.approx(0.04)
    assert scale(10**6) == pytest.approx(0.04)
    flat = _hp(lambda_inj=0.04)
    assert float(ramped_scale(flat, jnp.int32(0), 1000)) == pytest.approx(0.04)
    # the ramped scale is its own value: lambda_inj keeps the configured one
    assert float(ramped_scale(hp, jnp.int32(1050), 1000)) == pytest.approx(0.02)
    assert float(hp.lambda_inj) == pytest.approx(0.04)


def test_injection_ramp_is_validated_and_old_runs_keep_their_identity():
    assert "inj_ramp_updates" not in driver.config_identity(TrainConfig())
    assert driver.config_identity(TrainConfig(inj_ramp_updates=5e3))["inj_ramp_updates"] == 5e3
    with pytest.raises(ValueError, match="inj_ramp_updates"):
        config_lib.resolve("lift_mjx", "cpu", inj_ramp_updates=-1.0)


def test_the_agent_acts_at_the_ramped_scale():
    """Before the actor's first update a ramped agent acts as with lambda_inj = 0; after the ramp, as
    with the constant lambda_inj (collection and evaluation read the same scale)."""
    env, policy = shared_env(), shared_policy()
    cfg = tiny_config(
        lambda_inj=0.5, inj_ramp_updates=100.0, actor_delay_updates=10, mapper_bound="none", adapter="plain"
    )  # the ramp over updates is the plain adapter's
    algo = dlsrl_family.make(cfg, env, policy)
    hp = hparams_from_dict(cfg.float_hparams())
    params, opt, buffer, algo_state = algo.init(jax.random.PRNGKey(0), hp, policy.params)
    # a mapper far from its small init, so that the injection moves the actions
    params = params.replace(mapper=jax.tree.map(lambda w: w * 300.0, params.mapper))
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
    obs, keys = env_state.obs, jax.random.split(jax.random.PRNGKey(3), cfg.num_envs)

    @jax.jit
    def both(updates, h):
        s = state.replace(updates=updates)
        collect, _ = algo.act(s, h, policy.params, obs, (keys[0], keys[1]), jnp.asarray(False))
        return collect, algo.eval_act(s, h, policy.params, obs, keys, jnp.asarray(False))

    no_injection = hp.replace(lambda_inj=jnp.float32(0.0))
    constant = hp.replace(inj_ramp_updates=jnp.float32(0.0))
    for got, want in zip(both(i32(10), hp), both(i32(10), no_injection)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), atol=1e-6)
    for got, want in zip(both(i32(500), hp), both(i32(500), constant)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), atol=1e-6)
    assert not np.allclose(np.asarray(both(i32(500), hp)[1]), np.asarray(both(i32(10), hp)[1]), atol=1e-4)
