"""python -m dlsrl_jax.experiments: plans, skipping and resuming runs, tables and figures, end to end."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from test_loop_toyenv import shared_env, shared_policy

from configs import experiments as exp_cfg
from configs import train as config_lib
from dlsrl_jax import driver
from dlsrl_jax import io as io_lib
from dlsrl_jax.experiments import cli, outputs, runner
from dlsrl_jax.experiments import lock as lock_lib
from dlsrl_jax.experiments import plan as plan_lib

# A scale whose runs are test_loop's tiny_config (same compiled programs): 3 intervals of 32 env steps.
TINY = exp_cfg.Scale(
    "tiny",
    "cpu",
    seeds=2,
    agents_per_program=1,
    budget_fractions=(0.5, 1.0),
    overrides=(
        ("steps", 96),
        ("eval_every", 32),
        ("eval_episodes", 6),
        ("selection_episodes", 4),
        ("num_envs", 4),
        ("utd", 2),
        ("batch_size", 8),
        ("buffer_size", 256),
        ("initial_rollout_iterations", 2),
        ("hidden_width", 16),
        ("hidden_layers", 1),
        ("mapper_width", 8),
        ("u_dim", 4),
        ("latent_regulariser", "entropy"),
        ("actor_delay_updates", 0),
    ),
)
TOY = runner.Loaders(env=lambda name: shared_env(), policy=lambda cfg: shared_policy())


def _plan(out: pathlib.Path, name="fig4", methods=("base", "dsrl", "dlsrl"), seeds=2):
    return plan_lib.make_plan(
        exp_cfg.EXPERIMENTS[name], TINY, out, envs=("lift_mjx",), methods=list(methods), seeds=seeds, eval_seed=0
    )


def test_plans_group_seeds_and_skip_missing_algorithms(tmp_path):
    fig7 = plan_lib.make_plan(
        exp_cfg.EXPERIMENTS["fig7"],
        exp_cfg.SCALES["cpu"],
        tmp_path,
        envs=("lift_mjx",),
        methods=["base", "dlsrl_lambda"],
        seeds=3,
        eval_seed=0,
    )
    # the lambda grid (4 values) x one seed per program (the cpu scale's one agent per program is
    # at least a seed: a program holds one seed's whole grid)
    assert [r.label for r in fig7] == ["lift_mjx base"] + [f"lift_mjx dlsrl_lambda seed {s}" for s in range(3)]
    # the base policy is evaluated on every seed's episodes: 3 agents
    assert [r.num_agents for r in fig7] == [3, 4, 4, 4] and fig7[1].work == 4 * 80_000
    assert dict(fig7[1].config.sweep)["lambda_inj"] == (0.0, 0.03, 0.06, 0.09)
    gpu = plan_lib.make_plan(
        exp_cfg.EXPERIMENTS["fig7"],
        exp_cfg.SCALES["gpu"],
        tmp_path,
        envs=("can_mjx",),
        methods=["dlsrl_lambda"],
        seeds=5,
        eval_seed=0,
    )
    # the gpu scale's 4 agents per program: one seed's four lambda_inj values each, truncated to
    # what one device session holds
    assert [r.num_agents for r in gpu] == [4] * 5 and gpu[0].config.num_envs == 50
    assert gpu[0].config.steps == exp_cfg.GPU_SESSION_STEPS and gpu[0].work == 4 * exp_cfg.GPU_SESSION_STEPS
    assert plan_lib.seed_groups(5, 1, 2) == [(0, 1), (2, 3), (4,)]
    ok, missing = plan_lib.available_methods(exp_cfg.EXPERIMENTS["fig4"])
    assert ok == ["base", "dsrl", "dlsrl", "jsrl", "dppo"] and missing == []  # train.py has them all
    assert all(r.config.eval_seed == 0 and r.config.checkpoints for r in fig7)
    # the time left: every agent's env steps at the program rate, plus one evaluation per base agent
    lift_rate = dict(exp_cfg.SCALES["cpu"].reference_steps_per_second)["lift_mjx"]
    lift_eval = dict(exp_cfg.SCALES["cpu"].reference_eval_seconds)["lift_mjx"]
    cpu = exp_cfg.SCALES["cpu"]
    assert runner.expected_seconds(fig7, cpu) == pytest.approx(3 * lift_eval + 3 * 4 * 80_000 / lift_rate)
    _fake_run(fig7[1], done=True)
    assert runner.expected_seconds(fig7, cpu) == pytest.approx(3 * lift_eval + 2 * 4 * 80_000 / lift_rate)
    no_eval_times = dataclasses.replace(cpu, reference_eval_seconds=())
    assert runner.expected_seconds(fig7, no_eval_times) is None  # a base run left, of unknown cost
    _fake_run(fig7[0], done=True)  # a finished base run costs nothing more
    assert runner.expected_seconds(fig7, cpu) == pytest.approx(2 * 4 * 80_000 / lift_rate)
    assert runner.expected_seconds(fig7, no_eval_times) == pytest.approx(2 * 4 * 80_000 / lift_rate)


def test_departures_add_one_earlier_departure_each(tmp_path):
    """Each departures arm is the authors' settings (the cpu preset) with its named fields changed, nothing else."""
    cpu = exp_cfg.SCALES["cpu"]
    experiment = exp_cfg.EXPERIMENTS["departures"]
    plan = {
        r.method: r.config
        for r in plan_lib.make_plan(
            experiment, cpu, tmp_path, envs=("lift_mjx",), methods=list(experiment.methods), seeds=3, eval_seed=0
        )
    }
    faithful = plan["dlsrl"]
    assert faithful.steps == 80_000 and faithful.eval_every == 20_000  # the whole budget, not 40k
    assert (faithful.adapter, faithful.latent_regulariser, faithful.tau, faithful.actor_delay_updates) == (
        "published",
        "entropy",
        0.005,
        0,
    )
    # the cpu preset as train.py resolves it (the schedule counted from the first update)
    assert faithful == config_lib.resolve(
        "lift_mjx", "cpu", algo="dlsrl", seed=faithful.seed, out=faithful.out, checkpoints=True
    )
    # cpu_start: the same with the schedule's count from step 0, as its committed runs were made
    start = plan_lib.make_plan(
        experiment, exp_cfg.SCALES["cpu_start"], tmp_path, envs=("lift_mjx",), methods=["dlsrl"], seeds=1, eval_seed=0
    )[0].config
    assert start == config_lib.resolve(
        "lift_mjx", "cpu", algo="dlsrl", seed=0, out=start.out, checkpoints=True, adapter_schedule_origin="start"
    )
    assert (start.adapter_warmup, start.adapter_ramp, faithful.adapter_warmup, faithful.adapter_ramp) == (
        128,
        959,
        476,
        3570,
    )
    added = {
        "dlsrl_prior_kl": {"latent_regulariser": "prior_kl", "target_kl": 1.2},
        "dlsrl_tau_0.05": {"tau": 0.05},
        "dlsrl_critic_warmup": {"actor_delay_updates": 1000},
        "dlsrl_plain_tanh": {"adapter": "plain", "mapper_bound": "tanh", "lambda_inj": 0.005},
    }
    for name, fields in added.items():
        changed = {
            f.name: getattr(plan[name], f.name)
            for f in dataclasses.fields(faithful)
            if getattr(plan[name], f.name) != getattr(faithful, f.name) and f.name != "out"
        }
        assert changed == fields, name
    # the earlier study runs on the earlier preset, at its 40k budget
    plain = {
        r.method: r.config
        for r in plan_lib.make_plan(
            exp_cfg.EXPERIMENTS["departures_plain"],
            exp_cfg.SCALES["cpu_plain"],
            tmp_path,
            envs=("lift_mjx",),
            methods=["dlsrl", "dlsrl_tau"],
            seeds=3,
            eval_seed=0,
        )
    }
    assert plain["dlsrl"].steps == 40_000 and plain["dlsrl"].adapter == "plain" and plain["dlsrl"].tau == 0.05
    assert plain["dlsrl_tau"].tau == 0.005


