"""Pretraining on tiny synthetic demonstrations: chunking, loss decrease, CLI validation."""

from __future__ import annotations

import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs.pretrain import recipe_for
from dlsrl_jax import pretrain
from dlsrl_jax.generator import init_policy, normalizer
from dlsrl_jax.pretrain import run as pretrain_run

OBS_DIM = 4
SMALL = dict(width=32, num_blocks=2, num_heads=2, mlp_ratio=2, time_embed_dim=16)


def synthetic_demos(num_episodes=6, length=25, seed=0):
    """Episodes whose action is a fixed smooth function of the observation."""
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(OBS_DIM, 7))
    obs, ends = [], []
    for _ in range(num_episodes):
        start = rng.uniform(-1, 1, size=OBS_DIM)
        drift = rng.normal(scale=0.05, size=OBS_DIM)
        obs.append(start + drift * np.arange(length)[:, None])
        ends.append(length * (len(ends) + 1))
    obs = np.concatenate(obs).astype(np.float32)
    actions = (0.8 * np.tanh(obs @ w)).astype(np.float32)
    return obs, actions, np.asarray(ends, np.int64)


def test_build_chunks_respects_episode_boundaries():
    obs = np.arange(7, dtype=np.float32)[:, None]
    actions = np.arange(7, dtype=np.float32)[:, None].repeat(7, axis=1)
    ends = np.array([3, 7])
    o, chunks = pretrain.build_chunks(obs, actions, ends, horizon=4)
    assert o.shape == (7, 1) and chunks.shape == (7, 4, 7)
    np.testing.assert_array_equal(chunks[0, :, 0], [0, 1, 2, 2])  # padded with the last action
    np.testing.assert_array_equal(chunks[2, :, 0], [2, 2, 2, 2])
    np.testing.assert_array_equal(chunks[3, :, 0], [3, 4, 5, 6])  # second episode starts fresh
    np.testing.assert_array_equal(chunks[5, :, 0], [5, 6, 6, 6])
    o, chunks = pretrain.build_chunks(obs, actions, ends, 4, episode_mask=np.array([False, True]))
    np.testing.assert_array_equal(o[:, 0], [3, 4, 5, 6])
    with pytest.raises(ValueError):
        pretrain.build_chunks(obs, actions, np.array([3, 6]), 4)  # ends do not cover T


def test_finite_episodes_flags_blown_up_episodes():
    obs, actions, ends = synthetic_demos(num_episodes=3, length=5)
    obs[7, 2] = np.nan  # inside episode 1
    actions[14, 0] = np.inf  # last step of episode 2
    mask = pretrain.finite_episodes({"observations": obs, "actions": actions, "episode_ends": ends})
    np.testing.assert_array_equal(mask, [True, False, False])


@pytest.mark.parametrize("kind", ["diffusion", "flow"])
def test_tiny_pretraining_lowers_loss_and_fits_actions(kind):
    obs, actions, ends = synthetic_demos()
    obs_c, chunks = pretrain.build_chunks(obs, actions, ends, horizon=4)
    recipe = recipe_for("lift_mjx", steps=300, batch_size=64, warmup_steps=20, lr=1e-3)
    policy = init_policy(jax.random.PRNGKey(0), OBS_DIM, kind=kind, **SMALL)
    trained, losses = pretrain.train_policy(
        policy, obs_c, chunks, recipe, jax.random.PRNGKey(1), steps_per_call=100, progress=False
    )
    assert losses.shape == (300,) and np.all(np.isfinite(losses))
    assert losses[-50:].mean() < 0.6 * losses[:20].mean(), (losses[:20].mean(), losses[-50:].mean())
    # The same loss on a fixed batch and key: EMA weights beat the initial ones.
    stats = trained.params["normalizer"]
    obs_n = normalizer.normalize_obs(stats, jnp.asarray(obs_c))
    chunks_n = normalizer.normalize_actions(stats, jnp.asarray(chunks))
    key = jax.random.PRNGKey(7)
    before = float(policy.loss(policy.params["net"], obs_n, chunks_n, key))
    after = float(trained.loss(trained.params["net"], obs_n, chunks_n, key))
    assert after < 0.6 * before, (before, after)
    # Samples from z ~ N(0, I) land closer to the demonstrated chunks than the untrained policy's.
    z = jax.random.normal(jax.random.PRNGKey(8), chunks.shape)
    untrained = dataclasses.replace(policy, params={"net": policy.params["net"], "normalizer": stats})
    err_before = float(jnp.mean(jnp.abs(untrained.sample(untrained.params, obs_c, z) - chunks)))
    err_after = float(jnp.mean(jnp.abs(trained.sample(trained.params, obs_c, z) - chunks)))
    assert err_after < 0.7 * err_before, (err_before, err_after)


