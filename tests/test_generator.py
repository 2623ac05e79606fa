"""Behaviour of the frozen generator: injection (Eq. 8), samplers, freezing, checkpoints."""

from __future__ import annotations

import dataclasses
import pathlib

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dlsrl_jax.generator import CheckpointError, flow, init_policy, load, load_policy, normalizer, save_policy
from dlsrl_jax.generator.transformer import NUM_CONTEXT_TOKENS, transformer_hidden_states

OBS_DIM, BATCH = 5, 3
SMALL = dict(width=32, num_blocks=3, num_heads=2, mlp_ratio=2, time_embed_dim=16)


def _with_random_head(policy, key):
    """Untrained nets have a zero output head; give it weights so outputs depend on inputs."""
    net = dict(policy.params["net"])
    net["head"] = {"kernel": 0.5 * jax.random.normal(key, net["head"]["kernel"].shape), "bias": net["head"]["bias"]}
    stats = normalizer.fit_normalizer(
        np.random.default_rng(0).normal(size=(50, OBS_DIM)) * 3.0 + 1.0,
        np.random.default_rng(1).uniform(-0.7, 0.5, size=(50, 7)),
    )
    stats = {k: jnp.asarray(v) for k, v in stats.items()}
    return dataclasses.replace(policy, params={"net": net, "normalizer": stats})


@pytest.fixture(scope="module", params=["diffusion", "flow"])
def policy(request):
    p = init_policy(jax.random.PRNGKey(0), OBS_DIM, kind=request.param, **SMALL)
    return _with_random_head(p, jax.random.PRNGKey(1))


@pytest.fixture(scope="module")
def inputs():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(2), 3)
    obs = 2.0 * jax.random.normal(k1, (BATCH, OBS_DIM))
    z = jax.random.normal(k2, (BATCH, 4, 7))
    delta = 0.3 * jax.random.normal(k3, (BATCH, 4, SMALL["width"]))
    return obs, z, delta


@pytest.fixture(scope="module")
def sample_fn(policy):
    return jax.jit(policy.sample)


def test_shapes_and_range(policy, sample_fn, inputs):
    obs, z, delta = inputs
    actions = sample_fn(policy.params, obs, z, delta)
    chex.assert_shape(actions, (BATCH, 4, 7))
    assert policy.horizon == 4 and policy.action_dim == 7 and policy.num_action_tokens == 4
    assert policy.width == SMALL["width"] and policy.num_blocks == SMALL["num_blocks"]
    assert bool(jnp.all(jnp.abs(actions) <= 1.0))
    assert bool(jnp.all(jnp.isfinite(actions)))
    with pytest.raises(AssertionError):
        policy.sample(policy.params, obs, z, delta[:, :3])  # wrong N_a
    with pytest.raises(AssertionError):
        policy.sample(policy.params, obs[:, :4], z)  # wrong obs_dim


def test_zero_delta_is_bitwise_plain(policy, sample_fn, inputs):
    obs, z, _ = inputs
    plain = sample_fn(policy.params, obs, z)
    zero = sample_fn(policy.params, obs, z, jnp.zeros((BATCH, 4, SMALL["width"])))
    assert jnp.array_equal(plain, zero)
    # Un-jitted path too.
    assert jnp.array_equal(
        policy.sample(policy.params, obs, z),
        policy.sample(policy.params, obs, z, jnp.zeros_like(jnp.zeros((BATCH, 4, SMALL["width"])))),
    )


def test_injection_changes_actions_and_mask_zero_disables(policy, sample_fn, inputs):
    obs, z, delta = inputs
    plain = sample_fn(policy.params, obs, z)
    injected = sample_fn(policy.params, obs, z, delta)
    assert float(jnp.max(jnp.abs(injected - plain))) > 1e-4
    off = sample_fn(policy.params, obs, z, delta, jnp.zeros((SMALL["num_blocks"],), bool))
    assert jnp.array_equal(off, plain)


