"""The settings that follow the authors' code: DLSRL's published adapter and DSRL-NA's details."""

from __future__ import annotations

import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import tiny_policy

from configs import presets as presets_lib
from configs import train as config_lib
from configs.train import TrainConfig
from dlsrl_jax import driver, obs_range
from dlsrl_jax import replay as replay_lib
from dlsrl_jax.algos.dlsrl import family as dlsrl_family
from dlsrl_jax.algos.dlsrl import injection as adapter_lib
from dlsrl_jax.algos.dlsrl.injection import generate_actions, injection_delta, latent_adapter_input
from dlsrl_jax.algos.dlsrl.latents import Latents, actor_latents, prior_latents
from dlsrl_jax.algos.dlsrl.networks import (
    AdapterSpec,
    init_agent,
    latent_adapter_dim,
    q_act_values,
    q_lat_values,
    spec_from_config,
)
from dlsrl_jax.algos.dlsrl.update import (
    distill_step,
    distillation_latents,
    distillation_loss_from,
    distillation_steps,
    td_target_from,
)
from dlsrl_jax.algos.hparams import hparams_from_dict

B = 6
OBS = 6
SPEC = AdapterSpec(warmup=100, ramp=400)


@pytest.fixture(scope="module")
def policy():
    return tiny_policy(OBS)


def _spec(policy, algo="dlsrl", **overrides):
    cfg = TrainConfig(algo=algo, hidden_width=16, hidden_layers=1, mapper_width=8, u_dim=3, batch_size=B, **overrides)
    return spec_from_config(cfg, policy)


def _hp(**kw):
    return hparams_from_dict({**TrainConfig().float_hparams(), **kw})


def test_schedule_is_off_during_warmup_then_ramps_linearly():
    values = adapter_lib.schedule(SPEC, jnp.asarray([0, 99, 100, 300, 500, 10_000]))
    np.testing.assert_allclose(np.asarray(values), [0.0, 0.0, 0.0, 0.5, 1.0, 1.0])
    no_ramp = AdapterSpec(warmup=10, ramp=0)
    np.testing.assert_array_equal(np.asarray(adapter_lib.schedule(no_ramp, jnp.asarray([9, 10]))), [0.0, 1.0])


def test_schedule_counts_online_transitions_from_the_first_update_or_every_one_from_the_start():
    iterations = jnp.asarray([0, 2, 3, 4, 10])  # 3 initial-rollout iterations of 4 envs
    first_update = AdapterSpec(schedule_origin="first_update")
    start = AdapterSpec(schedule_origin="start")
    assert AdapterSpec().schedule_origin == "first_update"
    got = adapter_lib.schedule_transitions(first_update, iterations, 4, 3)
    np.testing.assert_array_equal(np.asarray(got), [0, 0, 0, 4, 28])
    np.testing.assert_array_equal(
        np.asarray(adapter_lib.schedule_transitions(start, iterations, 4, 3)), [0, 8, 12, 16, 40]
    )
    with pytest.raises(
        ValueError, match="schedule_origin='bogus' is not allowed; allowed: \\['first_update', 'start'\\]"
    ):
        AdapterSpec(schedule_origin="bogus")


def _schedule(env, preset="cpu", **overrides):
    cfg = config_lib.resolve(env, preset, **overrides)
    return cfg.adapter_warmup, cfg.adapter_ramp


def test_warmup_and_ramp_scale_by_the_presets_online_budget():
    """first_update (the default): the preset's online chunk transitions over DLSRL's 400,000
    (cpu: 80,000 / 4 - 240 x 4 = 19,040), whatever the run's own --steps."""
    assert config_lib.resolve("lift_mjx", "cpu").adapter_schedule_origin == "first_update"
    assert _schedule("lift_mjx") == (476, 3570)
    assert _schedule("can_mjx") == (238, 1190)
    assert _schedule("can_mjx", "gpu") == (5000, 25000)
    assert _schedule("can_mjx", "gpu", steps=900_000) == (5000, 25000)  # the experiments' gpu scale
    assert _schedule("lift_mjx", steps=200_000, num_envs=16) == (476, 3570)
    # a value the user sets is kept; the other one still scales
    assert _schedule("lift_mjx", adapter_warmup=7) == (7, 3570)
    assert _schedule("can_mjx", "gpu", adapter_ramp=11) == (5000, 11)


