"""configs/settings.py: each TrainConfig field declared once, and what is derived from it."""

from __future__ import annotations

import dataclasses
import glob
import json
import pathlib

import pytest

import train
from configs import presets, settings, tasks
from configs import train as config_lib
from configs.train import TrainConfig
from dlsrl_jax import driver

ROOT = pathlib.Path(__file__).resolve().parents[1]
SETTINGS = config_lib.SETTINGS


def _flags() -> dict[str, object]:
    """option string -> argparse action of the CLI."""
    return {s: a for a in train.build_parser()._actions for s in a.option_strings}


def test_every_field_has_help_allowed_values_and_a_flag():
    flags = _flags()
    kinds, defaults = settings.kinds_of(TrainConfig), settings.defaults_of(TrainConfig)
    for name, s in SETTINGS.items():
        assert s.help.strip(), name
        assert s.range is not None or s.choices is not None or s.check is not None or kinds[name] is bool, name
        flag = train.flag_of(name, s)
        assert flag in flags, f"{name}: no flag {flag}"
        assert flags[flag].dest == name
        assert s.group in train.GROUP_TITLES, name
        if s.choices is not None:
            assert defaults[name] in s.choices, f"{name}'s default is not one of its choices"
        if s.range is not None:
            lo, hi = s.range
            assert lo <= defaults[name] <= hi, f"{name}'s default is outside its range"


def test_every_default_is_valid_and_sweepables_are_floats():
    config_lib.validate(TrainConfig())
    kinds = settings.kinds_of(TrainConfig)
    for name, s in SETTINGS.items():
        if s.sweepable:
            assert kinds[name] is float and s.range is not None, name
    assert list(config_lib.FLOAT_HPARAMS) == [n for n, s in SETTINGS.items() if s.sweepable]


def test_tables_are_views_of_the_declarations():
    """The module-level tables other code reads keep their shapes and orders."""
    assert list(config_lib.FLOAT_HPARAMS)[:6] == ["lambda_inj", "actor_lr", "critic_lr", "alpha_lr", "tau", "discount"]
    for name, ((lo, hi), text) in config_lib.FLOAT_HPARAMS.items():
        assert SETTINGS[name].range == (lo, hi) and SETTINGS[name].help == text
    for table in (config_lib.PUBLISHED_SETTINGS, config_lib.ALGO_SETTINGS):
        for name, (kind, allowed, text) in table.items():
            assert kind in (int, float, str) and isinstance(allowed, tuple) and text == SETTINGS[name].help
    assert set(config_lib.ALGO_SETTINGS) == {n for n in SETTINGS if n.startswith(("jsrl_", "dppo_"))}
    assert config_lib.LEGACY_VALUES == {
        "adapter": "plain",
        "latent_critic_input": "codes",
        "episode_end": "success",
        "obs_normalization": "none",
        "discount_mode": "step",
        "distill_schedule": "per_update",
        "distill_pairing": "min",
        "log_std_min": -5.0,
        "initial_noise_clip": 0.0,
        "adapter_schedule_origin": "start",
    }
    assert set(config_lib.TASK_ADAPTER_FIELDS) == set(tasks.TASKS["lift_mjx"].adapter)
    assert config_lib.PUBLISHED_SETTINGS["adapter"][1] == ("published", "plain")


def test_nested_settings_keep_their_flat_names():
    """cfg.jsrl.stages / cfg.dppo.ft_steps are the settings jsrl_stages / dppo_ft_steps everywhere else."""
    assert TrainConfig().jsrl == config_lib.JsrlConfig() and TrainConfig().dppo.ft_steps == 10
    assert list(SETTINGS).index("jsrl_stages") + 4 == list(SETTINGS).index("dppo_ft_steps")
    cfg = config_lib.resolve("lift_mjx", "cpu", algo="dppo", dppo_clip=0.2, jsrl_window=7)
    assert (cfg.dppo.clip, cfg.jsrl.window, cfg.dppo.epochs) == (
        0.2,
        7,
        presets.ALGO_PRESETS["dppo"]["cpu"]["dppo_epochs"],
    )
    saved = cfg.to_json()
    assert saved["dppo_clip"] == 0.2 and "dppo" not in saved and "jsrl" not in saved
    assert TrainConfig.from_json(saved) == cfg
    changed = settings.replace(cfg, jsrl_stages=4)
    assert changed.jsrl == dataclasses.replace(cfg.jsrl, stages=4) and changed.dppo == cfg.dppo
    assert settings.value_of(changed, "jsrl_stages") == 4


