"""Losses, gradients and latents of the DLSRL agent family on tiny inputs."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import tiny_policy

from configs import train as config_lib
from configs.train import TrainConfig
from dlsrl_jax import driver, replay
from dlsrl_jax.algos.dlsrl.injection import adapter_features, generate_actions, injection_delta
from dlsrl_jax.algos.dlsrl.latents import Latents, ScaledTanhNormal, actor_latents
from dlsrl_jax.algos.dlsrl.networks import init_agent, q_act_values, q_lat_values, spec_from_config
from dlsrl_jax.algos.dlsrl.update import (
    METRIC_NAMES,
    actor_loss,
    alpha_loss,
    critic_loss,
    distillation_latents,
    distillation_loss,
    regulariser_target,
    td_target,
    td_target_from,
    update_step,
)
from dlsrl_jax.algos.hparams import hparams_from_dict

B = 5
OBS = 6


@pytest.fixture(scope="module")
def policy():
    return tiny_policy(OBS)


# The plain adapter and DSRL-NA's earlier settings (what these tests were written on); the
# published adapter and DSRL-NA's published details have their tests in tests/test_published.py.
PLAIN = dict(adapter="plain", discount_mode="step", distill_pairing="min", log_std_min=-5.0)


def _spec(policy, algo, **overrides):
    cfg = TrainConfig(
        algo=algo, hidden_width=16, hidden_layers=1, mapper_width=8, u_dim=3, batch_size=B, **{**PLAIN, **overrides}
    )
    return spec_from_config(cfg, policy)


def _hp(**kw):
    # the noise bound these tests were written on (DSRL-NA's is 1, tests/test_published.py)
    return hparams_from_dict({**TrainConfig().float_hparams(), "noise_magnitude": 2.5, **kw})


def _batch(spec, key):
    ks = jax.random.split(key, 4)
    return dict(
        obs=jax.random.normal(ks[0], (B, OBS)),
        actions=jax.random.uniform(ks[1], (B,) + spec.z_shape, minval=-1, maxval=1),
        reward=-jnp.arange(B, dtype=jnp.float32),
        next_obs=jax.random.normal(ks[2], (B, OBS)),
        discount_steps=jnp.full((B,), 4.0),
        terminal=jnp.zeros((B,)),
        z=jax.random.normal(ks[3], (B,) + spec.z_shape),
    )


def _nonzero(tree):
    return any(bool(jnp.any(x != 0)) for x in jax.tree.leaves(tree))


def _all_zero(tree):
    return all(bool(jnp.all(x == 0)) for x in jax.tree.leaves(tree))


def _scale_mapper(params, factor=300.0):
    """Blow up the mapper's small-init head (its last Dense) so that delta is not negligible."""
    layers = params["params"]
    head = max((k for k in layers if k.startswith("Dense_")), key=lambda k: int(k.split("_")[1]))
    scaled = {**layers, head: jax.tree.map(lambda x: x * factor, layers[head])}
    return {**params, "params": scaled}


@pytest.mark.parametrize("algo", ["dlsrl", "dsrl", "dlsrl_rep", "dsrl_sac"])
def test_update_step_shapes_and_finite(policy, algo):
    spec = _spec(policy, algo)
    hp = _hp()
    params, opt = init_agent(spec, jax.random.PRNGKey(0), hp)
    batch = _batch(spec, jax.random.PRNGKey(1))
    new, new_opt, m = jax.jit(
        lambda p, o, b, k: update_step(spec, policy, None, p, o, hp, hp.lambda_inj, policy.params, b, k)
    )(params, opt, batch, jax.random.PRNGKey(2))
    assert set(m) == set(METRIC_NAMES)
    for v in m.values():
        assert v.shape == () and bool(jnp.isfinite(v))
    # structure is preserved, and what is learned moved
    assert jax.tree.structure(new) == jax.tree.structure(params)
    assert _nonzero(jax.tree.map(jnp.subtract, new.actor, params.actor))
    assert _nonzero(jax.tree.map(jnp.subtract, new.q_lat, params.q_lat))
    assert (new.q_act is None) == (algo == "dsrl_sac")
    assert (new.mapper is None) == (algo in ("dsrl", "dsrl_sac"))
    if algo == "dsrl_sac":
        assert m["distill_loss"] == 0.0