ROOT = pathlib.Path(__file__).resolve().parents[1]


def _committed_experiment_folders() -> list[tuple[pathlib.Path, exp_cfg.Experiment, exp_cfg.Scale]]:
    """results/<experiment>-<scale> folders of the committed runs, with their experiment and scale."""
    found = []
    for folder in sorted((ROOT / "results").glob("*-*")):
        name, _, scale = folder.name.partition("-")
        if folder.is_dir() and name in exp_cfg.EXPERIMENTS and scale in exp_cfg.SCALES:
            found.append((folder, exp_cfg.EXPERIMENTS[name], exp_cfg.SCALES[scale]))
    return found


@pytest.mark.skipif(not _committed_experiment_folders(), reason="no committed experiment runs")
def test_committed_runs_are_the_runs_their_experiments_plan():
    """Every committed run folder of an experiment stands for the config its command plans now, so
    the command still skips, resumes and reports it (a change of a scale's settings would orphan it)."""
    checked = 0
    for folder, experiment, scale in _committed_experiment_folders():
        envs = tuple(sorted(p.name for p in folder.iterdir() if p.is_dir()))
        methods, _ = plan_lib.available_methods(experiment)
        plan = plan_lib.make_plan(experiment, scale, folder, envs=envs, methods=methods, seeds=scale.seeds, eval_seed=0)
        for run in plan:
            if (run.directory / "config.json").exists():
                saved = io_lib.read_json(run.directory / "config.json").get("identity")
                assert driver.identity_matches(saved, run.config), run.directory
                checked += 1
    assert checked > 0