def test_start_scales_by_the_runs_initial_rollouts_as_before():
    """The earlier reading: this run's initial-rollout transitions over DLSRL's 1,501 x 50."""
    ratio = 240 * 4 / (1501 * 50)
    assert _schedule("lift_mjx", adapter_schedule_origin="start") == (128, 959)
    assert (128, 959) == (round(10_000 * ratio), round(75_000 * ratio))
    assert _schedule("can_mjx", adapter_schedule_origin="start") == (64, 320)
    assert _schedule("can_mjx", "gpu", adapter_schedule_origin="start") == (5000, 25000)
    assert _schedule("lift_mjx", adapter_schedule_origin="start", adapter_warmup=7) == (7, 959)
    assert config_lib.LEGACY_VALUES["adapter_schedule_origin"] == "start"


def test_gate_formula_and_the_published_values():
    gate = adapter_lib.gate(AdapterSpec(), jnp.asarray([[-1.0], [0.0], [1.0]]))
    np.testing.assert_allclose(np.asarray(gate)[:, 0], 0.2 / (1 + np.exp(-np.asarray([-7.5, -2.5, 2.5]))), rtol=1e-6)
    assert 0.0150 < float(gate[1, 0]) < 0.0153  # a gate code of 0: 0.015
    assert float(gate[0, 0]) < 1.2e-4  # the initial rollouts' -1: about 1e-4


def test_delta_is_bounded_by_injection_scale_times_gate_max(policy):
    spec = _spec(policy, adapter_warmup=0)
    key = jax.random.PRNGKey(0)
    f = 50.0 * jax.random.normal(key, (B, spec.f_size))
    g = jnp.linspace(-1.0, 1.0, B)[:, None]
    delta = injection_delta(spec, f, 0.09, g)
    assert delta.shape == (B, spec.num_action_tokens, spec.token_width)
    assert float(jnp.max(jnp.abs(delta))) <= 0.09 * spec.adapter.gate_max + 1e-7
    assert float(jnp.max(jnp.abs(delta))) > 0.5 * 0.09 * spec.adapter.gate_max  # it can get near the bound