def test_cli_rejects_out_of_range_values(capsys):
    with pytest.raises(SystemExit):
        pretrain.parse_args(["--env=lift_mjx", "--steps=0"])
    assert "outside the allowed range" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        pretrain.parse_args(["--env=pusht"])
    with pytest.raises(SystemExit):
        pretrain.parse_args(["--num-train-steps=50"])
    with pytest.raises(ValueError):
        recipe_for("lift_mjx", not_a_field=1)


def test_probe_stops_training_and_band_ranking():
    obs, actions, ends = synthetic_demos(num_episodes=2, length=10)
    obs_c, chunks = pretrain.build_chunks(obs, actions, ends, horizon=4)
    recipe = recipe_for("lift_mjx", steps=200, batch_size=8, warmup_steps=5)
    policy = init_policy(jax.random.PRNGKey(0), OBS_DIM, kind="flow", **SMALL)
    calls = []

    def on_probe(p, steps_done):
        calls.append(steps_done)
        return steps_done >= 100  # "inside the band" at the second probe

    _, losses = pretrain.train_policy(
        policy,
        obs_c,
        chunks,
        recipe,
        jax.random.PRNGKey(1),
        steps_per_call=50,
        on_probe=on_probe,
        probe_steps=[50, 100, 150],
        progress=False,
    )
    assert calls == [50, 100] and losses.shape == (100,)
    schedule = pretrain.probe_schedule(recipe_for("lift_mjx", steps=9000, probe_every=2000, probe_first=250))
    assert schedule == [250, 500, 1000, 2000, 4000, 6000, 8000]
    assert pretrain.probe_schedule(recipe_for("lift_mjx", probe_every=0)) == []
    band = (0.15, 0.40)
    ranked = sorted([0.05, 0.30, 0.45, 0.20, 0.90], key=lambda s: pretrain.band_distance(s, band))
    assert ranked[:2] == [0.30, 0.20] and ranked[-1] == 0.90


def test_evaluator_peaks_are_taken_over_each_episodes_own_steps_only():
    """`peaks` is maxed over the steps up to and including the one that ends the episode: an
    episode's peak of the env's step counter is its length, not the steps the batch ran past it."""
    from test_loop_toyenv import shared_env, shared_policy

    env, policy = shared_env(), shared_policy()
    evaluate = pretrain.make_evaluator(
        policy, env, batch_size=8, peaks=lambda s: s.info["steps"][:, None].astype(jnp.float32)
    )
    success, length, peak = evaluate(policy.params, jax.random.PRNGKey(3))
    assert peak.shape == (8, 1)
    np.testing.assert_array_equal(peak[:, 0], length)
    assert 0 < int(length.min()) and int(length.max()) <= env.max_episode_steps
    no_peaks = pretrain.make_evaluator(policy, env, batch_size=8)(policy.params, jax.random.PRNGKey(3))
    assert no_peaks[2].shape == (8, 0)
    np.testing.assert_array_equal(no_peaks[0], success)