def test_plans_keep_the_seed_groups_already_on_disk(tmp_path):
    """A task run one seed per program is resumed and reported as such by a command with another grouping."""
    one_per_program = plan_lib.make_plan(
        exp_cfg.EXPERIMENTS["fig4"],
        TINY,
        tmp_path,
        envs=("lift_mjx",),
        methods=["dsrl"],
        seeds=3,
        eval_seed=0,
        agents_per_program=1,
    )
    assert [r.seeds for r in one_per_program] == [(0,), (1,), (2,)]
    _fake_run(one_per_program[0], done=True)
    _fake_run(one_per_program[2], done=False)
    # seeds 0 and 2 keep their folders; seed 1, on no disk yet, is grouped by this command's 4 per program
    later = plan_lib.make_plan(
        exp_cfg.EXPERIMENTS["fig4"],
        TINY,
        tmp_path,
        envs=("lift_mjx",),
        methods=["dsrl"],
        seeds=3,
        eval_seed=0,
        agents_per_program=4,
    )
    assert [r.seeds for r in later] == [(0,), (1,), (2,)]
    assert [plan_lib.run_status(r) for r in later] == ["done", "fresh", "fresh"]
    assert plan_lib.seed_groups(5, 1, 4, skip=frozenset({2})) == [(0, 1), (3, 4)]
    (tmp_path / "lift_mjx" / "dsrl" / "seeds=0-1").mkdir()
    (tmp_path / "lift_mjx" / "dsrl" / "seeds=0-1" / "config.json").write_text("{}")
    with pytest.raises(plan_lib.ExperimentMismatchError, match="overlapping seed groups"):
        plan_lib.make_plan(
            exp_cfg.EXPERIMENTS["fig4"], TINY, tmp_path, envs=("lift_mjx",), methods=["dsrl"], seeds=3, eval_seed=0
        )


def _fake_run(run: plan_lib.PlannedRun, done: bool, identity_of=None):
    run.directory.mkdir(parents=True, exist_ok=True)
    io_lib.write_json(run.directory / "config.json", {"identity": driver.config_identity(identity_of or run.config)})
    if done:
        plan_lib.mark_done(run, 1.0)


def test_resume_logic_skips_finished_runs(tmp_path):
    plan = _plan(tmp_path)
    _fake_run(plan[0], done=True)
    _fake_run(plan[1], done=False)
    (plan[1].directory / "checkpoints" / "latest").mkdir(parents=True)
    (plan[1].directory / "metrics.jsonl").write_text("")
    (plan[2].directory / "seed=0").mkdir(parents=True)  # stopped before its first checkpoint
    (plan[3].directory / "checkpoints" / "latest").mkdir(parents=True)  # a checkpoint whose metrics are gone
    assert [plan_lib.run_status(r) for r in plan[:4]] == ["done", "resume", "fresh", "fresh"]
    for r in plan[2:4]:
        plan_lib.clear_unfinished(r)
        assert not r.directory.exists()
    with pytest.raises(ValueError, match="not cleared"):
        plan_lib.clear_unfinished(plan[1])
    # a finished run of other settings is refused, not silently reused
    other = _plan(tmp_path / "b")
    _fake_run(other[1], done=True, identity_of=dataclasses.replace(other[1].config, utd=5))
    with pytest.raises(plan_lib.ExperimentMismatchError, match="other settings"):
        plan_lib.run_status(other[1])

    def never(*_):
        raise AssertionError("a finished run was loaded again")

    finished = _plan(tmp_path / "c")
    for r in finished:
        _fake_run(r, done=True)
    outcome = runner.run_plan(finished, runner.Loaders(env=never, policy=never), progress=False)
    assert set(outcome.values()) == {"skipped"}


