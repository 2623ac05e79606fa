"""train.py: flags, validation before any compilation, the run it makes, configs and presets."""

from __future__ import annotations

import json

import pytest
from test_loop_toyenv import shared_env, shared_policy, tiny_config

import train
from configs import presets, tasks
from configs import train as config_lib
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
    printed = capsys.readouterr().out
    assert "base" in printed and "final" in printed and "env steps/s" in printed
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
