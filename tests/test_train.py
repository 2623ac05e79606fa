"""train.py: flags, validation before any compilation, the run it makes, configs and presets."""

from __future__ import annotations

import contextlib
import io
import json
import pathlib
import shutil

import pytest
from test_loop_toyenv import shared_env, shared_policy, tiny_config

import train
from configs import presets, tasks
from configs import train as config_lib
from dlsrl_jax import driver, provenance, report, run_summary
from dlsrl_jax import io as io_lib

TINY_FLAGS = [
    "--preset=cpu",
    "--num-envs=4",
    "--utd=2",
    "--batch-size=8",
    "--buffer-size=256",
    "--initial-rollout-iterations=2",
    "--hidden-width=16",
    "--hidden-layers=1",
    "--mapper-width=8",
    "--u-dim=4",
    "--eval-every=32",
    "--eval-episodes=6",
    "--selection-episodes=4",
    "--steps=96",
    "--no-progress",
    # tiny_config()'s adapter schedule: on after 16 online chunk transitions
    "--adapter-warmup=0",
    "--adapter-ramp=16",
]


@pytest.fixture
def nothing_compiles(monkeypatch):
    """Fail the test if train.py gets as far as building an env or a training program."""
    import envs
    from dlsrl_jax import driver

    def boom(*a, **k):
        raise AssertionError("reached compilation")

    monkeypatch.setattr(envs, "make", boom)
    monkeypatch.setattr(driver, "run_training", boom)