def test_initial_actor_draws_the_base_policys_noise(policy):
    """At initialisation z ~ m tanh(N(0, 1/m^2)) ~ N(0, I): the agent starts at the base policy."""
    spec = _spec(policy, "dlsrl")
    hp = _hp(noise_magnitude=2.5)
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    obs = jax.random.normal(jax.random.PRNGKey(1), (512, OBS))
    z = actor_latents(spec, params.actor, hp, obs, jax.random.PRNGKey(2)).z
    assert abs(float(jnp.mean(z))) < 0.05 and 0.85 < float(jnp.std(z)) < 1.05


def test_latent_shapes_and_bounds(policy):
    spec = _spec(policy, "dlsrl")
    hp = _hp(noise_magnitude=0.5)
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    lat = actor_latents(spec, params.actor, hp, obs, jax.random.PRNGKey(2))
    assert lat.z.shape == (B, 4, 7) and lat.u.shape == (B, 3)
    assert lat.logp_z.shape == (B,) and lat.logp_u.shape == (B,)
    assert float(jnp.max(jnp.abs(lat.z))) <= 0.5 and float(jnp.max(jnp.abs(lat.u))) <= 1.0
    f = adapter_features(spec, params.mapper, lat.u)
    delta = injection_delta(spec, f, hp.lambda_inj)
    assert f.shape == (B, spec.token_width)
    assert delta.shape == (B, policy.num_action_tokens, policy.width)
    # one residual shared by the N_a action tokens, small at initialisation
    np.testing.assert_array_equal(np.asarray(delta[:, 0]), np.asarray(delta[:, -1]))
    assert float(jnp.max(jnp.abs(f))) < 0.05


def _mapper_case(policy, **overrides):
    """(spec, agent params with a blown-up mapper head, obs, latents) for the adapter tests."""
    spec = _spec(policy, "dlsrl", **overrides)
    params, _ = init_agent(spec, jax.random.PRNGKey(0), _hp())
    params = params.replace(mapper=_scale_mapper(params.mapper, 1e4))
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    return spec, params, obs, actor_latents(spec, params.actor, _hp(), obs, jax.random.PRNGKey(2))


def test_mapper_bound_tanh_holds_and_none_does_not(policy):
    spec_t, params, _, lat = _mapper_case(policy, mapper_bound="tanh")
    spec_n = _spec(policy, "dlsrl", mapper_bound="none")
    bounded = adapter_features(spec_t, params.mapper, lat.u)
    raw = adapter_features(spec_n, params.mapper, lat.u)
    assert float(jnp.max(jnp.abs(bounded))) <= 1.0  # |delta| <= lambda_inj
    assert float(jnp.max(jnp.abs(raw))) > 10.0  # the paper's f = A_omega(u): unbounded
    np.testing.assert_allclose(np.asarray(bounded), np.tanh(np.asarray(raw)), rtol=1e-5, atol=1e-6)
    assert TrainConfig().mapper_bound == "none"  # the paper's, by default


def test_per_token_features_give_one_row_per_action_token(policy):
    spec, params, obs, lat = _mapper_case(policy, per_token_features=True)
    n_a, d_h = policy.num_action_tokens, policy.width
    f = adapter_features(spec, params.mapper, lat.u)
    assert spec.f_size == n_a * d_h and f.shape == (B, n_a * d_h)
    delta = injection_delta(spec, f, 0.5)
    assert delta.shape == (B, n_a, d_h)
    np.testing.assert_allclose(np.asarray(delta), 0.5 * np.asarray(f).reshape(B, n_a, d_h))
    rows = np.asarray(delta[0])
    assert all(not np.allclose(rows[i], rows[j]) for i in range(n_a) for j in range(i))  # distinct rows
    assert q_lat_values(spec, params.q_lat, obs, lat.z, f).shape == (spec.critic_ensemble, B)


