"""Sweeps: a grid of float hyperparameters x seeds trained as one vmapped program."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from test_loop_toyenv import shared_env, shared_policy, tiny_config

from configs.train import TrainConfig, parse_sweep
from dlsrl_jax import driver
from dlsrl_jax import io as io_lib
from dlsrl_jax import loop as loop_lib


def test_grid_of_settings_and_seeds():
    cfg = tiny_config(sweep=parse_sweep(["lambda_inj=0,0.03,0.06,0.09"]), seeds=3, seed=5)
    runs = driver.enumerate_agents(cfg, pathlib.Path("out"))
    assert len(runs) == 12
    assert [r.seed for r in runs[:3]] == [5, 6, 7]
    assert sorted({r.hparams["lambda_inj"] for r in runs}) == [0.0, 0.03, 0.06, 0.09]
    assert len({r.directory for r in runs}) == 12 and all(r.directory.parent == pathlib.Path("out") for r in runs)
    assert runs[4].name == "lambda_inj=0.03_seed=6"
    # other hyperparameters keep the config's value
    assert all(r.hparams["tau"] == cfg.tau for r in runs)
    grid = driver.enumerate_agents(
        tiny_config(sweep=parse_sweep(["lambda_inj=0,0.06", "tau=0.01,0.02"])), pathlib.Path("o")
    )
    assert {(r.hparams["lambda_inj"], r.hparams["tau"]) for r in grid} == {
        (0.0, 0.01),
        (0.0, 0.02),
        (0.06, 0.01),
        (0.06, 0.02),
    }
    single = driver.enumerate_agents(tiny_config(), pathlib.Path("o"))
    assert len(single) == 1 and single[0].directory == pathlib.Path("o")


def test_bad_sweep_specs_are_clear_errors():
    with pytest.raises(ValueError, match="not a sweepable"):
        parse_sweep(["num_envs=1,2"])
    with pytest.raises(ValueError, match="NAME=V1"):
        parse_sweep(["lambda_inj"])
    with pytest.raises(ValueError, match="numbers"):
        parse_sweep(["lambda_inj=a,b"])
    with pytest.raises(ValueError, match="out of range"):
        tiny_config(sweep=parse_sweep(["lambda_inj=0,2"]))
    # two agents of one setting and seed would write one folder, every metrics row twice
    with pytest.raises(ValueError, match="--sweep tau: the value 0.01 is given twice; give each value once"):
        tiny_config(sweep=parse_sweep(["lambda_inj=0,0.1", "tau=0.01,0.02,0.01"]))


@pytest.fixture(scope="module")
def lambda_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    cfg = tiny_config(sweep=parse_sweep(["lambda_inj=0,0.5"]), seeds=2, checkpoints=False)
    programs = loop_lib.cached_programs(cfg, shared_env(), shared_policy())
    # the program may already hold the 1-agent compile of another test file: count what is added
    before = {"train_interval": programs.train_interval._cache_size(), "evaluate": programs.evaluate._cache_size()}
    result = driver.run_training(cfg, shared_env(), shared_policy(), out, progress=False)
    return out, cfg, result, before


def test_sweep_trains_all_agents_in_one_program(lambda_sweep):
    out, cfg, result, before = lambda_sweep
    assert len(result.agents) == 4
    # exactly one compile of each program for the 4-agent sweep: not one per agent, nor per interval
    assert {k: v - before[k] for k, v in result.compile_counts.items()} == {"train_interval": 1, "evaluate": 1}
    for a in result.agents:
        rows = io_lib.read_metrics(a.directory / "metrics.jsonl")
        assert [r["env_steps"] for r in rows] == [0, 32, 64, 96]
        assert (a.directory / "success.png").exists()
        saved = json.loads((a.directory / "config.json").read_text())
        assert saved["hparams"]["lambda_inj"] == a.hparams["lambda_inj"] and saved["seed"] == a.seed
    assert (out / "sweep_success.png").stat().st_size > 1000
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == {"lambda_inj=0", "lambda_inj=0.5"}
    assert len(summary["lambda_inj=0"]["final_success"]) == 2
    # each agent's folder says what it achieved; the root lists every agent's closing line
    for a in result.agents:
        own = json.loads((a.directory / "summary.json").read_text())
        assert own["run"] == a.name and own["final"]["env_steps"] == 96 and not own["best_saved"]
    root = (out / "summary.md").read_text()
    assert "4 agents" in root and all(f"- {a.name}: base" in root for a in result.agents)
    mean = summary["lambda_inj=0.5"]["success_mean"]
    finals = [result.rows[a.name] for a in result.agents if a.hparams["lambda_inj"] == 0.5]
    np.testing.assert_allclose(mean, np.mean([[r["success_rate"] for r in rows] for rows in finals], axis=0))


def test_sweep_agents_follow_their_own_hyperparameters_and_seeds(lambda_sweep):
    _, _, result, _ = lambda_sweep
    by = {(a.hparams["lambda_inj"], a.seed): result.rows[a.name] for a in result.agents}
    # the base-policy row is the same for every setting of one seed (that seed's episodes,
    # episode by episode, dlsrl_jax/episodes.py); the other seed is scored on other episodes
    base = {key: (r[0]["reporting_success"], r[0]["reporting_length"]) for key, r in by.items()}
    seeds = sorted({seed for _, seed in base})
    for seed in seeds:
        assert len({str(b) for (_, s), b in base.items() if s == seed}) == 1
    assert len({str(base[(0.0, s)]) for s in seeds}) == len(seeds)
    # lambda_inj = 0 injects nothing: its adapter modulation is exactly 0; lambda 0.5 acts
    assert by[(0.0, 0)][-1]["delta_abs"] == 0.0 and by[(0.5, 0)][-1]["delta_abs"] > 0.0
    # the two seeds of one setting are different agents
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
    assert strip(by[(0.5, 0)]) != strip(by[(0.5, 1)])


def test_identity_ignores_the_u_branch_only_where_there_is_none():
    """A preset's lambda_inj change orphans no base or DSRL run, but does tell DLSRL runs apart."""
    for algo in ("base", "dsrl", "jsrl"):
        old, new = TrainConfig(algo=algo, lambda_inj=0.03), TrainConfig(algo=algo, lambda_inj=0.005)
        assert "lambda_inj" not in driver.config_identity(new)
        saved_before = {**driver.config_identity(old), "lambda_inj": 0.03}  # as saved before the change
        assert driver.identity_matches(saved_before, new)
        assert not driver.identity_matches({**saved_before, "utd": 99}, new)
    old, new = TrainConfig(algo="dlsrl", lambda_inj=0.03), TrainConfig(algo="dlsrl", lambda_inj=0.005)
    assert driver.identity_matches(driver.config_identity(new), new)
    assert not driver.identity_matches(driver.config_identity(old), new)
    assert not driver.identity_matches(None, new)
