"""DPPO (--algo=dppo): the denoising MDP's log-probabilities, the PPO update, its start, runs."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import (
    interrupted_and_resumed_rows,
    shared_env,
    shared_policy,
    tiny_config,
    tiny_policy,
    without_wall_time,
)

import train
from configs import train as config_lib
from dlsrl_jax import driver
from dlsrl_jax import io as io_lib
from dlsrl_jax import loop as loop_lib
from dlsrl_jax.algos import denoising_mdp as mdp_lib
from dlsrl_jax.algos import dppo
from dlsrl_jax.algos.hparams import hparams_from_dict, stack_hparams
from dlsrl_jax.generator import normalizer

FT = 3  # fine-tuned steps K' of the 20 DDPM steps of the toy policy
DPPO = config_lib.DppoConfig(ft_steps=FT, rollout_steps=2, epochs=2)


def dppo_config(**overrides):
    base = dict(
        algo="dppo",
        initial_rollout_iterations=0,
        dppo=DPPO,
        batch_size=4,
        actor_lr=1e-3,
        critic_lr=1e-3,
    )
    return tiny_config(**{**base, **overrides})


@pytest.fixture(scope="module")
def mdp():
    return dppo.denoising_mdp(dppo_config(), shared_policy())


def _cosine_posterior_std(t_steps: int) -> np.ndarray:
    """DDPM posterior std of the cosine schedule, written out independently of the module."""
    f = lambda u: math.cos((u + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    abar = np.cumprod([1 - min(1 - f((k + 1) / t_steps) / f(k / t_steps), 0.999) for k in range(t_steps)])
    prev = np.concatenate([[1.0], abar[:-1]])
    var = (1 - abar / prev) * (1 - prev) / (1 - abar)
    var[0] = var[1]
    return np.sqrt(var)


def test_denoising_step_logprob_is_the_gaussian_with_the_clipped_std(mdp):
    b = 5
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    obs_n = jax.random.normal(keys[0], (b, 6))
    chain = jax.random.normal(keys[1], (b, FT + 1, 4, 7))
    net = shared_policy().params["net"]
    ks = jnp.arange(FT - 1, -1, -1, dtype=jnp.int32)

    @jax.jit
    def logp_and_means(obs_n, chain):
        means = [mdp_lib.step_mean(net, mdp, obs_n, chain[:, j], jnp.full((b,), ks[j])) for j in range(FT)]
        return (
            mdp_lib.chain_logprobs(net, mdp, obs_n, chain),
            jnp.stack(means, axis=1),
            mdp_lib.step_std(mdp, jnp.arange(20), 0.1),
        )

    logp, means, stds = (np.asarray(x) for x in logp_and_means(obs_n, chain))
    sigma = _cosine_posterior_std(20)
    assert sigma[0] < 0.1 < sigma[FT - 1]  # the floor binds at the last steps only: both cases tested
    np.testing.assert_allclose(stds[:, 0, 0], np.maximum(sigma, 0.1), rtol=1e-5)
    for j, k in enumerate(range(FT - 1, -1, -1)):
        std = max(sigma[k], 0.1)
        want = (
            -0.5 * ((np.asarray(chain[:, j + 1]) - means[:, j]) / std) ** 2
            - math.log(std)
            - 0.5 * math.log(2 * math.pi)
        )
        np.testing.assert_allclose(logp[:, j], want, rtol=1e-4, atol=1e-4)


def test_frozen_steps_get_no_gradient_and_theta_does(mdp):
    net = shared_policy().params["net"]
    theta = jax.tree.map(lambda x: x + 0.05 * jnp.sign(x), net)  # a fine-tuned copy that moved
    obs_n = jax.random.normal(jax.random.PRNGKey(1), (3, 6))
    key = jax.random.PRNGKey(2)

    @jax.jit
    def run(theta):
        at_base = mdp_lib.sample_chain(net, net, mdp, obs_n, key)[1]
        moved = mdp_lib.sample_chain(net, theta, mdp, obs_n, key)[1]
        grad_phi = jax.grad(lambda phi: jnp.sum(mdp_lib.sample_chain(phi, theta, mdp, obs_n, key)[0]))(net)
        grad_theta = jax.grad(lambda t: jnp.sum(dppo.reduce_logprobs(mdp_lib.chain_logprobs(t, mdp, obs_n, moved))))(
            theta
        )
        return at_base, moved, grad_phi, grad_theta

    at_base, moved, grad_phi, grad_theta = run(theta)
    # the frozen steps (everything before the first fine-tuned step's input) do not see theta ...
    np.testing.assert_array_equal(np.asarray(at_base[:, 0]), np.asarray(moved[:, 0]))
    assert not np.allclose(np.asarray(at_base[:, 1:]), np.asarray(moved[:, 1:]))  # ... the K' steps do
    # no gradient reaches phi through the sampled chain (frozen, behind stop_gradient); the
    # log-probabilities of the K' fine-tuned steps give theta one
    assert all(bool(jnp.all(g == 0)) for g in jax.tree.leaves(grad_phi))
    assert any(bool(jnp.any(g != 0)) for g in jax.tree.leaves(grad_theta))


# ----------------------------------------------------------------------------
# The agent's start and its first update, on a collected round of the toy task
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def first_round():
    """A fresh DPPO agent and the data of one round of chains it sampled (the update not yet run)."""
    cfg = dppo_config()
    policy = shared_policy()
    algo = dppo.make(cfg, shared_env(), policy)
    hp = hparams_from_dict(cfg.float_hparams())
    params, opt, buffer, _ = algo.init(jax.random.PRNGKey(0), hp, policy.params)
    rows = cfg.dppo.rollout_steps * cfg.num_envs
    obs, next_obs = jax.random.uniform(jax.random.PRNGKey(1), (2, rows, 6), minval=-1.0, maxval=1.0)
    ppo, mdp = dppo.ppo_spec(cfg), dppo.denoising_mdp(cfg, policy)
    state = loop_lib.TrainState(
        params=params,
        opt=opt,
        buffer=buffer,
        env_state=None,
        key=None,
        iteration=jnp.int32(0),
        env_steps=jnp.int32(0),
        updates=jnp.int32(0),
        nonfinite_iteration=jnp.int32(-1),
    )

    @jax.jit
    def sample_round(state, key):
        _, chain = dppo.chain_actions(state, policy.params, mdp, obs, key)
        ended = (jnp.arange(rows) % 3 == 0).astype(jnp.float32)
        data = dict(
            obs=obs,
            next_obs=next_obs,
            chain=chain,
            reward=-4.0 + 3.0 * ended,
            discount_steps=jnp.full((rows,), 4.0),
            terminal=ended,
            done=ended,
            actions=jnp.zeros((rows, 4, 7)),
        )
        state = state.replace(buffer=state.buffer.replace(data=data))
        return dppo.round_data(state, hp, policy.params, mdp, ppo, dppo.value_net_for(cfg), cfg.num_envs)

    return cfg, algo, hp, state, sample_round(state, jax.random.PRNGKey(2)), ppo, mdp, obs


def test_finetuned_params_start_as_the_base_policys_and_reproduce_its_ddpm_actions(first_round, mdp):
    _, algo, hp, state, _, _, _, obs = first_round
    policy = shared_policy()
    init_params = state.params
    for a, b in zip(jax.tree.leaves(init_params.actor), jax.tree.leaves(policy.params["net"])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    stats = policy.params["normalizer"]

    @jax.jit
    def both(key):
        agent, _ = dppo.chain_actions(state.replace(params=init_params), policy.params, mdp, obs, key)
        base_x0, _ = mdp_lib.sample_chain(
            policy.params["net"], policy.params["net"], mdp, normalizer.normalize_obs(stats, obs), key
        )
        return agent, jnp.clip(normalizer.unnormalize_actions(stats, base_x0), -1.0, 1.0)

    agent, base = both(jax.random.PRNGKey(7))
    np.testing.assert_array_equal(np.asarray(agent), np.asarray(base))


def test_at_the_first_update_the_ratio_is_one_and_clipping_is_inactive(first_round):
    _, _, _, state, data, ppo, mdp, _ = first_round
    batch = jax.tree.map(lambda x: x[: ppo.minibatch], data)
    loss, aux = jax.jit(lambda a, b: dppo.policy_loss(a, mdp, ppo, b))(state.params.actor, batch)
    assert float(aux["ratio_mean"]) == pytest.approx(1.0, abs=1e-5)
    assert float(aux["approx_kl"]) == pytest.approx(0.0, abs=1e-6) and float(aux["clip_fraction"]) == 0.0
    assert float(loss) == pytest.approx(float(aux["unclipped_loss"]), abs=1e-7)
    assert np.all(np.isfinite(np.asarray(data["advantage"]))) and float(jnp.std(data["advantage"])) > 0


def test_a_minibatch_split_into_chunks_gets_the_same_update(first_round):
    """dppo_microbatch: gradients averaged over equal chunks (advantages normalised over the whole
    minibatch) equal the one-pass gradients, so the params after a minibatch step agree."""
    cfg, _, hp, state, data, ppo, mdp, _ = first_round
    value_net = dppo.value_net_for(cfg)
    batch = jax.tree.map(lambda x: x[: ppo.minibatch], data)
    batch = {**batch, "advantage": batch["advantage"] + jnp.arange(ppo.minibatch, dtype=jnp.float32)}
    carry = (state.params, state.opt, jnp.zeros((), bool), jnp.zeros((), jnp.int32))

    def step(spec):
        return jax.jit(lambda c, b: dppo.minibatch_step(c, b, hp, mdp, spec, value_net, 1000))(carry, batch)

    (whole, _, _, _), (m_whole, _) = step(ppo)
    (split, _, _, _), (m_split, _) = step(dataclasses.replace(ppo, microbatch=ppo.minibatch // 2))
    moved = [float(jnp.max(jnp.abs(a - b))) for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(state.params))]
    assert max(moved) > 1e-4  # the step did move the params, so agreement below is not vacuous
    for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(split)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
    for k in m_whole:
        np.testing.assert_allclose(float(m_whole[k]), float(m_split[k]), rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="dppo_microbatch=3 must divide batch_size=100.*0 or a divisor"):
        config_lib.resolve("lift_mjx", "cpu", algo="dppo", dppo_microbatch=3)
    assert config_lib.resolve("lift_mjx", "gpu", algo="dppo").dppo.microbatch == 1500


def test_clip_grows_from_base_to_clip_and_advantages_are_discounted_over_denoising_steps():
    ppo = dppo.ppo_spec(config_lib.TrainConfig(algo="dppo"))
    clip = dppo.clip_coefficients(ppo, 10)
    assert clip[0] == pytest.approx(0.001) and clip[-1] == pytest.approx(0.01) and np.all(np.diff(clip) > 0)
    discount = dppo.denoising_discounts(ppo, 10)
    assert discount[-1] == 1.0 and discount[0] == pytest.approx(0.99**9)


def test_gae_cuts_at_episode_ends_and_bootstraps_time_limits():
    r = jnp.array([[-1.0], [-1.0], [0.0]])
    ones, zeros = jnp.ones((3, 1)), jnp.zeros((3, 1))
    v, v_next = jnp.array([[1.0], [2.0], [3.0]]), jnp.array([[2.0], [5.0], [4.0]])
    # row 1 ends by time limit (done, not terminal): bootstraps V(o') = 5, no credit from row 2
    adv, ret = dppo.gae(r, 0.5 * ones, zeros, jnp.array([[0.0], [1.0], [0.0]]), v, v_next, 1.0)
    deltas = [-1 + 0.5 * 2 - 1, -1 + 0.5 * 5 - 2, 0 + 0.5 * 4 - 3]
    np.testing.assert_allclose(np.asarray(adv[:, 0]), [deltas[0] + 0.5 * deltas[1], deltas[1], deltas[2]])
    np.testing.assert_allclose(np.asarray(ret), np.asarray(adv + v))
    # a terminal row (success) does not bootstrap
    adv_t, _ = dppo.gae(
        r, 0.5 * ones, jnp.array([[0.0], [1.0], [0.0]]), jnp.array([[0.0], [1.0], [0.0]]), v, v_next, 1.0
    )
    assert float(adv_t[1, 0]) == -1 - 2


# ----------------------------------------------------------------------------
# Runs on the toy task, configs
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dppo")
    return out, driver.run_training(dppo_config(), shared_env(), shared_policy(), out, progress=False)


def test_run_updates_per_round_leaves_the_base_policy_alone_and_resumes_exactly(dppo_run, tmp_path):
    out, first = dppo_run
    rows = first.rows["seed=0"]
    assert first.compile_counts == {"train_interval": 1, "evaluate": 1}
    # 2 iterations per interval = one round: 2 epochs x (4 envs x 2 steps / batch 4) minibatches each
    assert [r["updates"] for r in rows] == [0, 4, 8, 12]
    assert all(r["updated_iterations"] == 1 for r in rows[1:])
    assert all(np.isfinite(r["critic_loss"]) and "approx_kl" in r for r in rows[1:])
    programs = loop_lib.cached_programs(dppo_config(), shared_env(), shared_policy())
    hp = stack_hparams([dppo_config().float_hparams()])
    fresh_states = programs.init(loop_lib.agent_keys([0]), hp)
    best, _ = io_lib.restore(out / "checkpoints" / "best", loop_lib.slice_agent(fresh_states.params, 0))
    fresh = tiny_policy(shared_env().observation_size)
    for a, b in zip(jax.tree.leaves(shared_policy().params), jax.tree.leaves(fresh.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))  # phi as built: never trained
    # theta, the agent's copy, moved in its first round already (the best checkpoint is at least that)
    assert any(
        not np.array_equal(np.asarray(a), np.asarray(b))
        for a, b in zip(jax.tree.leaves(best.actor), jax.tree.leaves(fresh.params["net"]))
    )
    assert interrupted_and_resumed_rows(dppo_config(), tmp_path) == without_wall_time(rows)


def test_dppo_is_for_diffusion_policies_and_checks_its_settings(capsys):
    with pytest.raises(SystemExit) as e:  # train.py: a clear error before anything is loaded or compiled
        train.main(["--env=lift_mjx", "--algo=dppo", "--generator=flow"])
    assert e.value.code == 2 and "use --generator=diffusion" in capsys.readouterr().err
    with pytest.raises(ValueError, match="diffusion policy.*use --generator=diffusion"):
        config_lib.resolve("lift_mjx", "cpu", algo="dppo", generator="flow")
    with pytest.raises(ValueError, match="this base policy is a flow policy"):
        dppo.make(dppo_config(), shared_env(), tiny_policy(6, kind="flow"))
    with pytest.raises(ValueError, match="more than one DPPO round holds"):
        config_lib.resolve("lift_mjx", "cpu", algo="dppo", batch_size=10_000)
    with pytest.raises(ValueError, match="dppo_ft_steps=30.*allowed: 1 .. 20"):
        dppo.make(dppo_config(dppo=dataclasses.replace(DPPO, ft_steps=30)), shared_env(), shared_policy())
    gpu = config_lib.resolve("lift_mjx", "gpu", algo="dppo")
    cpu = config_lib.resolve("lift_mjx", "cpu", algo="dppo")
    assert (gpu.num_envs, gpu.dppo.rollout_steps, gpu.batch_size, gpu.dppo.epochs, gpu.actor_lr) == (
        50,
        300,
        7500,
        10,
        1e-5,
    )
    assert cpu.initial_rollout_iterations == 0 and cpu.num_envs * cpu.dppo.rollout_steps >= cpu.batch_size
    assert gpu.eval_mode == cpu.eval_mode == "mean"


@pytest.mark.slow
def test_learns_on_the_toy_task(tmp_path):
    """Fine-tuning the random toy generator through its last denoising steps lifts success."""
    # PPO needs many rounds; a larger clip than DPPO's 0.01 lets a random generator move in 48 rounds
    cfg = dppo_config(
        steps=49152,
        eval_every=8192,
        eval_episodes=64,
        num_envs=32,
        dppo=config_lib.DppoConfig(ft_steps=10, rollout_steps=8, epochs=10, clip=0.2, clip_base=0.1),
        batch_size=64,
        hidden_width=64,
        hidden_layers=3,
        actor_lr=1e-3,
        critic_lr=1e-3,
        checkpoints=False,
    )
    rows = driver.run_training(cfg, shared_env(), shared_policy(), tmp_path, progress=False).rows["seed=0"]
    base, final = rows[0]["success_rate"], max(r["success_rate"] for r in rows[-2:])
    assert final >= base + 0.2, [r["success_rate"] for r in rows]