@pytest.mark.parametrize(
    "overrides", [dict(per_token_features=True), dict(mapper_bound="none"), dict(mapper_bound="tanh")]
)
def test_zero_injection_is_the_frozen_policy(policy, overrides):
    spec, params, obs, lat = _mapper_case(policy, **overrides)
    frozen = policy.sample(policy.params, obs, lat.z)
    zero = generate_actions(spec, policy, policy.params, params.mapper, 0.0, obs, lat, None)
    np.testing.assert_array_equal(np.asarray(zero), np.asarray(frozen))
    steered = generate_actions(spec, policy, policy.params, params.mapper, 0.5, obs, lat, None)
    assert not np.allclose(np.asarray(steered), np.asarray(frozen))


def test_squashed_gaussian_log_density():
    """log p(z) of z = m tanh(x), x ~ N(mu, (e^log_std / m)^2): change of variables, checked directly."""
    mean, log_std, m = jnp.array([[0.3, -1.2]]), jnp.array([[-0.5, 0.2]]), 2.0
    draw = ScaledTanhNormal.from_head(mean, log_std, jnp.float32(m), -5.0).sample(jax.random.PRNGKey(0))
    z, logp = draw.value, draw.log_prob
    x = jnp.arctanh(z / m)
    s = jnp.exp(log_std) / m  # pre-tanh std: a zero net output gives z ~ N(0, 1) near 0
    direct = jnp.sum(
        -0.5 * ((x - mean) / s) ** 2 - jnp.log(s) - 0.5 * math.log(2 * math.pi) - jnp.log(m * (1 - jnp.tanh(x) ** 2)),
        axis=-1,
    )
    np.testing.assert_allclose(np.asarray(logp), np.asarray(direct), rtol=1e-4, atol=1e-4)


def test_actor_gradients_reach_theta_and_omega_only(policy):
    spec = _spec(policy, "dlsrl")
    hp = _hp()
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    grads = jax.grad(
        lambda am, q, la: actor_loss(spec, am, q, la, hp, hp.lambda_inj, obs, jax.random.PRNGKey(3))[0],
        argnums=(0, 1, 2),
    )((params.actor, params.mapper), params.q_lat, params.log_alpha)
    (g_actor, g_mapper), g_qlat, g_alpha = grads
    assert _nonzero(g_actor) and _nonzero(g_mapper)  # theta and omega (Eq. 10)
    assert _all_zero(g_qlat) and float(g_alpha) == 0.0  # nu and alpha are constants here


def test_generator_params_never_get_gradients_but_delta_does(policy):
    spec = _spec(policy, "dlsrl")
    hp = _hp(lambda_inj=0.5)
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    mapper = _scale_mapper(params.mapper)
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    lat = actor_latents(spec, params.actor, hp, obs, jax.random.PRNGKey(2))

    def out(gen_params, mapper_params):
        return jnp.sum(generate_actions(spec, policy, gen_params, mapper_params, hp.lambda_inj, obs, lat, None) ** 2)

    g_phi, g_omega = jax.grad(out, argnums=(0, 1))(policy.params, mapper)
    assert _all_zero(g_phi)  # phi is frozen
    assert _nonzero(g_omega)  # gradients flow through delta into the mapper


