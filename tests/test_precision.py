"""matmul_dtype: "float32" is today's computation bit for bit, "bfloat16" stays within measured tolerances.

The tolerances below are set from deviations measured on CPU (jax 0.10.2) with
these exact shapes and seeds, with margin; the measured values are in the comments.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train
from configs import train as config_lib
from configs.train import TrainConfig
from dlsrl_jax import driver, precision
from dlsrl_jax.algos.dlsrl.injection import adapter_features
from dlsrl_jax.algos.dlsrl.networks import AgentSpec, init_agent, q_act_values, q_lat_values, spec_from_config
from dlsrl_jax.algos.dlsrl.update import critic_loss
from dlsrl_jax.algos.hparams import hparams_from_dict
from dlsrl_jax.generator import GeneratorConfig, init_policy
from dlsrl_jax.generator.transformer import TransformerConfig

OBS_DIM, BATCH = 5, 16
SMALL = dict(width=32, num_blocks=3, num_heads=2, mlp_ratio=2, time_embed_dim=16)
INJECTIONS = ["none", "delta"]


def _with_random_head(policy, key):
    """The untrained head is zero; give it weights of std 1/sqrt(d_h) so eps is O(1) like a trained one."""
    net = dict(policy.params["net"])
    shape = net["head"]["kernel"].shape
    net["head"] = {"kernel": jax.random.normal(key, shape) / math.sqrt(shape[0]), "bias": net["head"]["bias"]}
    return dataclasses.replace(policy, params={**policy.params, "net": net})


@pytest.fixture(scope="module")
def policies():
    """The same small DDIM policy three ways: default dtype, explicit float32, bfloat16 (same params)."""
    default = _with_random_head(
        init_policy(jax.random.PRNGKey(0), OBS_DIM, kind="diffusion", **SMALL), jax.random.PRNGKey(1)
    )
    return {
        "default": default,
        "float32": default.with_matmul_dtype("float32"),
        "bfloat16": default.with_matmul_dtype("bfloat16"),
    }


@pytest.fixture(scope="module")
def inputs():
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(2), 3)
    obs = 2.0 * jax.random.normal(k1, (BATCH, OBS_DIM))
    z = jax.random.normal(k2, (BATCH, 4, 7))
    delta = 0.06 * jax.random.normal(k3, (BATCH, 4, SMALL["width"]))  # lambda_inj 0.06 x f of O(1)
    return obs, z, delta


@pytest.fixture(scope="module")
def actions(policies, inputs):
    """Decoded chunks {(policy name, injection): (B, H, d_a)}, one jitted sampler per policy."""
    obs, z, delta = inputs
    out = {}
    for name, policy in policies.items():
        sample = jax.jit(policy.sample)
        for inj in INJECTIONS:
            out[name, inj] = np.asarray(sample(policy.params, obs, z, delta if inj == "delta" else None))
    return out


@pytest.mark.parametrize("inj", INJECTIONS)
def test_float32_is_the_default_computation_bit_for_bit(actions, inj):
    assert actions["default", inj].dtype == np.float32
    assert actions["default", inj].tobytes() == actions["float32", inj].tobytes()


def test_float32_program_has_no_bf16_and_bfloat16_program_does(policies, inputs):
    """The switch reaches the compiled program, and float32 adds no cast at all (today's jaxpr)."""
    obs, z, delta = inputs
    text = {name: str(jax.make_jaxpr(p.sample)(p.params, obs, z, delta)) for name, p in policies.items()}
    assert "bf16" not in text["default"] and text["float32"] == text["default"]
    assert "bf16" in text["bfloat16"]


@pytest.mark.parametrize("inj", INJECTIONS)
def test_bfloat16_ddim_chunk_within_tolerance(actions, inj):
    """DDIM (K = 8) actions in [-1, 1], bf16 vs fp32 (same params, obs, z, delta).

    Measured here (CPU, jax 0.10.2): max |diff| 0.041 without injection and 0.0045
    with delta; mean |diff| 5.1e-4 and 1.7e-4. Tolerances: max 0.1, mean 2e-3.
    The max is heavy-tailed: DDIM's first step divides eps by sqrt(alpha_bar_19)
    ~ 2.5e-3, so a rare element moves far more than the mean (docs/generator.md,
    "Matmul precision": up to 0.1 on the shipped Lift policies, rare chunks that
    flip by up to ~1.9 on the Can and Square diffusion policies).
    """
    a32, a16 = actions["float32", inj], actions["bfloat16", inj]
    assert a16.dtype == np.float32 and np.all(np.abs(a16) <= 1.0)
    diff = np.abs(a16 - a32)
    assert diff.max() <= 0.1, diff.max()
    assert diff.mean() <= 2e-3, diff.mean()
    assert diff.max() > 0.0  # bf16 did change the computation


# ---------------------------------------------------------------------------- agent MLPs


@pytest.fixture(scope="module")
def agent_setup(policies):
    """A dlsrl agent at the cpu preset's MLP size (2 x 256), its params, a batch and TD targets."""
    spec32 = spec_from_config(
        TrainConfig(algo="dlsrl", hidden_width=256, hidden_layers=2, batch_size=BATCH, obs_normalization="none"),
        policies["default"],
    )
    spec16 = dataclasses.replace(spec32, matmul_dtype="bfloat16")
    hp = hparams_from_dict(TrainConfig().float_hparams())
    params, _ = init_agent(spec32, jax.random.PRNGKey(3), hp)
    ks = jax.random.split(jax.random.PRNGKey(4), 4)
    batch = dict(
        obs=jax.random.normal(ks[0], (BATCH, OBS_DIM)),
        actions=jax.random.uniform(ks[1], (BATCH, 4, 7), minval=-1, maxval=1),
        z=jax.random.normal(ks[2], (BATCH, 4, 7)),
    )
    target = jax.random.normal(ks[3], (BATCH,))
    return spec32, spec16, params, batch, target


def _critic_outputs(spec, params, batch, target):
    f = adapter_features(spec, params.mapper, jnp.full((BATCH, spec.u_dim), 0.3))
    return dict(
        q_act=q_act_values(spec, params.q_act, batch["obs"], batch["actions"]),
        q_lat=q_lat_values(spec, params.q_lat, batch["obs"], batch["z"], f),
        loss=critic_loss(spec, params.q_act, batch, target),
    )


def test_agent_float32_is_the_default_bit_for_bit(agent_setup):
    spec32, _, params, batch, target = agent_setup
    assert spec32.matmul_dtype == "float32"
    default = AgentSpec(
        **{f.name: getattr(spec32, f.name) for f in dataclasses.fields(spec32) if f.name != "matmul_dtype"}
    )  # the field left at its default
    a = jax.jit(lambda p: _critic_outputs(spec32, p, batch, target))(params)
    b = jax.jit(lambda p: _critic_outputs(default, p, batch, target))(params)
    for k in a:
        assert np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes(), k


def test_agent_bfloat16_critics_and_loss_within_tolerance(agent_setup):
    """bf16 MLPs (same float32 params) vs fp32: Q_act, Q_lat(o, z, f) and the TD critic loss.

    Measured here (CPU, jax 0.10.2): max |Q error| / max |Q| 0.0037 (Q_act) and
    0.0038 (Q_lat); critic loss relative error 4.9e-4. Tolerance 0.02 for all three.
    """
    spec32, spec16, params, batch, target = agent_setup
    a = jax.jit(lambda p: _critic_outputs(spec32, p, batch, target))(params)
    b = jax.jit(lambda p: _critic_outputs(spec16, p, batch, target))(params)
    for k in ("q_act", "q_lat"):
        assert b[k].dtype == jnp.float32
        rel = float(jnp.max(jnp.abs(b[k] - a[k])) / jnp.max(jnp.abs(a[k])))
        assert 0.0 < rel <= 0.02, (k, rel)
    rel_loss = float(jnp.abs(b["loss"] - a["loss"]) / a["loss"])
    assert rel_loss <= 0.02, rel_loss


def test_bfloat16_keeps_params_float32(agent_setup):
    """bf16 is compute only: initialising with the bf16 spec gives the same float32 param tree."""
    spec32, spec16, params, _, _ = agent_setup
    hp = hparams_from_dict(TrainConfig().float_hparams())
    params16, _ = init_agent(spec16, jax.random.PRNGKey(3), hp)
    assert jax.tree.structure(params16) == jax.tree.structure(params)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(params16))
    same = jax.tree.map(lambda x, y: bool(jnp.array_equal(x, y)), params16, params)
    assert all(jax.tree.leaves(same))