def test_a_run_another_live_process_holds_is_left_to_it(tmp_path):
    """Two experiment commands side by side: the second skips the run the first one holds."""
    plan = _plan(tmp_path, methods=("dsrl",), seeds=1)
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        assert lock_lib.acquire(plan[0].directory)  # nobody held it
        lock_lib.release(plan[0].directory)
        # the other process's lock, as its own acquire() writes it
        lock_lib.lock_path(plan[0].directory).write_text(json.dumps(lock_lib.record_of(other.pid)))

        def never(*_):
            raise AssertionError("a run held by another process was started here too")

        outcome = runner.run_plan(plan, runner.Loaders(env=never, policy=never), progress=False, log=lambda _: None)
        assert outcome == {plan[0].label: "busy"} and not plan[0].directory.exists()
        assert lock_lib.holder(plan[0].directory)["pid"] == other.pid
    finally:
        other.kill()
        other.wait()
    # the holder is gone: its lock is stale, taken over, and dropped again when the run ends
    assert lock_lib.holder(plan[0].directory) is None
    assert lock_lib.acquire(plan[0].directory)
    assert lock_lib.holder(plan[0].directory)["pid"] == os.getpid()
    lock_lib.release(plan[0].directory)
    assert not lock_lib.lock_path(plan[0].directory).exists()


def _write_synthetic(
    run: plan_lib.PlannedRun,
    success_by_step: dict[int, float],
    episodes: int = 10,
    selection_by_step: dict[int, float] | None = None,
    done: bool = True,
):
    """metrics.jsonl of every agent of a run: the first k of the episodes succeed (k = rate x episodes)."""
    _fake_run(run, done=done)
    for agent in driver.enumerate_agents(run.config, run.directory):
        for steps, rate in success_by_step.items():
            k = int(round(rate * episodes))
            row = dict(
                env_steps=steps,
                reporting_success=[1] * k + [0] * (episodes - k),
                reporting_length=[50] * k + [300] * (episodes - k),
                success_rate=k / episodes,
            )
            if selection_by_step is not None:
                j = int(round(selection_by_step[steps] * 5))
                row["selection_success"] = [1] * j + [0] * (5 - j)
            io_lib.append_metrics(agent.directory / "metrics.jsonl", row)


def test_tables_and_figure_from_synthetic_metrics(tmp_path):
    plan = _plan(tmp_path)
    base, dsrl, dlsrl = plan[0], plan[1:3], plan[3:5]
    _write_synthetic(base, {0: 0.4})
    for r in dsrl:
        _write_synthetic(r, {0: 0.4, 32: 0.4, 64: 0.6, 96: 0.8})
    for r in dlsrl:
        _write_synthetic(r, {0: 0.4, 32: 0.8, 64: 0.8, 96: 0.8})
    paths = outputs.write_outputs(exp_cfg.EXPERIMENTS["fig4"], TINY, plan, tmp_path, eval_seed=0)
    summary = json.loads(paths["summary"].read_text())
    arms = {a["label"]: a for a in summary["arms"]}
    assert summary["budgets"]["lift_mjx"] == [48.0, 96.0]
    assert arms["dlsrl"]["at_budget"]["48"]["value"] == pytest.approx(0.8)  # linear between 32 and 64
    assert arms["dsrl"]["at_budget"]["48"]["value"] == pytest.approx(0.5)
    # AUC over [0, 96]: dlsrl (0.4+0.8)/2/3 + 0.8 * 2/3, dsrl (0.4 + 0.5 + 0.7) / 3
    assert arms["dlsrl"]["auc"]["value"] == pytest.approx(0.2 + 0.8 * 2 / 3)
    assert arms["dsrl"]["auc"]["value"] == pytest.approx(1.6 / 3)
    assert arms["base"]["auc"]["value"] == pytest.approx(0.4)  # a frozen policy is a constant curve
    assert arms["dlsrl"]["length_successful"]["value"] == 50.0
    assert arms["dlsrl"]["success"]["per_seed"] == [0.8, 0.8] and arms["dlsrl"]["seeds"] == [0, 1]
    comp = {(c["arm"], c["reference"]): c for c in summary["comparisons"]}
    value, low, high = comp[("dlsrl", "dsrl")]["auc"]
    assert value == pytest.approx(0.2 + 0.8 * 2 / 3 - 1.6 / 3) and low <= value <= high
    table = paths["table"].read_text()
    assert "| dlsrl | 2 x 10 | 80.0 [" in table and "success at 48" in table and "dlsrl vs dsrl" in table
    assert paths["figure"].stat().st_size > 5000