def test_help_lists_every_option_with_its_default(capsys):
    with pytest.raises(SystemExit) as e:
        train.main(["--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # undo line wrapping
    for flag in (
        "--env",
        "--algo",
        "--seed",
        "--seeds",
        "--steps",
        "--num-envs",
        "--utd",
        "--lambda-inj",
        "--inject-blocks",
        "--generator",
        "--eval-every",
        "--eval-episodes",
        "--out",
        "--resume",
        "--sweep",
        "--preset",
    ):
        assert flag in text
    assert (
        "lift_mjx: 10000, can_mjx: 5000" in text
        and "--adapter" in text
        and "default: lift_mjx" in text
        and f"gpu: 50, cpu: {presets.PRESETS['cpu']['num_envs']}" in text
    )


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env=kitchen"], "unknown env 'kitchen'"),
        (["--algo=ppo"], "unknown algo 'ppo'"),
        (["--steps=-5"], "steps=-5 is out of range"),
        (["--lambda-inj=1.5"], "lambda_inj=1.5 is out of range"),
        (["--generator=gan"], "unknown generator"),
        (["--preset=tpu"], "unknown preset"),
        (["--num-envs=0"], "num_envs=0 is out of range"),
        (["--inject-blocks=a,b"], "inject-blocks"),
        (["--sweep", "lambda_inj=0,abc"], "numbers"),
        (["--sweep", "batch_size=1,2"], "not a sweepable"),
        (["--mapper-bound=sigmoid"], "invalid choice: 'sigmoid' (choose from 'none', 'tanh')"),
        (["--eval-seed=-1"], "eval_seed=-1 is out of range: allowed [0, 2147483647]"),
        (["--selection-episodes=-2"], "selection_episodes=-2 is out of range: allowed [0, 100000]"),
        (["--eval-episodes=0"], "eval_episodes=0 is out of range"),
        # two agents of one setting and seed would write one folder, every row twice
        (["--sweep", "lambda_inj=0.1,0.1"], "--sweep lambda_inj: the value 0.1 is given twice"),
        (["--sweep", "lambda_inj=0.1,0.10"], "the value 0.1 is given twice"),
        (["--batch-size=512", "--buffer-size=256"], "batch_size=512 is more than the replay buffer holds"),
        # the sweep's values would replace the flag's, yet config.json would record it
        (["--lambda-inj=0.5", "--sweep", "lambda_inj=0,0.1"], "--lambda-inj=0.5 and --sweep lambda_inj=... both"),
        # a prefix of a flag is no flag
        (["--lambda=0.5"], "unrecognized arguments: --lambda=0.5"),
    ],
)
def test_bad_values_are_clear_errors_before_compilation(nothing_compiles, capsys, argv, message):
    with pytest.raises(SystemExit) as e:
        train.main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_missing_base_policy_is_the_generators_clear_error(nothing_compiles, capsys, tmp_path):
    missing = tmp_path / "no_such_policy"
    assert train.main(["--env=lift_mjx", f"--policy-path={missing}"]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "No base-policy checkpoint" in err


def test_inject_blocks_checked_against_the_generator(nothing_compiles, monkeypatch, capsys):
    monkeypatch.setattr(train, "load_base_policy", lambda cfg: shared_policy())
    assert train.main(["--inject-blocks=0,5"]) == 2  # the tiny generator has 2 blocks
    assert "must be in [0, 2)" in capsys.readouterr().err


def test_adapter_and_evaluation_flags_reach_the_config():
    parse = lambda argv: train.config_from_args(train.build_parser().parse_args(argv))  # noqa: E731
    cpu, gpu = parse(["--preset=cpu"]), parse(["--preset=gpu"])
    assert cpu.adapter == gpu.adapter == "published" and cpu.mapper_width == gpu.mapper_width == 128
    assert not cpu.per_token_features and not gpu.per_token_features
    plain = parse(["--preset=cpu", "--adapter=plain", "--discount-mode=step", "--adapter-ramp=7"])
    assert (plain.adapter, plain.discount_mode, plain.adapter_ramp) == ("plain", "step", 7)
    flags = parse(
        ["--preset=cpu", "--mapper-bound=none", "--per-token-features", "--eval-seed=9", "--selection-episodes=0"]
    )
    assert (flags.mapper_bound, flags.per_token_features, flags.eval_seed, flags.selection_episodes) == (
        "none",
        True,
        9,
        0,
    )
    assert cpu.selection_episodes == presets.PRESETS["cpu"]["selection_episodes"]


def test_presets_tasks_and_overrides():
    gpu = config_lib.resolve("can_mjx", "gpu")
    assert (gpu.hidden_width, gpu.hidden_layers, gpu.batch_size, gpu.num_envs) == (2048, 3, 256, 50)
    # DLSRL's published runs: UTD 10, 1,501 initial iterations, 400,000 online chunk transitions
    assert gpu.utd == tasks.TASKS["can_mjx"].utd == 10 and gpu.initial_rollout_iterations == 1501
    assert gpu.steps == (1501 * 50 + 400_000) * 4 and gpu.critic_effect_scale == 100.0
    sq = config_lib.resolve("square_mjx", "gpu")
    assert sq.discount == 0.99 and sq.initial_rollout_iterations == 1501 and sq.critic_effect_scale == 20.0
    cpu = config_lib.resolve("lift_mjx", "cpu", utd=7, lambda_inj=0.03)
    assert cpu.hidden_width == presets.PRESETS["cpu"]["hidden_width"] and cpu.utd == 7
    assert cpu.lambda_inj == 0.03 and cpu.discount == 0.99
    assert config_lib.resolve("lift_mjx", "auto").preset == presets.auto_preset() == "cpu"  # no GPU here
    d = config_lib.TrainConfig()
    assert (d.lambda_inj, d.actor_lr, d.tau, d.init_alpha, d.target_entropy, d.u_dim, d.noise_magnitude) == (
        0.03,
        3e-4,
        0.005,
        1.0,
        0.0,
        16,
        1.0,
    )
    back = config_lib.TrainConfig.from_json(
        json.loads(
            json.dumps(config_lib.resolve("lift_mjx", "cpu", sweep=config_lib.parse_sweep(["tau=0.01,0.02"])).to_json())
        )
    )
    assert back.sweep == (("tau", (0.01, 0.02)),)


def test_cli_run_end_to_end(monkeypatch, tmp_path, capsys):
    """The CLI on the toy task: flags -> config -> training -> run folder (shares test_loop's program)."""
    import envs

    monkeypatch.setattr(envs, "make", lambda name: shared_env())
    monkeypatch.setattr(train, "load_base_policy", lambda cfg: shared_policy())
    out = tmp_path / "cli"
    assert train.main(TINY_FLAGS + [f"--out={out}"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "base" in printed and "final" in printed and "env steps/s" in printed
    # --no-progress: no bar, but the phases and one plain line per evaluation (a batch job's log)
    assert "base policy:" in captured.err and "\r" not in captured.err
    assert [f"{s} of 96 env steps per agent" in captured.err for s in (32, 64, 96)] == [True] * 3
    assert "checkpoints/best (chosen on 4 selection episodes" in printed and "on the reporting ones" in printed
    rows = io_lib.read_metrics(out / "metrics.jsonl")
    assert [r["env_steps"] for r in rows] == [0, 32, 64, 96]
    saved = json.loads((out / "config.json").read_text())["config"]
    assert saved["num_envs"] == 4 and saved["preset"] == "cpu" and saved["out"] == str(out)
    # the same flags as tiny_config(): so the compiled program of test_loop was reused
    cfg = train.config_from_args(train.build_parser().parse_args(TINY_FLAGS))
    from dlsrl_jax import loop

    assert loop.program_key(cfg) == loop.program_key(tiny_config())
    # a second run into the same folder is refused; --resume of a finished run adds nothing
    assert train.main(TINY_FLAGS + [f"--out={out}"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert train.main(TINY_FLAGS + [f"--out={out}", "--resume"]) == 0
    assert len(io_lib.read_metrics(out / "metrics.jsonl")) == 4


def test_start_line_says_the_env_steps_the_run_will_do(nothing_compiles, monkeypatch, capsys):
    """--steps is rounded up to whole evaluation intervals: the start line gives the rounded count."""
    monkeypatch.setattr(train, "load_base_policy", lambda cfg: shared_policy())
    shown = [f for f in TINY_FLAGS if f != "--no-progress"]
    with pytest.raises(AssertionError, match="reached compilation"):
        train.main(shown + ["--steps=40", "--out=unused"])
    assert "64 env steps per agent (2 intervals of 32, each ending in an evaluation; --steps=40 rounded up" in (
        capsys.readouterr().err
    )


@contextlib.contextmanager
def on_the_toy_task():
    """train.main on the toy task with test_loop's tiny generator (so its compiled programs)."""
    import envs

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(envs, "make", lambda name: shared_env())
        mp.setattr(train, "load_base_policy", lambda cfg: shared_policy())
        yield


def toy_main(*argv: str) -> int:
    with on_the_toy_task():
        return train.main(TINY_FLAGS + list(argv))


def strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> tuple[pathlib.Path, list[dict], str]:
    """A finished tiny run made by train.main: (its folder, its rows, its closing line)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(io.StringIO()):
        assert toy_main(f"--out={out}") == 0
    return out, io_lib.read_metrics(out / "metrics.jsonl"), printed.getvalue().splitlines()[0]


def copy_of(run: pathlib.Path, tmp_path: pathlib.Path) -> pathlib.Path:
    return pathlib.Path(shutil.copytree(run, tmp_path / "copy"))


def one_error_line(capsys) -> str:
    """stderr of a refused command: exactly one line, an error, no traceback."""
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def _drop_line(path: pathlib.Path, index: int) -> None:
    lines = path.read_text().splitlines(keepends=True)
    del lines[index]
    path.write_text("".join(lines))


def _repeat_line(path: pathlib.Path, index: int) -> None:
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: index + 1] + lines[index:]))


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda m: _drop_line(m, -1), "does not match checkpoints/latest, which holds 3 evaluations up to 96 env "
         "steps: no row at env steps [96]"),
        (lambda m: _drop_line(m, 0), "lacks its first row, the base policy's evaluation at 0 env steps"),
        (lambda m: _repeat_line(m, 1), "rows repeated at env steps [32]"),
    ],
    ids=["last row deleted", "base row deleted", "a row repeated"],
)  # fmt: skip
def test_resume_refuses_metrics_that_disagree_with_the_checkpoint(finished_run, tmp_path, capsys, damage, message):
    """A resumed run whose rows lack one the checkpoint holds would report a curve with holes or a
    wrong base: refused before anything runs, the file left as it was."""
    out = copy_of(finished_run[0], tmp_path)
    damage(out / "metrics.jsonl")
    before = (out / "metrics.jsonl").read_text()
    assert toy_main(f"--out={out}", "--resume") == 2
    line = one_error_line(capsys)
    assert str(out / "metrics.jsonl") in line and message in line and "restore the file from a copy" in line
    assert (out / "metrics.jsonl").read_text() == before


def test_resume_drops_what_an_interrupted_interval_wrote(finished_run, tmp_path, capsys):
    """A process stopped between writing an interval's rows and its checkpoint leaves rows (the
    last perhaps cut off) and timings past the checkpoint: the resumed run drops them and writes
    the same rows again."""
    _, rows, _ = finished_run
    out = tmp_path / "run"
    cfg = train.config_from_args(train.build_parser().parse_args(TINY_FLAGS + [f"--out={out}"]))
    driver.run_training(cfg, shared_env(), shared_policy(), out, progress=False, stop_after_intervals=1)
    io_lib.append_metrics(out / "metrics.jsonl", rows[2])
    with (out / "metrics.jsonl").open("a") as f:
        f.write(json.dumps(rows[3])[:100])
    io_lib.append_metrics(out / "timings.jsonl", {"interval": 1, "env_steps": 64, "time": 0.0})
    assert toy_main(f"--out={out}", "--resume") == 0
    assert strip(io_lib.read_metrics(out / "metrics.jsonl")) == strip(rows)
    assert [t["env_steps"] for t in io_lib.read_metrics(out / "timings.jsonl")] == [32, 64, 96]


def _largest_chunk(out: pathlib.Path) -> pathlib.Path:
    chunks = (out / "checkpoints" / "latest" / "state" / "ocdbt.process_0" / "d").iterdir()
    return max(chunks, key=lambda f: f.stat().st_size)


def _cut_line(path: pathlib.Path, index: int) -> None:
    lines = path.read_text().splitlines(keepends=True)
    lines[index] = lines[index][:150] + "\n"
    path.write_text("".join(lines))


def _cut_in_half(path: pathlib.Path) -> None:
    text = path.read_text()
    path.write_text(text[: len(text) // 2])


@pytest.mark.parametrize(
    "damage, named",
    [
        (lambda out: (out / "metrics.jsonl").unlink(), "metrics.jsonl is missing"),
        (lambda out: _cut_line(out / "metrics.jsonl", 1), "metrics.jsonl, line 2: not a row"),
        (lambda out: _cut_in_half(out / "config.json"), "config.json is not JSON"),
        (lambda out: (out / "config.json").unlink(), "config.json is missing"),
        (lambda out: (out / "checkpoints/latest/state/manifest.ocdbt").unlink(), "checkpoints/latest cannot be read"),
        (lambda out: (out / "checkpoints/latest/meta/metadata").unlink(), "checkpoints/latest cannot be read"),
        (lambda out: _largest_chunk(out).unlink(), "checkpoints/latest cannot be read"),
    ],
    ids=["metrics deleted", "metrics cut mid-line", "config cut", "config deleted", "checkpoint manifest deleted",
         "checkpoint progress deleted", "checkpoint data chunk deleted"],
)  # fmt: skip
def test_damaged_run_folder_is_one_line_that_says_what_to_do(finished_run, tmp_path, capsys, damage, named):
    out = copy_of(finished_run[0], tmp_path)
    damage(out)
    assert toy_main(f"--out={out}", "--resume") == 2
    line = one_error_line(capsys)
    assert named in line and str(out) in line
    assert "start the run again" in line and "choose another --out" in line


@pytest.fixture
def stopped_before_first_checkpoint(tmp_path):
    """A run stopped in its first interval (its config.json and base row, no checkpoint)."""
    out = tmp_path / "run"
    cfg = train.config_from_args(train.build_parser().parse_args(TINY_FLAGS + [f"--out={out}"]))
    driver.run_training(cfg, shared_env(), shared_policy(), out, progress=False, stop_after_intervals=0)
    assert len(io_lib.read_metrics(out / "metrics.jsonl")) == 1
    assert not io_lib.checkpoint_exists(out / "checkpoints" / "latest")
    return out


@pytest.mark.parametrize(
    "damage",
    [lambda out: None, lambda out: (out / "metrics.jsonl").unlink(), lambda out: _cut_line(out / "metrics.jsonl", 0)],
    ids=["base row kept", "stopped before the base row", "base row cut off"],
)
def test_run_stopped_in_its_first_interval_resumes_from_the_start(
    finished_run, stopped_before_first_checkpoint, capsys, damage
):
    """The first interval compiles for minutes on a CPU, when people press Ctrl-C: --resume
    continues such a run from the start of training, to the uninterrupted run's rows."""
    out = stopped_before_first_checkpoint
    damage(out)
    assert toy_main(f"--out={out}") == 2
    assert "pass --resume to continue it" in one_error_line(capsys)
    assert toy_main(f"--out={out}", "--resume") == 0
    assert strip(io_lib.read_metrics(out / "metrics.jsonl")) == strip(finished_run[1])


def test_resume_needs_a_run_and_no_one_elses_config_is_overwritten(tmp_path, capsys):
    assert toy_main(f"--out={tmp_path / 'none'}", "--resume") == 2
    assert "none does not exist; to start a run there, leave out --resume" in one_error_line(capsys)
    assert not (tmp_path / "none").exists()
    (tmp_path / "empty").mkdir()
    assert toy_main(f"--out={tmp_path / 'empty'}", "--resume") == 2
    assert "empty holds no run (no config.json)" in one_error_line(capsys)
    assert list((tmp_path / "empty").iterdir()) == []
    other = tmp_path / "other"
    other.mkdir()
    (other / "config.json").write_text('{"someone": "else"}\n')
    assert toy_main(f"--out={other}") == 2
    assert "already holds a run (config.json)" in one_error_line(capsys)
    assert toy_main(f"--out={other}", "--resume") == 2
    assert "is not the config of a train.py run" in one_error_line(capsys)
    assert (other / "config.json").read_text() == '{"someone": "else"}\n' and len(list(other.iterdir())) == 1


def test_resume_with_a_larger_steps_extends_the_run(finished_run, tmp_path, capsys):
    """--resume --steps=N with a larger N continues a finished run to the rows of a run made with
    N from the start; any other difference is refused, with each setting's old and new value."""
    out = copy_of(finished_run[0], tmp_path)
    assert toy_main(f"--out={out}", "--resume", "--steps=128") == 0
    extended = io_lib.read_metrics(out / "metrics.jsonl")
    assert toy_main(f"--out={tmp_path / 'long'}", "--steps=128") == 0
    assert strip(extended) == strip(io_lib.read_metrics(tmp_path / "long" / "metrics.jsonl"))
    assert [r["env_steps"] for r in extended] == [0, 32, 64, 96, 128]
    assert json.loads((out / "summary.json").read_text())["env_steps_planned"] == 128
    capsys.readouterr()
    assert toy_main(f"--out={out}", "--resume", "--steps=64", "--utd=3") == 2
    line = one_error_line(capsys)
    assert "other settings (steps 128 -> 64, utd 2 -> 3)" in line and "only --steps may differ" in line


def test_every_run_folder_says_what_its_run_achieved(finished_run):
    """summary.json / summary.md: base, final and checkpoints/best with their env steps and both
    families' success, the closing line, the software and machine; success.png stars the best."""
    out, rows, printed = finished_run
    s = json.loads((out / "summary.json").read_text())
    best = io_lib.read_checkpoint_meta(out / "checkpoints" / "best")
    assert s["best"]["env_steps"] == best["env_steps"] and s["best"]["selection_success_rate"] == max(
        r["selection_success_rate"] for r in rows[1:]
    )
    assert s["base"] == {
        "env_steps": 0,
        "success_rate": rows[0]["success_rate"],
        "selection_success_rate": rows[0]["selection_success_rate"],
    }
    assert s["final"]["env_steps"] == 96 and s["final"]["success_rate"] == rows[-1]["success_rate"]
    assert (s["env_steps_done"], s["env_steps_planned"], s["finished"]) == (96, 96, True)
    assert s["episodes"] == {"eval_seed": 0, "reporting": 6, "selection": 4}
    assert s["closing_line"] == printed and f"at {best['env_steps']} env steps" in printed
    record = provenance.record()
    assert s["software"] == [provenance.software_of(record)] and s["machine"] == [provenance.machine_of(record)]
    md = (out / "summary.md").read_text()
    assert "96 of 96 env steps (finished)" in md and printed in md and f"jax {record['jax']}" in md
    assert f"| best (`checkpoints/best`) | {best['env_steps']} |" in md
    fig = report.draw_success(rows, best=run_summary.best_row(rows))
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "dlsrl (6 reporting episodes per point)" in legend
    assert any(t.startswith("checkpoints/best (chosen on 4 selection episodes") for t in legend)
    star = [line for line in fig.axes[0].get_lines() if line.get_marker() == "*"]
    assert len(star) == 1 and list(star[0].get_xdata()) == [best["env_steps"]]


def test_best_is_never_the_base_row():
    """checkpoints/best holds an agent: the base row's selection score does not compete."""
    rows = [
        {"policy": "base", "env_steps": 0, "selection_success_rate": 0.9},
        {"policy": "agent", "env_steps": 32, "selection_success_rate": 0.5},
        {"policy": "agent", "env_steps": 64, "selection_success_rate": 0.5},
    ]
    assert run_summary.best_row(rows)["env_steps"] == 32