def _hidden(policy, obs, x, t, delta=None, mask=None):
    return transformer_hidden_states(policy.params["net"], policy.config.net, obs, x, t, delta, mask, return_all=True)


def test_injection_touches_action_tokens_only(policy, inputs):
    obs, z, delta = inputs
    t = jnp.full((BATCH,), 3.0)
    _, plain = _hidden(policy, obs, z, t)
    _, injected = _hidden(policy, obs, z, t, delta)
    ctx = slice(0, NUM_CONTEXT_TOKENS)
    act = slice(NUM_CONTEXT_TOKENS, None)
    # Context tokens: identical at every block, bit for bit.
    assert jnp.array_equal(plain[:, :, ctx], injected[:, :, ctx])
    # Action tokens: changed at every block.
    diff = jnp.max(jnp.abs(plain[:, :, act] - injected[:, :, act]), axis=(1, 2, 3))
    assert bool(jnp.all(diff > 1e-3))
    # After the first block the change is exactly delta (block 0 saw identical inputs).
    np.testing.assert_allclose(injected[0, :, act] - plain[0, :, act], delta, atol=1e-5)


def test_mask_selects_blocks(policy, inputs):
    obs, z, delta = inputs
    t = jnp.full((BATCH,), 1.0)
    act = slice(NUM_CONTEXT_TOKENS, None)
    _, plain = _hidden(policy, obs, z, t)
    _, middle = _hidden(policy, obs, z, t, delta, jnp.array([False, True, False]))
    # Block 0 not selected: identical output.
    assert jnp.array_equal(middle[0], plain[0])
    # Block 1 selected, inputs identical to plain: output differs by exactly delta.
    np.testing.assert_allclose(middle[1, :, act] - plain[1, :, act], delta, atol=1e-5)
    # Block 2 not selected, but its input was modulated: it differs, not by delta.
    assert float(jnp.max(jnp.abs(middle[2] - plain[2]))) > 1e-4
    # A float mask scales delta.
    _, half = _hidden(policy, obs, z, t, delta, jnp.array([0.5, 0.0, 0.0]))
    np.testing.assert_allclose(half[0, :, act] - plain[0, :, act], 0.5 * delta, atol=1e-5)


def test_sampling_deterministic_and_vmappable(policy, sample_fn, inputs):
    obs, z, delta = inputs
    a1 = sample_fn(policy.params, obs, z, delta)
    a2 = sample_fn(policy.params, obs, z, delta)
    assert jnp.array_equal(a1, a2)
    other = sample_fn(policy.params, obs, z + 1.0, delta)
    assert float(jnp.max(jnp.abs(other - a1))) > 1e-4
    # vmap over an extra leading axis (e.g. seeds) agrees with the batched call.
    per_row = jax.vmap(lambda o, zz, d: policy.sample(policy.params, o[None], zz[None], d[None])[0])(obs, z, delta)
    np.testing.assert_allclose(per_row, a1, atol=1e-5)


def test_grad_reaches_delta_not_params(policy, inputs):
    obs, z, delta = inputs

    def objective(params, d):
        return jnp.sum(jnp.sin(3.0 * policy.sample(params, obs, z, d)))

    g_params, g_delta = jax.jit(jax.grad(objective, argnums=(0, 1)))(policy.params, delta)
    assert all(bool(jnp.all(g == 0)) for g in jax.tree_util.tree_leaves(g_params))
    assert bool(jnp.all(jnp.isfinite(g_delta))) and float(jnp.max(jnp.abs(g_delta))) > 0


def test_flow_euler_converges():
    p = init_policy(jax.random.PRNGKey(3), OBS_DIM, kind="flow", **SMALL)
    p = _with_random_head(p, jax.random.PRNGKey(4))
    obs = jax.random.normal(jax.random.PRNGKey(5), (BATCH, OBS_DIM))
    z = jax.random.normal(jax.random.PRNGKey(6), (BATCH, 4, 7))
    obs_n = normalizer.normalize_obs(p.params["normalizer"], obs)

    def integrate(k):
        return flow.euler_integrate(p.params["net"], p.config.net, k, obs_n, z)

    reference = integrate(512)
    errors = [float(jnp.max(jnp.abs(integrate(k) - reference))) for k in (2, 8, 32, 128)]
    assert errors[0] > 1e-3  # the field is not trivial
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.1 * errors[0], errors


