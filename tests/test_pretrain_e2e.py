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
    results = pretrain.main(
        [
            "--env=lift_mjx",
            f"--generator={kind}",
            "--smoke",
            "--eval-batch=8",
            f"--data-dir={tmp_path / 'data'}",
            f"--out={tmp_path / 'policies'}",
            "--no-progress",
        ]
    )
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


@pytest.mark.slow
def test_pretrain_cli_resumes_from_its_saved_state(tmp_path):
    """A run stopped after its last save resumes there and ships the same policy and evaluation."""
    common = [
        "--env=lift_mjx",
        "--generator=flow",
        "--smoke",
        "--eval-batch=8",
        "--save-every=100",
        f"--data-dir={tmp_path / 'data'}",
        f"--resume-dir={tmp_path / 'resume'}",
        "--no-progress",
    ]
    first = pretrain.main(common + [f"--out={tmp_path / 'a'}"])[0]
    assert (tmp_path / "resume" / "latest").is_dir()
    again = pretrain.main(common + [f"--out={tmp_path / 'b'}", "--resume"])[0]
    assert again["eval"]["success_rate"] == first["eval"]["success_rate"]

    def probed(meta):
        return [(p["steps"], p["success_rate"]) for p in meta["probes"]]

    assert again["steps_done"] == first["steps_done"] and probed(again) == probed(first)
    a, b = load("lift_mjx", "flow", root=tmp_path / "a"), load("lift_mjx", "flow", root=tmp_path / "b")
    jax.tree.map(lambda x, y: bool(jnp.array_equal(x, y)) or pytest.fail("params differ"), a.params, b.params)
    with pytest.raises(ValueError, match="other settings"):
        pretrain.main(common + [f"--out={tmp_path / 'c'}", "--resume", "--lr=1e-3"])