# ---------------------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    "make",
    [
        lambda bad: precision.check_matmul_dtype(bad),
        lambda bad: TransformerConfig(obs_dim=3, matmul_dtype=bad),
        lambda bad: init_policy(jax.random.PRNGKey(0), 3, **SMALL).with_matmul_dtype(bad),
        lambda bad: AgentSpec(
            algo="dlsrl", obs_dim=3, horizon=4, action_dim=7, num_action_tokens=4, token_width=8, matmul_dtype=bad
        ),
        lambda bad: config_lib.resolve("lift_mjx", "cpu", matmul_dtype=bad),
        lambda bad: precision.flax_dense_kwargs(bad),
    ],
    ids=["check", "transformer_config", "policy", "agent_spec", "train_config", "flax_dense"],
)
@pytest.mark.parametrize("bad", ["float16", "bf16", "fp32", ""])
def test_invalid_dtype_raises_naming_the_allowed_values(make, bad):
    with pytest.raises(ValueError, match=r"float32.*bfloat16"):
        make(bad)


def test_cli_flag_presets_and_identity():
    """--matmul-dtype sets the field; both presets default to float32; other values are refused."""
    parse = lambda argv: train.config_from_args(train.build_parser().parse_args(argv))  # noqa: E731
    for preset in ("cpu", "gpu"):
        assert parse([f"--preset={preset}"]).matmul_dtype == "float32"
        assert parse([f"--preset={preset}", "--matmul-dtype=bfloat16"]).matmul_dtype == "bfloat16"
    with pytest.raises(SystemExit):
        train.build_parser().parse_args(["--matmul-dtype=float16"])
    # Runs made before the field existed keep their identity (resume, experiments' done check).
    assert "matmul_dtype" not in driver.config_identity(TrainConfig())
    assert driver.config_identity(TrainConfig(matmul_dtype="bfloat16"))["matmul_dtype"] == "bfloat16"


def test_checkpoint_config_does_not_record_the_compute_dtype(policies):
    d = policies["bfloat16"].config.to_dict()
    assert "matmul_dtype" not in d["net"]
    assert GeneratorConfig.from_dict(d) == policies["default"].config