def test_evaluator_noise_replaces_the_gaussian_and_is_scaled():
    """`noise` draws z instead of N(0, I): zero noise is the noise_scale = 0 evaluation, bit for bit,
    and the benchmark's tanh:M noise is M tanh(eps / M) of the same draws."""
    from test_loop_toyenv import shared_env, shared_policy

    sys.path.insert(0, "benchmarks/analyses")
    import noise_sensitivity as ns

    env, policy = shared_env(), shared_policy()
    key = jax.random.PRNGKey(3)
    zero = pretrain.make_evaluator(policy, env, batch_size=8, noise=lambda k, shape: jnp.zeros(shape))
    gaussian = pretrain.make_evaluator(policy, env, batch_size=8)
    for a, b in zip(zero(policy.params, key), gaussian(policy.params, key, 0.0)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    eps = jax.random.normal(key, (4, 7))
    np.testing.assert_allclose(
        np.asarray(ns.noise_sampler("tanh", 2.5)(key, (4, 7))), np.asarray(2.5 * jnp.tanh(eps / 2.5)), rtol=1e-6
    )
    u = ns.noise_sampler("uniform", 1.0)(key, (1000,))
    assert float(jnp.max(jnp.abs(u))) <= 1.0 and float(jnp.std(u)) > 0.5
    assert ns.noise_sampler("normal", None) is None
    assert ns.parse_noise("tanh:2.5") == ("tanh", 2.5)
    for bad in ("tanh", "uniform:0", "laplace:1", "normal:2"):
        with pytest.raises(ValueError, match="normal, tanh:M or uniform:M"):
            ns.parse_noise(bad)


def test_pretraining_stopped_and_resumed_from_its_saved_state_matches_an_uninterrupted_run(tmp_path):
    obs, actions, ends = synthetic_demos(num_episodes=2, length=10)
    obs_c, chunks = pretrain.build_chunks(obs, actions, ends, horizon=4)
    recipe = recipe_for("lift_mjx", steps=60, batch_size=8, warmup_steps=5)
    policy = init_policy(jax.random.PRNGKey(0), OBS_DIM, kind="diffusion", **SMALL)
    key = jax.random.PRNGKey(1)
    whole, whole_losses = pretrain.train_policy(policy, obs_c, chunks, recipe, key, steps_per_call=20, progress=False)
    path, identity = tmp_path / "latest", {"recipe": recipe.to_dict()}

    def save_and_stop(p, steps_done, state, losses):
        run = pretrain_run.RunRecord((0.1, 0.3))
        run.add({"success_rate": 0.2, "steps": steps_done}, p)
        pretrain_run.save_resume(path, identity, state, losses, run, recipe.steps, policy.params)
        raise KeyboardInterrupt  # the process is stopped here

    with pytest.raises(KeyboardInterrupt):
        pretrain.train_policy(
            policy,
            obs_c,
            chunks,
            recipe,
            key,
            steps_per_call=20,
            on_checkpoint=save_and_stop,
            save_every=40,
            progress=False,
        )
    like = pretrain.make_train_fns(policy, recipe, 20)[0](key)
    run = pretrain_run.RunRecord((0.1, 0.3))
    state, losses = pretrain_run.load_resume(path, identity, like, policy, recipe.steps, run)
    assert int(state.step) == 40 and losses.shape == (40,)
    assert run.probes == [{"success_rate": 0.2, "steps": 40}] and run.best[0]["steps"] == 40
    resumed, resumed_losses = pretrain.train_policy(
        policy, obs_c, chunks, recipe, key, steps_per_call=20, progress=False, start=(state, losses)
    )
    np.testing.assert_array_equal(resumed_losses, whole_losses)
    jax.tree.map(np.testing.assert_array_equal, resumed.params, whole.params)
    with pytest.raises(ValueError, match="other settings"):
        pretrain_run.load_resume(
            path,
            {"recipe": recipe_for("lift_mjx", steps=61).to_dict()},
            like,
            policy,
            recipe.steps,
            pretrain_run.RunRecord((0.1, 0.3)),
        )
    with pytest.raises(ValueError, match="--steps-per-call"):
        pretrain.train_policy(
            policy, obs_c, chunks, recipe, key, steps_per_call=30, progress=False, start=(state, losses)
        )