def test_table_header_names_the_devices_the_runs_recorded(tmp_path):
    """A table redrawn on one machine from runs made on another names the runs' machine."""
    plan = _plan(tmp_path)
    _write_synthetic(plan[0], {0: 0.4})
    for r, kind in [(plan[1], "NVIDIA H100 80GB HBM3"), (plan[3], "cpu")]:
        _write_synthetic(r, {0: 0.4, 96: 0.8})
        cfg = io_lib.read_json(r.directory / "config.json")
        cfg.update(
            backend="gpu" if kind != "cpu" else "cpu", versions=[dict(device_kind=kind, cpu="AMD EPYC", jax="0.11.2")]
        )
        io_lib.write_json(r.directory / "config.json", cfg)
    table = outputs.write_outputs(exp_cfg.EXPERIMENTS["fig4"], TINY, plan[:2], tmp_path / "g", eval_seed=0)["table"]
    assert "Machine: NVIDIA H100 80GB HBM3, jax 0.11.2 gpu;" in table.read_text()
    both = outputs.write_outputs(exp_cfg.EXPERIMENTS["fig4"], TINY, plan, tmp_path / "b", eval_seed=0)["table"]
    assert "NVIDIA H100 80GB HBM3, jax 0.11.2 gpu; AMD EPYC CPU, jax 0.11.2 cpu;" in both.read_text()


def test_selection_table_of_departures_reads_the_selection_episodes(tmp_path):
    """The choice of a setting reads selection success, which the reporting numbers do not decide."""
    plan = _plan(tmp_path, name="departures", methods=("base", "dlsrl", "dlsrl_tau_0.05"), seeds=1)
    _write_synthetic(plan[0], {0: 0.4}, selection_by_step={0: 0.4})
    _write_synthetic(plan[1], {0: 0.4, 96: 0.6}, selection_by_step={0: 0.4, 96: 0.8})
    _write_synthetic(plan[2], {0: 0.4, 96: 0.9}, selection_by_step={0: 0.4, 96: 0.4})  # better reporting
    paths = outputs.write_outputs(exp_cfg.EXPERIMENTS["departures"], TINY, plan, tmp_path, eval_seed=0)
    summary = json.loads(paths["summary"].read_text())
    arms = {a["label"]: a for a in summary["arms"]}
    assert arms["dlsrl"]["selection_at_last_budget"]["value"] == pytest.approx(0.8)
    assert arms["dlsrl_tau_0.05"]["selection_at_last_budget"]["per_seed"] == [pytest.approx(0.4)]
    comp = {c["arm"]: c for c in summary["comparisons"]}["dlsrl_tau_0.05"]
    assert comp["selection_at_last_budget"][0] == pytest.approx(-0.4)
    assert comp["success_at_last_budget"][0] == pytest.approx(0.3)
    table = paths["table"].read_text()
    assert "| dlsrl_tau_0.05 | 40.0 [" in table and "-40.0 [" in table and table.rstrip().endswith("| yes |")
    fig4 = outputs.write_outputs(exp_cfg.EXPERIMENTS["fig4"], TINY, plan[:2], tmp_path / "f", eval_seed=0)
    assert "selection success" not in fig4["table"].read_text()  # only experiments that choose settings


