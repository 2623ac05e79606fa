"""benchmarks/analyses/engine_curves.py: the same runs on two engines, seeds matched, paired by episode."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from dlsrl_jax import io as io_lib

sys.path.insert(0, "benchmarks/analyses")
import engine_curves  # noqa: E402

STEPS = (0, 20_000, 40_000)


def _one_seed_run(folder, seed, success):
    """A one-seed train.py folder: config.json with its seed, metrics.jsonl with one row per evaluation."""
    io_lib.write_json(folder / "config.json", {"config": {"seed": seed}})
    for step, episodes in zip(STEPS, success):
        io_lib.append_metrics(folder / "metrics.jsonl", dict(env_steps=step, reporting_success=episodes, wall_time=1.0))


def _sweep_run(folder, success_by_seed):
    """A vmapped-seeds folder: seed=<k>/metrics.jsonl per seed."""
    for seed, success in success_by_seed.items():
        for step, episodes in zip(STEPS, success):
            row = dict(env_steps=step, reporting_success=episodes, wall_time=2.0)
            io_lib.append_metrics(folder / f"seed={seed}" / "metrics.jsonl", row)


def test_one_seed_folders_are_matched_by_their_configs_seed_and_differences_are_paired(tmp_path):
    rng = np.random.default_rng(0)
    success = {s: rng.integers(0, 2, (len(STEPS), 8)).tolist() for s in (3, 5)}
    folders = []
    for seed in (3, 5):
        folders.append(tmp_path / f"mjx{seed}")
        _one_seed_run(folders[-1], seed, success[seed])
    _sweep_run(tmp_path / "mujoco", success)
    result = engine_curves.compare_engines(
        engine_curves.side(map(str, folders)), engine_curves.side([str(tmp_path / "mujoco")])
    )
    assert result["seeds"] == {"mjx": [3, 5], "mujoco": [3, 5]}
    assert [r["env_steps"] for r in result["evaluations"]] == list(STEPS)
    for p, row in enumerate(result["evaluations"]):
        want = np.mean([success[s][p] for s in (3, 5)])
        assert row["mjx"]["value"] == row["mujoco"]["value"] == pytest.approx(want)
        assert row["mujoco_minus_mjx"][0] == 0.0  # the same episodes: the difference is exactly 0
    assert result["auc"]["mujoco_minus_mjx"][0] == 0.0
    assert result["wall_seconds"] == {"mjx": 1.0, "mujoco": 2.0}


def test_a_seed_twice_on_one_side_and_other_evaluation_points_are_refused(tmp_path):
    for name in ("a", "b"):
        _one_seed_run(tmp_path / name, 0, [[1, 0]] * len(STEPS))
    with pytest.raises(SystemExit, match="seed 0 appears twice"):
        engine_curves.side([str(tmp_path / "a"), str(tmp_path / "b")])
    other = (list(STEPS[:1]) + [10_000, 30_000], np.zeros((1, 3, 2)), np.asarray([0]), 1.0)
    with pytest.raises(SystemExit, match="different env steps"):
        engine_curves.compare_engines(engine_curves.side([str(tmp_path / "a")]), other)