def _actions(spec, policy, params, hp, obs, key, transitions, warm=False):
    """The training act() of the DLSRL family at a given number of collected chunk transitions (no
    initial rollouts in the count: `warm` says whether this chunk is one)."""
    cfg = TrainConfig(
        algo=spec.algo,
        initial_rollout_iterations=0,
        hidden_width=16,
        hidden_layers=1,
        mapper_width=8,
        u_dim=3,
        batch_size=B,
        num_envs=B,
        adapter_warmup=spec.adapter.warmup,
        adapter_ramp=spec.adapter.ramp,
    )
    algo = dlsrl_family.make(cfg, None, policy)

    class State:  # the fields act() reads
        pass

    state = State()
    state.params, state.iteration, state.updates = params, jnp.asarray(transitions // B), jnp.asarray(0)
    actions, _ = algo.act(state, hp, policy.params, obs, jax.random.split(key), jnp.asarray(warm))
    return actions


def test_warmup_and_initial_rollouts_act_as_the_frozen_policy_bit_for_bit(policy):
    spec = _spec(policy, adapter_warmup=600, adapter_ramp=100)
    hp = _hp()
    params, _ = init_agent(spec, jax.random.PRNGKey(1), hp)
    params = params.replace(mapper=jax.tree.map(lambda x: 300.0 * x, params.mapper))  # a large f
    obs = jax.random.normal(jax.random.PRNGKey(2), (B, OBS))
    lat = actor_latents(spec, params.actor, hp, obs, jax.random.PRNGKey(3))
    frozen = policy.sample(policy.params, obs, lat.z)
    # in the schedule's warm-up (s(t) = 0) the published delta is exactly 0, whatever the codes
    for transitions in (0, 599):
        scale_t = hp.lambda_inj * adapter_lib.schedule(spec.adapter, transitions)
        acted = generate_actions(spec, policy, policy.params, params.mapper, scale_t, obs, lat, None)
        np.testing.assert_array_equal(np.asarray(acted), np.asarray(frozen))
    # after it, the same latents move the actions
    scale_on = hp.lambda_inj * adapter_lib.schedule(spec.adapter, 700)
    big_gate = lat.replace(g=jnp.ones_like(lat.g))
    moved = generate_actions(spec, policy, policy.params, params.mapper, scale_on, obs, big_gate, None)
    assert float(jnp.max(jnp.abs(moved - frozen))) > 0
    # a gate code of -1 (what DLSRL's initial rollouts send) leaves a gate of 1e-4: within 1e-4
    off = lat.replace(g=-jnp.ones_like(lat.g))
    near = generate_actions(spec, policy, policy.params, params.mapper, scale_on, obs, off, None)
    assert float(jnp.max(jnp.abs(near - frozen))) < 1e-4
    # the initial random rollouts (warm) inject nothing and decode the clipped prior noise
    key = jax.random.PRNGKey(4)
    warm = _actions(spec, policy, params, hp, obs, key, 700, warm=True)
    prior = jnp.clip(prior_latents(spec, B, jax.random.split(key)[1]).z, -1.5, 1.5)
    np.testing.assert_array_equal(np.asarray(warm), np.asarray(policy.sample(policy.params, obs, prior)))


def test_each_penalty_pulls_its_quantity_towards_zero():
    spec = AdapterSpec()
    f = jnp.asarray([[1.0, -2.0]])
    u = jnp.asarray([[0.5, -0.3]])
    g = jnp.asarray([[0.4]])
    gf, gu, gg = jax.grad(lambda f, u, g: adapter_lib.penalties(spec, f, u, g), argnums=(0, 1, 2))(f, u, g)
    assert np.all(np.sign(np.asarray(gf)) == np.sign(np.asarray(f)))
    assert np.all(np.sign(np.asarray(gu)) == np.sign(np.asarray(u)))
    assert float(gg[0, 0]) > 0  # both the gate's L1 and the code's L2 fall as g falls
    # each coefficient alone: zero coefficient, zero gradient of its quantity
    no_u = AdapterSpec(control_l2=0.0)
    assert float(jnp.max(jnp.abs(jax.grad(lambda u: adapter_lib.penalties(no_u, f, u, g))(u)))) == 0.0
    gate_only = AdapterSpec(gate_code_l2=0.0)
    assert float(jax.grad(lambda g: adapter_lib.penalties(gate_only, f, u, g))(g)[0, 0]) > 0


def test_gradient_scale_scales_only_the_backward_pass():
    x = jnp.asarray([1.0, -2.0])
    np.testing.assert_array_equal(np.asarray(adapter_lib.scale_gradient(x, 0.5)), np.asarray(x))
    grad = jax.grad(lambda x: jnp.sum(3.0 * adapter_lib.scale_gradient(x, 0.5)))(x)
    np.testing.assert_allclose(np.asarray(grad), [1.5, 1.5])


def test_the_actor_outputs_a_gate_code_and_the_control_code_starts_narrow(policy):
    spec = _spec(policy)
    assert spec.published and spec.gate_size == 1
    hp = _hp()
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    lat = actor_latents(spec, params.actor, hp, jnp.zeros((512, OBS)), jax.random.PRNGKey(1))
    assert lat.g.shape == (512, 1) and lat.u.shape == (512, 3)
    # log std -2 before the tanh: u ~ tanh(N(0, e^-2)), std about 0.135
    assert 0.11 < float(jnp.std(lat.u)) < 0.16
    assert 0.11 < float(jnp.std(lat.g)) < 0.16
    assert 0.5 < float(jnp.std(lat.z)) < 0.8  # the noise rows: tanh(N(0, 1)) in [-1, 1] (bound 1)


def test_latent_critic_reads_the_scaled_adapter(policy):
    hp = _hp(lambda_inj=0.03)
    for critic_input, width in (("features", 16), ("codes", 3 + 1)):
        spec = _spec(policy, latent_critic_input=critic_input)
        assert latent_adapter_dim(spec) == width
        lat = Latents(
            z=jnp.zeros((B, 4, 7)),
            u=jnp.ones((B, 3)),
            logp_z=jnp.zeros(B),
            logp_u=jnp.zeros(B),
            logp_z_unit=jnp.zeros(B),
            g=jnp.zeros((B, 1)),
        )
        got = latent_adapter_input(spec, lat, jnp.full((B, spec.f_size), 100.0), hp.lambda_inj)
        assert got.shape == (B, width)
        if critic_input == "codes":  # critic_effect_scale * s * [u, g]
            np.testing.assert_allclose(np.asarray(got[:, :3]), 20.0 * 0.03, rtol=1e-6)
        else:  # critic_effect_scale * delta, delta = s * gate(0) * tanh(0.25 * 100)
            np.testing.assert_allclose(np.asarray(got), 20.0 * 0.03 * 0.2 / (1 + np.exp(2.5)), rtol=1e-5)


def test_per_chunk_discount_on_a_hand_computed_chunk(policy):
    hp = _hp(discount=0.9, init_alpha=0.5)
    batch = dict(
        obs=jnp.zeros((B, OBS)),
        actions=jnp.zeros((B, 4, 7)),
        reward=jnp.full((B,), -4.0),
        next_obs=jnp.zeros((B, OBS)),
        discount_steps=jnp.full((B,), 3.0),
        terminal=jnp.asarray([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
    )
    for mode, factor in (("chunk", 0.9), ("step", 0.9**3)):
        spec = _spec(policy, algo="dsrl", discount_mode=mode)
        params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
        lat = actor_latents(spec, params.actor, hp, batch["next_obs"], jax.random.PRNGKey(1))
        next_actions = jnp.zeros((B, 4, 7))
        y = td_target_from(spec, params, hp, batch, lat, next_actions)
        v = jnp.min(q_act_values(spec, params.q_act_target, batch["next_obs"], next_actions), axis=0)
        v = v - 0.5 * lat.regulariser(spec)
        expected = -4.0 + (1.0 - batch["terminal"]) * factor * v
        np.testing.assert_allclose(np.asarray(y), np.asarray(expected), rtol=1e-6)
        assert float(y[1]) == -4.0  # a terminal chunk does not bootstrap


def test_distillation_pairs_heads_or_regresses_every_head_on_the_min(policy):
    obs = jax.random.normal(jax.random.PRNGKey(0), (B, OBS))
    a_hat = jax.random.uniform(jax.random.PRNGKey(1), (B, 4, 7), minval=-1, maxval=1)
    for pairing in ("paired", "min"):
        spec = _spec(policy, algo="dsrl", distill_pairing=pairing)
        hp = _hp()
        params, _ = init_agent(spec, jax.random.PRNGKey(2), hp)
        lat, adapter_in = distillation_latents(spec, params, hp, hp.lambda_inj, obs, jax.random.PRNGKey(3))
        loss, _ = distillation_loss_from(spec, params.q_lat, params.q_act, obs, lat, adapter_in, a_hat)
        q_act = q_act_values(spec, params.q_act, obs, a_hat)
        q_lat = q_lat_values(spec, params.q_lat, obs, lat.z, adapter_in)
        target = q_act if pairing == "paired" else jnp.min(q_act, axis=0, keepdims=True)
        expected = sum(
            float(jnp.mean(jnp.square(q_lat[i] - target[i if pairing == "paired" else 0])))
            for i in range(spec.critic_ensemble)
        )
        assert float(loss) == pytest.approx(expected, rel=1e-5)


def test_normalised_observations_lie_in_minus_one_one_on_the_demonstrations():
    rng = np.random.default_rng(0)
    demos = rng.normal(size=(500, 5)) * np.asarray([0.01, 1.0, 5.0, 1e-4, 0.3]) + 2.0
    r = obs_range.fit(demos)
    n = obs_range.normalise(np.asarray(r["low"]), np.asarray(r["high"]), demos)
    assert n.min() >= -1.0 - 1e-5 and n.max() <= 1.0 + 1e-5
    # a feature that barely moves gets the floored half-range, not a huge scale
    assert np.ptp(n[:, 3]) < 0.1
    # every shipped policy's range covers its observation size, low below high
    root = pathlib.Path(obs_range.__file__).parent / "policies"
    for path in sorted(root.glob("*/" + obs_range.FILE_NAME)):
        got = json.loads(path.read_text())
        assert len(got["low"]) == len(got["high"]) and np.all(np.asarray(got["low"]) < np.asarray(got["high"]))


def test_a_policy_without_a_range_is_a_clear_error(policy):
    import dataclasses

    bare = dataclasses.replace(policy, metadata={})
    with pytest.raises(ValueError, match="agent_obs_range.json"):
        spec_from_config(TrainConfig(), bare)
    assert spec_from_config(TrainConfig(obs_normalization="none"), bare).obs_low is None


def test_old_configs_read_the_earlier_behaviour_and_bad_values_are_clear():
    old = TrainConfig.from_json({"env": "lift_mjx", "algo": "dlsrl"})
    for name, value in config_lib.LEGACY_VALUES.items():
        assert getattr(old, name) == value
    with pytest.raises(ValueError, match="adapter='bogus' is not allowed; allowed"):
        config_lib.validate(TrainConfig(adapter="bogus"))
    with pytest.raises(ValueError, match="distill_steps=0 is out of range"):
        config_lib.validate(TrainConfig(distill_steps=0))
    # the published schedule scales with the preset's online budget, the gpu preset keeps DLSRL's;
    # the earlier reading ("start") scales with the run's initial rollouts
    gpu = config_lib.resolve("can_mjx", "gpu")
    assert (gpu.adapter_warmup, gpu.adapter_ramp, gpu.utd, gpu.noise_magnitude) == (5000, 25000, 10, 1.0)
    cpu = config_lib.resolve("lift_mjx", "cpu")
    assert (cpu.adapter_warmup, cpu.adapter_ramp) == (round(10_000 * 19_040 / 400_000), 3570) == (476, 3570)
    start = config_lib.resolve("lift_mjx", "cpu", adapter_schedule_origin="start")
    assert start.adapter_warmup == round(10_000 * 240 * 4 / (1501 * 50)) == 128
    # the plain cpu preset sets every earlier behaviour but the published adapter's own settings
    assert set(presets_lib.CPU_PLAIN) >= set(config_lib.LEGACY_VALUES) - set(driver.PUBLISHED_ADAPTER_FIELDS)


def test_batched_distillation_steps_equal_the_steps_one_by_one(policy):
    """DSRL's schedule, one step after another (the default) or with every step's draws,
    decodes and targets in one batch (distill_decode=batched): Q_lat's params, optimiser state and
    losses are those of the steps taken one by one (distill_step)."""
    obs = jax.random.normal(jax.random.PRNGKey(0), (40, OBS))
    buffer = replay_lib.add_rows(replay_lib.init_buffer(80, {"obs": obs[0]}), {"obs": obs})
    for algo, pairing in (("dlsrl", "paired"), ("dsrl", "min")):
        spec = _spec(policy, algo=algo, distill_pairing=pairing, distill_schedule="after_updates", distill_steps=3)
        assert spec.distill_steps_after == 3 and not spec.distill_batched
        hp = _hp()
        params, opt = init_agent(spec, jax.random.PRNGKey(2), hp)
        key = jax.random.PRNGKey(5)
        one_by_one, o1, losses = params, opt, []
        for _ in range(spec.distill_steps_after):
            key, k_batch, k_distill = jax.random.split(key, 3)
            batch_obs = replay_lib.sample_rows(buffer, k_batch, spec.batch_size)["obs"]
            one_by_one, o1, loss = distill_step(
                spec, policy, None, one_by_one, o1, hp, hp.lambda_inj, policy.params, batch_obs, k_distill
            )
            losses.append(float(loss))
        stepwise = distillation_steps(
            spec, policy, None, buffer, params, opt, hp, hp.lambda_inj, policy.params, jax.random.PRNGKey(5)
        )
        for a, b in zip(
            jax.tree.leaves((one_by_one.q_lat, o1.q_lat)), jax.tree.leaves((stepwise[0].q_lat, stepwise[1].q_lat))
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)  # eager vs scanned
        batched_spec = _spec(policy, algo=algo, distill_pairing=pairing, distill_steps=3, distill_decode="batched")
        assert batched_spec.distill_batched
        batched, o2, d_losses = distillation_steps(
            batched_spec, policy, None, buffer, params, opt, hp, hp.lambda_inj, policy.params, jax.random.PRNGKey(5)
        )
        np.testing.assert_allclose(np.asarray(d_losses), losses, rtol=1e-5)
        for a, b in zip(jax.tree.leaves((one_by_one.q_lat, o1.q_lat)), jax.tree.leaves((batched.q_lat, o2.q_lat))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
        assert jax.tree.all(jax.tree.map(jnp.array_equal, batched.q_act, params.q_act))