def test_lengths_table_of_table1(tmp_path):
    plan = _plan(tmp_path, name="table1", seeds=1)
    _write_synthetic(plan[0], {0: 0.2})
    _write_synthetic(plan[1], {0: 0.2, 96: 0.5})
    _write_synthetic(plan[2], {0: 0.2, 96: 0.5})
    paths = outputs.write_outputs(exp_cfg.EXPERIMENTS["table1"], TINY, plan, tmp_path, eval_seed=0)
    table = paths["table"].read_text()
    assert "mean length, successful episodes" in table and "| dsrl | 1 x 10 | 96 | 50.0 [" in table
    comp = json.loads(paths["summary"].read_text())["comparisons"][0]
    assert comp["length_reduction"][0] == pytest.approx(0.0) and comp["final_success"][0] == 0.0


def test_lengths_compared_only_once_both_arms_reach_the_last_budget(tmp_path):
    """A DLSRL run still at its first evaluation is not set against DSRL's last one."""
    plan = _plan(tmp_path, name="table1", seeds=1)
    _write_synthetic(plan[0], {0: 0.2})
    _write_synthetic(plan[1], {0: 0.2, 96: 0.5})
    _write_synthetic(plan[2], {0: 0.2}, done=False)
    paths = outputs.write_outputs(exp_cfg.EXPERIMENTS["table1"], TINY, plan, tmp_path, eval_seed=0)
    comp = json.loads(paths["summary"].read_text())["comparisons"][0]
    assert comp["final_success"] is None and comp["length_reduction"] is None
    assert "| dlsrl vs dsrl | not reached | not reached | not reached |" in paths["table"].read_text()


@pytest.fixture
def tiny_scale(monkeypatch):
    monkeypatch.setitem(exp_cfg.SCALES, "tiny", TINY)


def test_experiment_end_to_end_on_the_toy_task(tiny_scale, tmp_path, capsys):
    """fig4's base and dlsrl at 2 seeds (test_loop's compiled programs): runs and outputs; a run
    stopped mid-way continues when the command is given again; a finished experiment runs nothing."""
    out = tmp_path / "fig4"
    argv = ["fig4", "--scale=tiny", "--env=lift_mjx", "--methods=base,dlsrl", f"--out={out}", "--no-progress"]
    plan = cli.make_plan(cli.setup_from_args(cli.build_parser().parse_args(argv)))
    # stop the dlsrl seed-1 run after one interval, as a killed process would
    driver.run_training(
        dataclasses.replace(plan[-1].config, resume=False),
        shared_env(),
        shared_policy(),
        plan[-1].directory,
        progress=False,
        stop_after_intervals=1,
    )
    assert cli.main(argv, loaders=TOY) == 0
    printed = capsys.readouterr().out
    assert "dlsrl seed 1: resumed" in printed and "dlsrl seed 0: ran" in printed
    # without the bar, one line per evaluation (the resumed run's from where it stopped)
    assert [f"seed 0: {s} of 96 env steps per agent" in printed for s in (32, 64, 96)] == [True] * 3
    assert "seed 1: 32 of 96" not in printed and "seed 1: 64 of 96" in printed
    firsts: dict[int, set] = {}
    for r in plan:
        assert (r.directory / plan_lib.DONE_FILE).exists()
        for agent in driver.enumerate_agents(r.config, r.directory):
            rows = io_lib.read_metrics(agent.directory / "metrics.jsonl")
            assert [x["env_steps"] for x in rows] == ([0] if r.config.algo == "base" else [0, 32, 64, 96])
            firsts.setdefault(agent.seed, set()).add(tuple(rows[0]["reporting_length"]))
    assert (out / "fig4.png").exists() and (out / ".gitignore").read_text() == "checkpoints/\n*.lock\n"
    table = (out / "fig4.md").read_text()
    assert "## lift_mjx" in table and "| dlsrl | 2 x 6 |" in table and "running" not in table
    manifest = json.loads((out / "experiment.json").read_text())
    assert manifest["methods"] == ["base", "dlsrl"] and len(manifest["runs"]) == 3
    # the base run's seed k and the trained seed k's first row: the same reporting episodes,
    # episode by episode (the base policy on seed k's episodes)
    assert sorted(firsts) == [0, 1] and all(len(v) == 1 for v in firsts.values())
    before = (out / "summary.json").read_text()
    assert cli.main(argv, loaders=runner.Loaders(env=None, policy=None)) == 0  # all done: nothing loaded
    assert ": ran" not in capsys.readouterr().out and (out / "summary.json").read_text() == before
    # a command on part of the experiment (as a second one beside the first) keeps the whole plan
    assert cli.main(argv[:3] + ["--methods=base"] + argv[4:], loaders=runner.Loaders(env=None, policy=None)) == 0
    assert json.loads((out / "experiment.json").read_text())["methods"] == ["base", "dlsrl"]