def test_ddim_single_step_is_clipped_x0(inputs):
    """K = 1 returns the model's clipped x_0 prediction from z (eta = 0, no noise added)."""
    p = init_policy(jax.random.PRNGKey(7), OBS_DIM, kind="diffusion", num_sample_steps=1, **SMALL)
    p = _with_random_head(p, jax.random.PRNGKey(8))
    obs, z, _ = inputs
    x0 = p.sample_normalized(p.params, obs, z)
    assert bool(jnp.all(jnp.abs(x0) <= 1.0)) and float(jnp.max(jnp.abs(x0))) == 1.0


def test_checkpoint_round_trip(policy, sample_fn, inputs, tmp_path):
    obs, z, delta = inputs
    # Checkpoints store the net in bfloat16: a bf16-representable policy round-trips exactly.
    net = jax.tree_util.tree_map(lambda x: x.astype(jnp.bfloat16).astype(jnp.float32), policy.params["net"])
    rounded = dataclasses.replace(
        policy,
        params={"net": net, "normalizer": policy.params["normalizer"]},
        metadata={"eval": {"success_rate": 0.5}, "note": "test"},
    )
    path = save_policy(rounded, tmp_path / f"lift_mjx_{policy.kind}")
    restored = load_policy(path)
    assert restored.config == rounded.config
    assert restored.metadata == {"eval": {"success_rate": 0.5}, "note": "test"}
    chex.assert_trees_all_equal(restored.params, rounded.params)
    assert jnp.array_equal(
        sample_fn(rounded.params, obs, z, delta), jax.jit(restored.sample)(restored.params, obs, z, delta)
    )
    # Through load(env, kind, root) as well.
    via_load = load("lift_mjx", policy.kind, root=tmp_path)
    chex.assert_trees_all_equal(via_load.params, rounded.params)


def test_missing_and_corrupted_checkpoint_errors(policy, tmp_path):
    with pytest.raises(CheckpointError) as err:
        load("can_mjx", policy.kind, root=tmp_path)
    message = str(err.value)
    assert str(tmp_path / f"can_mjx_{policy.kind}") in message
    assert f"python -m dlsrl_jax.pretrain --env=can_mjx --generator={policy.kind}" in message
    path = save_policy(policy, tmp_path / f"square_mjx_{policy.kind}")
    for f in pathlib.Path(path, "params").rglob("*"):
        if f.is_file():
            f.write_bytes(b"garbage")
    with pytest.raises(CheckpointError) as err:
        load("square_mjx", policy.kind, root=tmp_path)
    assert str(path) in str(err.value) and "--env=square_mjx" in str(err.value)
    with pytest.raises(ValueError):
        load("pusht", policy.kind, root=tmp_path)


def test_normalizer_round_trip_and_range():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.4, 0.9, size=(100, 7))
    actions[:, 3] = 0.25  # a constant dimension stays constant
    stats = normalizer.fit_normalizer(rng.normal(size=(100, OBS_DIM)), actions)
    stats = {k: jnp.asarray(v) for k, v in stats.items()}
    normed = normalizer.normalize_actions(stats, jnp.asarray(actions, jnp.float32))
    assert float(jnp.min(normed)) >= -1.0 - 1e-6 and float(jnp.max(normed)) <= 1.0 + 1e-6
    back = normalizer.unnormalize_actions(stats, normed)
    np.testing.assert_allclose(back, actions, atol=1e-6)
    np.testing.assert_allclose(normalizer.unnormalize_actions(stats, jnp.ones(7))[3], 0.25, atol=2e-3)
