"""End to end: collect Lift demos, pretrain briefly, evaluate in MJX, checkpoint (slow, ~3 min CPU)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from dlsrl_jax import pretrain
from dlsrl_jax.generator import load


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["diffusion"])
def test_pretrain_cli_smoke_lift(kind, tmp_path):
    results = pretrain.main(["--env=lift_mjx", f"--generator={kind}", "--smoke", "--eval-batch=8",
                             f"--data-dir={tmp_path / 'data'}", f"--out={tmp_path / 'policies'}",
                             "--no-progress"])
    meta = results[0]
    assert meta["complete"] and meta["eval"]["episodes"] == 8
    assert 0.0 <= meta["eval"]["success_rate"] <= 1.0
    assert 0 < meta["eval"]["mean_episode_length"] <= 300
    assert meta["train"]["loss_last"] < meta["train"]["loss_first"]
    policy = load("lift_mjx", kind, root=tmp_path / "policies")
    assert policy.metadata["eval"] == meta["eval"] and policy.obs_dim == 19
    obs = jnp.zeros((2, 19))
    z = jax.random.normal(jax.random.PRNGKey(0), (2, 4, 7))
    actions = policy.sample(policy.params, obs, z)
    assert actions.shape == (2, 4, 7) and bool(jnp.all(jnp.abs(actions) <= 1.0))