@pytest.mark.parametrize(
    "name, value, message",
    [
        ("seeds", 0, "seeds=0 is out of range: allowed [1, 4096]"),
        ("tau", 2.0, "tau=2.0 is out of range: allowed [0.0, 1.0]"),
        ("tau", "x", "tau='x' must be a number in [0.0, 1.0]"),
        ("utd", 1.5, "utd=1.5 must be an integer in [0, 10000]"),
        ("num_envs", True, "num_envs=True must be an integer in [1, 65536]"),
        ("jsrl_tolerance", 1.5, "jsrl_tolerance=1.5 is out of range: allowed [0.0, 1.0]"),
        ("gate_max", 1e9, "gate_max=1000000000.0 is out of range: allowed [0.0, 100.0]"),
        ("episode_end", "never", "episode_end='never' is not allowed; allowed: ['time_limit', 'success']"),
        ("eval_mode", "x", "unknown eval mode 'x'; allowed: ['sample', 'mean']"),
        ("per_token_features", 1, "per_token_features=1 must be True or False"),
        ("policy_path", 3, "policy_path=3 must be a path (a string) or None"),
        ("sweep", (("tau", (5.0,)),), "--sweep tau=5.0 is out of range: allowed [0.0, 1.0]"),
        ("sweep", (("utd", (1.0,)),), "'utd' is not a sweepable float hyperparameter"),
    ],
)
def test_a_bad_value_names_the_field_and_what_is_allowed(name, value, message):
    with pytest.raises(ValueError) as e:
        config_lib.validate(settings.replace(TrainConfig(), **{name: value}))
    assert message in str(e.value)


def test_flags_derived_from_the_declarations_reach_the_config():
    parse = lambda argv: train.config_from_args(train.build_parser().parse_args(argv))
    cfg = parse(
        [
            "--preset=cpu",
            "--critic-ensemble=3",
            "--dppo-clip=0.2",
            "--gate-max=0.5",
            "--no-checkpoints",
            "--resume",
            "--per-token-features",
            "--sweep",
            "tau=0.01,0.02",
            "--out=/tmp/x",
        ]
    )
    assert (cfg.critic_ensemble, cfg.dppo.clip, cfg.gate_max, cfg.checkpoints, cfg.resume) == (3, 0.2, 0.5, False, True)
    assert cfg.per_token_features and cfg.sweep == (("tau", (0.01, 0.02)),) and cfg.out == "/tmp/x"
    plain = parse([])
    assert plain.checkpoints and not plain.resume and not plain.per_token_features and plain.out is None
    assert plain == config_lib.resolve("lift_mjx", "auto")


def test_help_names_each_fields_range_default_and_preset_values():
    helps = {flag: a.help for flag, a in _flags().items()}
    assert "in [1, 4096] (default: 1)" in helps["--seeds"]
    assert f"gpu: 50, cpu: {presets.PRESETS['cpu']['num_envs']}" in helps["--num-envs"]
    assert "default: 10; jsrl cpu: 5" in helps["--jsrl-stages"]
    assert "lift_mjx: 10000, can_mjx: 5000" in helps["--adapter-warmup"] and "scaled" in helps["--adapter-warmup"]
    assert "one of ['published', 'plain']" in helps["--adapter"]
    assert "lambda_inj" in helps["--sweep"] and "(default: auto)" in helps["--preset"]


def _saved_configs() -> list[pathlib.Path]:
    return [pathlib.Path(p) for p in sorted(glob.glob(str(ROOT / "results" / "**" / "config.json"), recursive=True))]


@pytest.mark.skipif(not _saved_configs(), reason="no committed runs")
def test_committed_configs_round_trip_to_the_same_identity():
    """Every committed config.json reads back, re-saves to the same config and keeps its identity."""
    for path in _saved_configs():
        saved = json.loads(path.read_text())
        cfg = TrainConfig.from_json(saved["config"])
        again = TrainConfig.from_json(json.loads(json.dumps(cfg.to_json())))
        assert again == cfg and driver.config_identity(again) == driver.config_identity(cfg), path
        if saved.get("identity") is not None:
            assert driver.identity_matches(saved["identity"], cfg), path
