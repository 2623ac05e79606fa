"""End-to-end training runs on the toy task: outputs, reproducibility, resume, no recompilation."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_loop_toyenv import ToyReachEnv, shared_policy, tiny_config

from dlsrl_jax import driver, provenance
from dlsrl_jax import io as io_lib
from dlsrl_jax import loop as loop_lib
from dlsrl_jax.algos.hparams import stack_hparams

INTERVALS = 3  # tiny_config: steps=96, eval_every=32, 4 envs x H=4 -> 2 iterations per interval


# This file's own env object: loop.cached_programs keys on the env's identity, so the training
# programs are built here and the compile counts below are this file's, whatever other files ran
# the toy task's programs before in the same worker (XLA's compile cache still shares them).
FILE_ENV = ToyReachEnv()


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run_a")
    result = driver.run_training(tiny_config(), FILE_ENV, shared_policy(), out, progress=False)
    return out, result


def test_run_writes_its_outputs(first_run):
    out, result = first_run
    rows = io_lib.read_metrics(out / "metrics.jsonl")
    assert len(rows) == 1 + INTERVALS
    assert rows[0]["env_steps"] == 0 and rows[0]["policy"] == "base"
    assert [r["env_steps"] for r in rows] == [0, 32, 64, 96]
    for key in (
        "env_steps",
        "wall_time",
        "success_rate",
        "episode_length",
        "critic_loss",
        "distill_loss",
        "actor_loss",
        "alpha",
        "train_success_rate",
    ):
        assert key in rows[-1]
    for r in rows:
        assert 0.0 <= r["success_rate"] <= 1.0 and 1.0 <= r["episode_length"] <= 12.0
        # per-episode results of the 6 reporting episodes (what intervals are computed from) and
        # the 4 selection episodes apart
        assert len(r["reporting_success"]) == 6 and len(r["reporting_length"]) == 6
        assert r["success_rate"] == pytest.approx(np.mean(r["reporting_success"]))
        assert r["episode_length"] == pytest.approx(np.mean(r["reporting_length"]))
        assert len(r["selection_success"]) == 4
        assert r["selection_success_rate"] == pytest.approx(np.mean(r["selection_success"]))
    # the first interval is all initial random rollouts (2 iterations): no updates yet
    assert rows[1]["updates"] == 0 and rows[2]["updates"] == 2 * 2
    assert np.isfinite(rows[-1]["critic_loss"]) and rows[-1]["critic_loss"] > 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["config"]["algo"] == "dlsrl" and cfg["config"]["num_envs"] == 4
    # the package versions and host that made these numbers (one invocation: one record)
    assert cfg["versions"] == [provenance.record()]
    assert cfg["versions"][0]["jax"] == jax.__version__ and cfg["versions"][0]["cpu"]
    assert (out / "success.png").stat().st_size > 1000
    assert io_lib.checkpoint_exists(out / "checkpoints" / "latest")
    assert io_lib.checkpoint_exists(out / "checkpoints" / "best")
    assert io_lib.read_checkpoint_meta(out / "checkpoints" / "latest")["intervals_done"] == INTERVALS


def test_best_checkpoint_is_chosen_on_the_selection_episodes(first_run):
    out, _ = first_run
    agent_rows = [r for r in io_lib.read_metrics(out / "metrics.jsonl") if r["policy"] == "agent"]
    best = io_lib.read_checkpoint_meta(out / "checkpoints" / "best")
    scores = [r["selection_success_rate"] for r in agent_rows]
    chosen = agent_rows[int(np.argmax(scores))]  # the first evaluation with the highest selection score
    assert best["env_steps"] == chosen["env_steps"] and best["selection_success_rate"] == max(scores)
    assert "success_rate" not in best  # the reporting episodes play no part in it


def test_best_ignores_the_reporting_score(tmp_path):
    """Rows whose reporting and selection scores disagree: the selection score alone decides."""
    agent = driver.AgentRun(name="x", seed=0, hparams={}, setting={}, directory=tmp_path)
    best, params = {"x": -1.0}, {"w": jnp.ones(2)}
    for steps, reporting, selection in ((10, 1.0, 0.2), (20, 0.0, 0.5), (30, 0.9, 0.5)):
        row = {"env_steps": steps, "success_rate": reporting, "selection_success_rate": selection}
        driver._save_if_best(agent, row, params, best)
    meta = io_lib.read_checkpoint_meta(tmp_path / "checkpoints" / "best")
    assert meta["env_steps"] == 20 and best == {"x": 0.5}  # a tie keeps the earlier one
    driver._save_if_best(
        driver.AgentRun("y", 0, {}, {}, tmp_path / "y"), {"env_steps": 5, "success_rate": 1.0}, params, {"y": -1.0}
    )
    assert not io_lib.checkpoint_exists(tmp_path / "y" / "checkpoints" / "best")  # no selection set: none


def test_no_recompilation_after_the_first_interval(first_run):
    _, result = first_run
    assert result.compile_counts == {"train_interval": 1, "evaluate": 1}


def test_same_seed_gives_identical_metrics(first_run, tmp_path):
    out, first = first_run
    again = driver.run_training(tiny_config(), FILE_ENV, shared_policy(), tmp_path, progress=False)
    assert _strip(again.rows["seed=0"]) == _strip(first.rows["seed=0"])
    other = driver.run_training(tiny_config(seed=1), FILE_ENV, shared_policy(), tmp_path / "s1", progress=False)
    assert _strip(other.rows["seed=1"]) != _strip(first.rows["seed=0"])


def test_progress_ticks_move_the_bar_and_change_no_number(first_run, tmp_path, capsys, monkeypatch):
    """With progress shown, the interval program calls back inside each interval and the base
    evaluation after every chunk step; every metric is the same."""
    out, first = first_run
    ticks, ended = [], []
    monkeypatch.setattr(
        loop_lib,
        "set_progress_listener",
        lambda f: loop_lib._PROGRESS_LISTENER.__setitem__(
            0, None if f is None else (lambda it: (ticks.append(it), f(it)))
        ),
    )
    monkeypatch.setattr(
        loop_lib,
        "set_evaluation_listener",
        lambda f: loop_lib._EVALUATION_LISTENER.__setitem__(
            0, None if f is None else (lambda chunk, n, part: (ended.append((chunk, n)), f(chunk, n, part)))
        ),
    )
    shown = driver.run_training(tiny_config(), FILE_ENV, shared_policy(), tmp_path, progress=True)
    assert _strip(shown.rows["seed=0"]) == _strip(first.rows["seed=0"])
    iterations = INTERVALS * loop_lib.cached_programs(tiny_config(), FILE_ENV, shared_policy()).iterations_per_interval
    assert sorted(set(ticks)) == list(range(1, iterations + 1))  # 2 iterations per interval: a tick each
    # every evaluation's bar (the base policy's, then each interval's): its episodes end one chunk
    # step after another, from the first chunk on, until all have
    cfg = tiny_config()
    evaluations = []
    for chunk, n in ended:
        if chunk == 1 and (not evaluations or evaluations[-1][-1][0] != 1):
            evaluations.append([])
        evaluations[-1].append((chunk, n))
    assert len(evaluations) == 1 + INTERVALS
    for calls in evaluations:
        assert [c for c, _ in calls] == sorted(c for c, _ in calls) and calls[0][0] == 1
        assert calls[-1][1] == cfg.eval_episodes + cfg.selection_episodes
    err = capsys.readouterr().err
    assert "evaluating the frozen base policy" in err and "the first interval compiles" in err


def test_resume_continues_exactly(first_run, tmp_path):
    _, first = first_run
    cfg = tiny_config()
    part = driver.run_training(cfg, FILE_ENV, shared_policy(), tmp_path, progress=False, stop_after_intervals=1)
    assert len(part.rows["seed=0"]) == 2
    with pytest.raises(FileExistsError):
        driver.run_training(cfg, FILE_ENV, shared_policy(), tmp_path, progress=False)
    resumed = driver.run_training(
        dataclasses.replace(cfg, resume=True), FILE_ENV, shared_policy(), tmp_path, progress=False
    )
    assert _strip(resumed.rows["seed=0"]) == _strip(first.rows["seed=0"])
    assert _strip(io_lib.read_metrics(tmp_path / "metrics.jsonl")) == _strip(first.rows["seed=0"])
    with pytest.raises(ValueError, match="other settings"):
        driver.run_training(
            dataclasses.replace(cfg, resume=True, utd=3), FILE_ENV, shared_policy(), tmp_path, progress=False
        )
    # a checkpoint whose metrics are gone is refused, not continued into a run missing its first rows
    (tmp_path / "metrics.jsonl").unlink()
    with pytest.raises(driver.run_folder.RunFolderError, match="earlier evaluations are lost"):
        driver.run_training(dataclasses.replace(cfg, resume=True), FILE_ENV, shared_policy(), tmp_path, progress=False)


def test_state_counters_and_buffer(first_run):
    cfg = tiny_config()
    programs = loop_lib.cached_programs(cfg, FILE_ENV, shared_policy())
    hp = stack_hparams([cfg.float_hparams()])
    states = programs.init(loop_lib.agent_keys([0]), hp)
    assert programs.train_interval._cache_size() == 1  # the cached program of first_run is reused
    states, _ = programs.train_interval(states, hp, shared_policy().params)
    states, m = programs.train_interval(states, hp, shared_policy().params)
    assert int(states.iteration[0]) == 4 and int(states.env_steps[0]) == 4 * 4 * 4
    assert int(states.buffer.size[0]) == 4 * 4  # one row per env per iteration
    assert int(states.updates[0]) == 2 * 2  # updates only after the 2 random iterations
    assert int(states.nonfinite_iteration[0]) == -1
    rows = jax.tree.map(lambda x: x[0, :16], states.buffer.data)
    assert bool(jnp.all(rows["discount_steps"] >= 1)) and bool(jnp.all(rows["discount_steps"] <= 4))
    assert bool(jnp.all(rows["reward"] <= 0)) and bool(jnp.all(rows["reward"] >= -4))
    assert float(m["updated_iterations"][0]) == 2.0


def test_nonfinite_losses_are_detected(first_run):
    cfg = tiny_config()
    programs = loop_lib.cached_programs(cfg, FILE_ENV, shared_policy())
    hp = stack_hparams([cfg.float_hparams()])
    states = programs.init(loop_lib.agent_keys([0]), hp)
    states, _ = programs.train_interval(states, hp, shared_policy().params)  # random rollouts only
    poisoned = states.params.replace(q_act=jax.tree.map(lambda x: x * jnp.nan, states.params.q_act))
    states, _ = programs.train_interval(states.replace(params=poisoned), hp, shared_policy().params)
    bad = np.asarray(states.nonfinite_iteration)
    assert bad[0] == 2  # the first iteration with updates
    agents = driver.enumerate_agents(cfg, __import__("pathlib").Path("x"))
    with pytest.raises(driver.NonFiniteLossError, match="iteration 2 \\(env steps 32-48\\)"):
        driver.check_finite(agents, bad, programs.env_steps_per_iteration, None)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["dsrl", "dlsrl"])
def test_learns_on_the_toy_task(tmp_path, algo):
    """Steering a random generator's latents lifts success well above the base policy's."""
    cfg = tiny_config(
        algo=algo,
        steps=6144,
        eval_every=1024,
        eval_episodes=64,
        num_envs=8,
        utd=8,
        batch_size=64,
        hidden_width=64,
        hidden_layers=2,
        buffer_size=8192,
        initial_rollout_iterations=16,
        init_alpha=0.1,
        checkpoints=False,
    )
    rows = driver.run_training(cfg, FILE_ENV, shared_policy(), tmp_path, progress=False).rows["seed=0"]
    base, final = rows[0]["success_rate"], max(r["success_rate"] for r in rows[-2:])
    assert final >= base + 0.2, [r["success_rate"] for r in rows]


def test_checkpoints_round_trip_zero_size_leaves(tmp_path):
    """mjx.Data holds zero-size arrays (e.g. `act`); orbax alone refuses to save them."""
    tree = {"a": jnp.arange(6.0).reshape(2, 3), "empty": jnp.zeros((4, 0)), "k": jnp.array(7, jnp.int32)}
    io_lib.save_replacing(tmp_path / "ck", tree, {"n": 1})
    io_lib.save_replacing(tmp_path / "ck", jax.tree.map(lambda x: x + 1, tree), {"n": 2})  # replaces
    back, meta = io_lib.restore(tmp_path / "ck", tree)
    assert meta == {"n": 2} and back["empty"].shape == (4, 0)
    np.testing.assert_array_equal(np.asarray(back["a"]), np.arange(6.0).reshape(2, 3) + 1)
    assert int(back["k"]) == 8 and back["k"].dtype == jnp.int32