def _manifest(experiment="fig4", methods=("base",), seeds=3, argv=("fig4",), eval_seed=0) -> dict:
    runs = [
        {"label": f"lift_mjx {m} seed {s}", "dir": f"lift_mjx/{m}/seeds={s}-{s}"} for m in methods for s in range(seeds)
    ]
    return {
        "experiment": experiment,
        "scale": "cpu",
        "eval_seed": eval_seed,
        "envs": ["lift_mjx"],
        "methods": list(methods),
        "methods_not_available": [],
        "seeds": seeds,
        "commands": [list(argv)],
        "runs": runs,
    }


def test_a_later_command_adds_its_runs_and_command_to_the_plan():
    """experiment.json records every command that wrote into the folder: a method added by a
    second command joins the first's runs, instead of replacing the record of them."""
    first = _manifest(methods=("base", "dsrl"), argv=("fig4", "--methods=base,dsrl"))
    second = _manifest(methods=("dlsrl",), seeds=4, argv=("fig4", "--methods=dlsrl", "--seeds=4"))
    merged = cli.merged_manifest(first, second)
    assert merged["methods"] == ["base", "dsrl", "dlsrl"] and merged["seeds"] == 4
    assert len(merged["runs"]) == 3 + 3 + 4 and merged["commands"] == first["commands"] + second["commands"]
    assert cli.merged_manifest(merged, second) == merged  # the same command again changes nothing
    # a record written before commands were kept (one "argv") keeps that command first
    legacy = {k: v for k, v in first.items() if k != "commands"} | {"argv": ["fig4", "--methods=base,dsrl"]}
    assert cli.merged_manifest(legacy, second)["commands"] == first["commands"] + second["commands"]


@pytest.mark.parametrize("change", [{"experiment": "fig7"}, {"eval_seed": 1}])
def test_a_plan_of_another_experiment_or_eval_seed_replaces_the_record(change):
    """Runs of another experiment or on other reporting episodes are not one table: the new plan wins."""
    new = _manifest(methods=("dlsrl",)) | change
    assert cli.merged_manifest(_manifest(methods=("base",)), new) == new


def test_a_time_limit_stops_at_an_evaluation_and_the_same_command_continues(tiny_scale, tmp_path, capsys):
    """--time-limit: the run in progress stops after the interval that passes the limit (its first
    always runs), stays resumable and is not marked done, no later run starts; the same command
    without a limit continues it to the same rows an uninterrupted run writes."""
    out = tmp_path / "fig4"
    argv = ["fig4", "--scale=tiny", "--env=lift_mjx", "--methods=base,dlsrl", f"--out={out}", "--no-progress"]
    assert cli.main(argv + ["--time-limit=0.001"], loaders=TOY) == 0
    printed = capsys.readouterr().out
    assert "dlsrl seed 0: stopped at its last evaluation before the time limit" in printed
    assert "dlsrl seed 1" not in printed.split("stopped at its last evaluation")[-1]
    plan = cli.make_plan(cli.setup_from_args(cli.build_parser().parse_args(argv)))
    seed0, seed1 = plan[1], plan[2]
    assert plan_lib.run_status(seed0) == "resume" and not (seed0.directory / plan_lib.DONE_FILE).exists()
    assert not seed1.directory.exists()
    (agent,) = driver.enumerate_agents(seed0.config, seed0.directory)
    assert [r["env_steps"] for r in io_lib.read_metrics(agent.directory / "metrics.jsonl")] == [0, 32]
    assert cli.main(argv, loaders=TOY) == 0
    assert "dlsrl seed 0: resumed" in capsys.readouterr().out
    for run in plan[1:]:
        assert plan_lib.run_status(run) == "done"
        (agent,) = driver.enumerate_agents(run.config, run.directory)
        assert [r["env_steps"] for r in io_lib.read_metrics(agent.directory / "metrics.jsonl")] == [0, 32, 64, 96]