def test_critic_warmup_keeps_actor_mapper_and_alpha(policy):
    spec = _spec(policy, "dlsrl")
    hp = _hp()
    params, opt = init_agent(spec, jax.random.PRNGKey(0), hp)
    batch = _batch(spec, jax.random.PRNGKey(1))
    step = jax.jit(
        lambda p, o, active: update_step(
            spec,
            policy,
            None,
            p,
            o,
            hp,
            hp.lambda_inj,
            policy.params,
            batch,
            jax.random.PRNGKey(2),
            actor_active=active,
        )
    )
    held, held_opt, _ = step(params, opt, jnp.asarray(False))
    moved, _, _ = step(params, opt, jnp.asarray(True))
    for name in ("actor", "mapper", "log_alpha"):
        assert _all_zero(jax.tree.map(jnp.subtract, getattr(held, name), getattr(params, name)))
        assert _nonzero(jax.tree.map(jnp.subtract, getattr(moved, name), getattr(params, name)))
    chex_equal = jax.tree.map(lambda a, b: bool(jnp.all(a == b)), held_opt.actor, opt.actor)
    assert all(jax.tree.leaves(chex_equal))
    # the critics learn either way, identically (the actor step comes after them)
    assert _nonzero(jax.tree.map(jnp.subtract, held.q_act, params.q_act))
    for a, b in zip(jax.tree.leaves(held.q_lat), jax.tree.leaves(moved.q_lat)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_distillation_is_stop_gradient_and_trains_nu_only(policy):
    spec = _spec(policy, "dlsrl")
    hp = _hp()
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    params = params.replace(mapper=_scale_mapper(params.mapper))
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    key = jax.random.PRNGKey(4)

    def loss(q_lat, agent_params, gen_params):
        return distillation_loss(spec, policy, gen_params, q_lat, agent_params, hp, hp.lambda_inj, obs, key, None)[0]

    g_nu, g_agent, g_phi = jax.grad(loss, argnums=(0, 1, 2))(params.q_lat, params, policy.params)
    assert _nonzero(g_nu)
    # target sg[Q_act(o, a^)] and f^ = sg A(u^): no gradient to psi, theta, omega or phi (Eq. 9)
    assert _all_zero(g_agent.q_act) and _all_zero(g_agent.actor) and _all_zero(g_agent.mapper)
    assert _all_zero(g_phi)


def test_distillation_noise_from_the_actor_by_fraction(policy):
    spec = _spec(policy, "dlsrl")
    params, _ = init_agent(spec, jax.random.PRNGKey(0), _hp())
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    key = jax.random.PRNGKey(4)
    prior, _ = distillation_latents(spec, params, _hp(distill_actor_fraction=0.0), _hp().lambda_inj, obs, key)
    mixed, _ = distillation_latents(spec, params, _hp(distill_actor_fraction=0.5), _hp().lambda_inj, obs, key)
    actor = actor_latents(spec, params.actor, _hp(), obs, jax.random.split(key)[1])
    half = B // 2
    # the first round(p B) rows are the actor's own z ~ pi^z(o), the rest stay N(0, I) draws
    np.testing.assert_array_equal(np.asarray(mixed.z[:half]), np.asarray(actor.z[:half]))
    np.testing.assert_array_equal(np.asarray(mixed.z[half:]), np.asarray(prior.z[half:]))
    assert not np.allclose(np.asarray(mixed.z[:half]), np.asarray(prior.z[:half]))
    # the actor's z is bounded by the noise magnitude; u^ is the same draw either way
    assert float(jnp.max(jnp.abs(mixed.z))) <= float(_hp().noise_magnitude)
    np.testing.assert_array_equal(np.asarray(mixed.u), np.asarray(prior.u))


def test_prior_kl_regulariser(policy):
    cfg = TrainConfig(
        algo="dlsrl",
        hidden_width=16,
        hidden_layers=1,
        mapper_width=8,
        u_dim=3,
        batch_size=B,
        latent_regulariser="prior_kl",
    )
    spec = spec_from_config(cfg, policy)
    assert spec.prior_kl and not _spec(policy, "dlsrl").prior_kl
    hp = _hp(target_kl=3.0)
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    key = jax.random.PRNGKey(6)
    lat = actor_latents(spec, params.actor, hp, obs, key)
    z = np.asarray(lat.z).reshape(B, -1)
    log_prior = -0.5 * np.sum(z**2, axis=1) - 0.5 * z.shape[1] * np.log(2 * np.pi)
    # alpha weighs log pi^z(z|o) - log N(z; 0, I), a one-sample estimate of KL(pi^z || N(0, I))
    np.testing.assert_allclose(
        np.asarray(lat.regulariser(spec)), np.asarray(lat.logp_z) - log_prior, rtol=1e-5, atol=1e-4
    )
    _, (reg, logp) = actor_loss(
        spec, (params.actor, params.mapper), params.q_lat, jnp.log(0.1), hp, hp.lambda_inj, obs, key
    )
    np.testing.assert_allclose(np.asarray(reg), np.asarray(lat.regulariser(spec)), rtol=1e-6)
    # the fresh actor is close to the prior: the KL estimate is small (28 dims), unlike log pi(z)
    assert abs(float(jnp.mean(reg))) < 3.0 and float(-jnp.mean(lat.logp_z)) > 30.0
    # the entropy it reports is of z / m, DSRL's [-1, 1] units, whatever the regulariser
    np.testing.assert_allclose(np.asarray(logp), np.asarray(lat.entropy_logp(spec)), rtol=1e-6)
    # alpha rises while the KL is above target_kl and falls below it
    grad_hi = jax.grad(alpha_loss)(jnp.log(0.1), jnp.full((B,), 5.0), regulariser_target(spec, hp))
    grad_lo = jax.grad(alpha_loss)(jnp.log(0.1), jnp.full((B,), 1.0), regulariser_target(spec, hp))
    assert float(grad_hi) < 0 < float(grad_lo)
    # DLSRL-Rep learns no z: it keeps the entropy of its u branch
    rep = spec_from_config(TrainConfig(algo="dlsrl_rep", latent_regulariser="prior_kl"), policy)
    assert not rep.prior_kl


def test_td_target_is_constant_and_respects_termination(policy):
    spec = _spec(policy, "dlsrl")
    hp = _hp(discount=0.9)
    params, _ = init_agent(spec, jax.random.PRNGKey(0), hp)
    batch = _batch(spec, jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(5)
    target = lambda b, p=params: td_target(spec, policy, policy.params, p, hp, hp.lambda_inj, b, key, None)  # noqa: E731
    # gradients of the TD loss reach only the online critic psi
    g = jax.grad(lambda p: critic_loss(spec, p.q_act, batch, target(batch, p)))(params)
    assert _nonzero(g.q_act)
    assert _all_zero(g.actor) and _all_zero(g.mapper) and _all_zero(g.q_act_target) and float(g.log_alpha) == 0
    # terminal (success) chunks do not bootstrap; others bootstrap with gamma^k, k executed steps
    y_term = target({**batch, "terminal": jnp.ones((B,))})
    np.testing.assert_allclose(np.asarray(y_term), np.asarray(batch["reward"]))
    y4 = target(batch)
    y2 = target({**batch, "discount_steps": jnp.full((B,), 2.0)})
    v4 = (y4 - batch["reward"]) / 0.9**4
    v2 = (y2 - batch["reward"]) / 0.9**2
    np.testing.assert_allclose(np.asarray(v4), np.asarray(v2), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("regulariser", ["entropy", "prior_kl"])
def test_td_regulariser_none_leaves_alpha_out_of_the_target(policy, regulariser):
    """soft: y = r + gamma^k [min Q' - alpha reg(z')]; none: y = r + gamma^k min Q' (same a')."""
    soft = _spec(policy, "dlsrl", latent_regulariser=regulariser)
    plain = _spec(policy, "dlsrl", latent_regulariser=regulariser, td_regulariser="none")
    hp = _hp(discount=0.9)
    params, _ = init_agent(soft, jax.random.PRNGKey(0), hp)
    params = params.replace(log_alpha=jnp.log(jnp.float32(3.0)))
    batch = _batch(soft, jax.random.PRNGKey(1))
    lat_next = actor_latents(soft, params.actor, hp, batch["next_obs"], jax.random.PRNGKey(2))
    next_actions = jax.random.uniform(jax.random.PRNGKey(3), (B,) + soft.z_shape, minval=-1, maxval=1)
    y_soft = td_target_from(soft, params, hp, batch, lat_next, next_actions)
    y_plain = td_target_from(plain, params, hp, batch, lat_next, next_actions)
    gap = (np.asarray(y_plain) - np.asarray(y_soft)) / 0.9**4
    np.testing.assert_allclose(gap, 3.0 * np.asarray(lat_next.regulariser(soft)), rtol=1e-4, atol=1e-4)
    assert np.all(np.abs(gap) > 1e-3)  # the two differ wherever the regulariser is non-zero
    q_next = q_act_values(plain, params.q_act_target, batch["next_obs"], next_actions)
    np.testing.assert_allclose(
        np.asarray(y_plain), np.asarray(batch["reward"] + 0.9**4 * jnp.min(q_next, axis=0)), rtol=1e-5
    )


def test_td_regulariser_is_validated_and_old_runs_keep_their_identity():
    # runs made before the switch (no td_regulariser in their saved identity) still resume
    assert "td_regulariser" not in driver.config_identity(TrainConfig())
    assert driver.config_identity(TrainConfig(td_regulariser="none"))["td_regulariser"] == "none"
    with pytest.raises(ValueError, match="TD regulariser"):
        config_lib.resolve("lift_mjx", "cpu", td_regulariser="hard")


def test_entropy_is_on_the_noise_branch_only(policy):
    spec = _spec(policy, "dlsrl")
    params, _ = init_agent(spec, jax.random.PRNGKey(0), _hp())
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    key = jax.random.PRNGKey(6)
    lat = actor_latents(spec, params.actor, _hp(), obs, key)
    assert float(jnp.max(jnp.abs(lat.logp_u))) > 0  # the u branch has a density, but ...
    am = (params.actor, params.mapper)
    la1, la2 = jnp.log(2.0), jnp.log(0.5)
    l1, (reg, logp) = actor_loss(spec, am, params.q_lat, la1, _hp(), _hp().lambda_inj, obs, key)
    l2, _ = actor_loss(spec, am, params.q_lat, la2, _hp(), _hp().lambda_inj, obs, key)
    # ... d loss / d alpha is E[log pi^z] alone (Eq. 10)
    np.testing.assert_allclose(float((l1 - l2) / 1.5), float(jnp.mean(lat.entropy_logp(spec))), rtol=1e-4)
    np.testing.assert_array_equal(np.asarray(logp), np.asarray(lat.entropy_logp(spec)))
    np.testing.assert_array_equal(np.asarray(reg), np.asarray(lat.entropy_logp(spec)))  # paper: alpha log pi
    # DLSRL-Rep learns no z: its entropy term is the u branch
    rep = _spec(policy, "dlsrl_rep")
    rep_params, _ = init_agent(rep, jax.random.PRNGKey(0), _hp())
    rep_lat = actor_latents(rep, rep_params.actor, _hp(), obs, key)
    assert float(jnp.max(jnp.abs(rep_lat.logp_z))) == 0.0
    np.testing.assert_array_equal(np.asarray(rep_lat.entropy_logp(rep)), np.asarray(rep_lat.logp_u))


def test_lambda_zero_dlsrl_actions_equal_dsrl(policy):
    dl, ds = _spec(policy, "dlsrl"), _spec(policy, "dsrl")
    params, _ = init_agent(dl, jax.random.PRNGKey(0), _hp())
    mapper = _scale_mapper(params.mapper)
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    lat = actor_latents(dl, params.actor, _hp(), obs, jax.random.PRNGKey(2))
    dsrl_lat = Latents(z=lat.z, u=None, logp_z=lat.logp_z, logp_u=lat.logp_u, logp_z_unit=lat.logp_z_unit)
    a_dl0 = generate_actions(dl, policy, policy.params, mapper, 0.0, obs, lat, None)
    a_ds = generate_actions(ds, policy, policy.params, None, _hp().lambda_inj, obs, dsrl_lat, None)
    np.testing.assert_array_equal(np.asarray(a_dl0), np.asarray(a_ds))
    a_dl = generate_actions(dl, policy, policy.params, mapper, 0.5, obs, lat, None)
    assert float(jnp.max(jnp.abs(a_dl - a_ds))) > 1e-4  # the injection does act when lambda > 0


def test_replay_ring_buffer():
    row = dict(x=jnp.zeros((2,)), r=jnp.zeros(()))
    buf = replay.init_buffer(replay.round_capacity(5, 2), row)
    assert buf.capacity == 6
    for i in range(4):
        buf = replay.add_rows(buf, dict(x=jnp.full((2, 2), float(i)), r=jnp.array([i, i], jnp.float32)))
        assert int(buf.size) == min(2 * (i + 1), 6)
    # the oldest write (0) was overwritten by the fourth (3): rows hold 3, 3, 1, 1, 2, 2
    np.testing.assert_array_equal(np.asarray(buf.data["r"]), [3, 3, 1, 1, 2, 2])
    assert int(buf.insert_pos) == 2
    small = replay.add_rows(replay.init_buffer(6, row), dict(x=jnp.ones((2, 2)), r=jnp.ones((2,))))
    s = replay.sample_rows(small, jax.random.PRNGKey(0), 100)
    np.testing.assert_array_equal(np.asarray(s["r"]), np.ones(100))  # only filled rows are drawn
    with pytest.raises(ValueError, match="multiple"):
        replay.add_rows(replay.init_buffer(5, row), dict(x=jnp.ones((2, 2)), r=jnp.ones((2,))))


def test_entropy_term_is_in_normalised_latent_units(policy):
    """DSRL's SAC acts in [-1, 1]: log pi is of z / m, so the soft TD bonus does not grow with m.

    The density of z in [-m, m] is lower by dim(z) log m; left in the TD target it adds
    alpha dim(z) log m (25.7 alpha nats at m = 2.5) to every chunk's value, a bonus for living
    that, with success ending the episode, rewards not succeeding.
    """
    dl, rep = _spec(policy, "dlsrl"), _spec(policy, "dlsrl_rep")
    obs = jax.random.normal(jax.random.PRNGKey(1), (B, OBS))
    for m in (1.0, 2.5):
        hp = _hp(noise_magnitude=m, target_entropy=-1.0)
        params, _ = init_agent(dl, jax.random.PRNGKey(0), hp)
        lat = actor_latents(dl, params.actor, hp, obs, jax.random.PRNGKey(2))
        np.testing.assert_allclose(np.asarray(lat.entropy_logp(dl) - lat.logp_z), 28 * math.log(m), rtol=1e-6)
        assert float(regulariser_target(dl, hp)) == -1.0  # target_entropy as given, any m
    # the untrained head at m = 2.5: x = z / m = tanh(eps / m), pre-tanh std 0.4, about 0.35 nats
    # per dim (1.42 + log 0.4 - E[pre^2]), where the density of z itself would give about 1.26
    ent = -float(jnp.mean(lat.entropy_logp(dl))) / 28
    assert 0.2 < ent < 0.5
    rep_hp = _hp(noise_magnitude=2.5)
    rep_params, _ = init_agent(rep, jax.random.PRNGKey(0), rep_hp)
    rep_lat = actor_latents(rep, rep_params.actor, rep_hp, obs, jax.random.PRNGKey(2))
    assert float(jnp.max(jnp.abs(rep_lat.logp_z_unit - rep_lat.logp_z))) == 0.0  # u is always in [-1, 1]