def test_bad_commands_are_clear_errors(capsys):
    for argv, message in (
        (
            ["fig5"],
            "unknown experiment 'fig5'; allowed: ['departures', 'departures_plain', 'fig4', 'fig6', 'fig7', 'table1']",
        ),
        (
            ["departures", "--scale=gpu"],
            "departures does not run at --scale=gpu; allowed: ['cpu', 'cpu_start', 'smoke']",
        ),
        (["fig4", "--scale=tpu"], "unknown scale 'tpu'"),
        (["fig4", "--seeds=0"], "--seeds=0 is out of range: allowed [1, 100]"),
        (["fig4", "--env=kitchen"], "unknown task (--env) 'kitchen'"),
        (["fig6", "--methods=dsrl"], "'dsrl' is not a method of fig6"),
    ):
        with pytest.raises(SystemExit) as e:
            cli.main(argv + ["--plan"])
        assert e.value.code == 2 and message in capsys.readouterr().err


def test_compile_cache_choice(tmp_path):
    """--compile-cache: 'auto' keeps a configured cache, a folder is used, 'none' leaves XLA's alone."""
    import jax

    configured = jax.config.jax_compilation_cache_dir
    assert configured  # the test run's (conftest)
    try:
        assert cli.use_compile_cache("none") is None and jax.config.jax_compilation_cache_dir == configured
        assert cli.use_compile_cache("auto") == pathlib.Path(configured)
        assert jax.config.jax_compilation_cache_dir == configured
        assert cli.use_compile_cache(str(tmp_path / "xla")) == tmp_path / "xla"
        assert (tmp_path / "xla").is_dir() and jax.config.jax_compilation_cache_dir == str(tmp_path / "xla")
        (tmp_path / "file").write_text("")
        with pytest.raises(ValueError, match="not a folder; allowed: 'auto', 'none' or a folder"):
            cli.use_compile_cache(str(tmp_path / "file"))
    finally:
        jax.config.update("jax_compilation_cache_dir", configured)


def test_compile_cache_counts_hits_and_misses():
    """A run's phase lines say whether its programs came from the compile cache (first: miss, then hit)."""
    import time

    import jax
    import jax.numpy as jnp

    from dlsrl_jax import compile_cache

    unique = float(time.time_ns() % 1_000_003)  # a program no earlier test run has cached
    min_seconds = jax.config.jax_persistent_cache_min_compile_time_secs
    try:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        x = jax.block_until_ready(jnp.ones(3))
        before = compile_cache.compile_cache_use()
        for _ in range(2):  # two function objects: the second one misses jit's own cache, not XLA's
            jax.block_until_ready(jax.jit(lambda v: jnp.sin(v) * unique)(x))
        assert compile_cache.describe_cache_since(before) == "compile cache: 1 hit, 1 miss"
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_seconds)


@pytest.mark.slow
def test_smoke_scale_on_lift(tmp_path):
    """The whole path on the real Lift port and shipped policy, a few hundred env steps (minutes)."""
    out = tmp_path / "smoke"
    argv = ["fig4", "--scale=smoke", "--env=lift_mjx", "--methods=base,dlsrl", f"--out={out}", "--no-progress"]
    assert cli.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    arms = {a["label"]: a for a in summary["arms"]}
    assert set(arms) == {"base", "dlsrl"} and arms["dlsrl"]["steps"] == [0.0, 128.0, 256.0]
    assert np.isfinite(arms["dlsrl"]["auc"]["value"]) and (out / "fig4.png").exists()


def test_figure_title_fits_a_one_panel_figure(tmp_path, monkeypatch):
    """fig6's one-panel figure once cut its title at both edges; the title now wraps inside the figure."""
    import matplotlib.pyplot as plt

    from dlsrl_jax import report

    figures = []
    monkeypatch.setattr(plt, "close", figures.append)  # keep the figure to measure it
    title = "Fig. 6: representation modulation alone (DLSRL-Rep) on Can (cpu scale)"
    panel = dict(
        title="can_mjx",
        base=0.2,
        curves=[dict(label="dlsrl_rep", steps=[0, 1], mean=[0.2, 0.1], low=[0.1, 0.0], high=[0.3, 0.2], seeds=3)],
    )
    report.plot_experiment([panel], tmp_path / "fig.png", title=title)
    (fig,) = figures
    box = fig._suptitle.get_window_extent(fig.canvas.get_renderer())
    assert 0 <= box.x0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height
    assert fig._suptitle.get_text().replace("\n", " ") == title  # wrapped at spaces, nothing dropped
    monkeypatch.undo()
    plt.close(fig)
