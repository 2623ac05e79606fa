"""Online adaptation of a frozen generative base policy with DLSRL (or DSRL, ...).

    python train.py --env=lift_mjx
    python train.py --env=can_mjx --algo=dsrl --preset=gpu
    python train.py --env=can_mjx --sweep lambda_inj=0,0.03,0.06,0.09 --seeds=3
    python train.py --env=lift_mjx --algo=jsrl        # baselines: JSRL, DPPO
    python train.py --env=lift_mjx --algo=dppo

Every flag is validated (and the base policy loaded) before anything is
compiled; see docs/training.md for what a run writes and how it is built.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import shlex
import sys

from configs import presets as presets_lib
from configs import settings as settings_lib
from configs import tasks as tasks_lib
from configs import train as config_lib

# The CLI sections of the config's groups (configs/train.py TrainConfig), in --help order; the
# "run" group's flags are the parser's own. jsrl and dppo share one section.
GROUP_TITLES = {
    "run": None,
    "adapter": "adapter (u -> f = A_omega(u) -> delta = lambda_inj f, Eqs. 5 and 8)",
    "published": "the authors' code (DSRL-NA, DLSRL's published adapter), each with the earlier behaviour as "
    "an option; docs/training.md has the table",
    "evaluation": "evaluation (reporting and selection episodes of --eval-seed)",
    "jsrl": "baselines (--algo=jsrl, --algo=dppo; ignored by the other algorithms)",
    "dppo": "baselines (--algo=jsrl, --algo=dppo; ignored by the other algorithms)",
}


def flag_of(name: str, s: settings_lib.Setting) -> str | None:
    """The CLI flag of a config field: its declared one, else --name-with-dashes; None: no flag."""
    return "--" + name.replace("_", "-") if s.flag == "" else s.flag


def _schedule_scaling_text() -> str:
    """--help's words for how a preset scales the task's adapter warm-up and ramp
    (configs/train.py `_scale_adapter_schedule`)."""
    initial = tasks_lib.TASKS[config_lib.TrainConfig.env].initial_rollout_iterations
    return (
        " at DLSRL's budget, scaled by the preset's online chunk transitions over DLSRL's "
        f"{tasks_lib.PUBLISHED_ONLINE_TRANSITIONS:,} (--steps does not rescale them); with "
        "--adapter-schedule-origin=start by the run's initial-rollout transitions over DLSRL's "
        f"({initial:,} iterations x {tasks_lib.PUBLISHED_NUM_ENVS} envs)"
    )


def _layer_default(name: str) -> str:
    """Where a field's value comes from when not given: the task, the scale preset, or its default."""
    if name in config_lib.task_values(tasks_lib.TASKS[config_lib.TrainConfig.env]):
        text = ", ".join(f"{k}: {config_lib.task_values(t)[name]}" for k, t in tasks_lib.TASKS.items())
        scaled = _schedule_scaling_text() if name in config_lib.SCALED_SCHEDULE_FIELDS else ""
        return f"default: per task ({text}){scaled}"
    base = settings_lib.defaults_of(config_lib.TrainConfig)[name]
    if any(name in preset for preset in presets_lib.PRESETS.values()):
        vals = [
            f"{k}: {'per task' if v == 'task' else v}"
            for k, v in ((k, p.get(name, base)) for k, p in presets_lib.PRESETS.items())
        ]
        return "default from --preset (" + ", ".join(vals) + ")"
    return f"default: {base}"


def default_text(name: str, s: settings_lib.Setting) -> str:
    """--help's default of a field, with the values the algorithm presets give it, e.g.
    'default: 10; jsrl cpu: 5' or 'default from --preset (gpu: 50, cpu: 4); dppo gpu: 50'."""
    if s.default_text is not None:
        return s.default_text
    text = f"default: {s.flag_default}" if s.flag_default is not None else _layer_default(name)
    for algo, by_preset in presets_lib.ALGO_PRESETS.items():
        for preset, values in by_preset.items():
            if name in values:
                text += f"; {algo} {preset}: {values[name]}"
    return text


def flag_help(name: str, s: settings_lib.Setting) -> str:
    """A flag's help: the field's help, what is allowed, and its default."""
    if s.switch is not None:
        return s.help
    allowed = settings_lib.allowed_text(s)
    return f"{s.help}; {allowed} ({default_text(name, s)})" if allowed else f"{s.help} ({default_text(name, s)})"


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig setting (nested ones by their flat names), derived from its declaration."""
    sections = {title: p.add_argument_group(title) for title in dict.fromkeys(GROUP_TITLES.values()) if title}
    groups = {group: sections[title] if title else p for group, title in GROUP_TITLES.items()}
    kinds = settings_lib.kinds_of(config_lib.TrainConfig)
    for name, s in config_lib.SETTINGS.items():
        flag = flag_of(name, s)
        if flag is None:
            continue
        if s.switch is not None:
            kw = {"action": "store_true"}
        elif s.cli is not None:
            kw = dict(s.cli)
        else:
            kw = {"type": kinds[name], "default": s.flag_default}
            if s.cli_choices:
                kw["choices"] = s.choices
        groups[s.group].add_argument(flag, *s.aliases, dest=name, help=flag_help(name, s), **kw)


def build_parser() -> argparse.ArgumentParser:
    """The CLI: a flag per config field (TrainConfig's declarations), then how and where it runs."""
    p = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,  # a prefix (--lambda for --lambda-inj) would change meaning as flags are added
        epilog="Per-task defaults (discount, UTD, initial rollout iterations, steps at gpu scale): "
        + "; ".join(
            f"{k}: gamma={t.discount}, utd={t.utd}, init={t.initial_rollout_iterations}, steps={t.steps}"
            for k, t in tasks_lib.TASKS.items()
        )
        + ". --algo=jsrl and --algo=dppo replace some preset values: "
        + "; ".join(
            f"{algo} {preset}: " + ", ".join(f"{k}={v}" for k, v in values.items())
            for algo, by_preset in presets_lib.ALGO_PRESETS.items()
            for preset, values in by_preset.items()
        ),
    )
    _add_config_flags(p)
    a = p.add_argument
    a("--no-progress", action="store_true", help="no progress bar and no phase lines")
    a(
        "--compile-cache",
        default="auto",
        metavar="DIR",
        help="folder of XLA's persistent compilation "
        "cache, so that a second run of the same shapes skips compiling: 'auto' keeps one already set "
        "(JAX_COMPILATION_CACHE_DIR) or uses ~/.cache/dlsrl_jax/xla; 'none' sets no folder "
        "(default: %(default)s)",
    )
    g = p.add_argument_group("devices and hosts (dlsrl_jax/distributed.py)")
    g.add_argument(
        "--devices",
        type=int,
        default=0,
        help="devices to spread the run over, in "
        "[1, number of devices]; 0 = all (a sweep uses the largest count that divides its "
        "agents), except on the CPU, where 0 trains on one device and the per-core devices split "
        "the evaluations (--eval-devices) (default: %(default)s)",
    )
    g.add_argument(
        "--shard",
        default="agents",
        help="what is split over the devices: 'agents' "
        "(the vmapped agents of a sweep) or 'envs' (one large run: training envs and replay "
        "split, networks replicated, gradients averaged) (default: %(default)s)",
    )
    g.add_argument(
        "--coordinator",
        default=None,
        help="multi-host: host:port of process 0 (or env DLSRL_COORDINATOR_ADDRESS); omit on one host",
    )
    g.add_argument(
        "--num-processes",
        type=int,
        default=None,
        help="multi-host: number of processes, >= 1 (or env DLSRL_NUM_PROCESSES)",
    )
    g.add_argument(
        "--process-id",
        type=int,
        default=None,
        help="multi-host: this process's index in [0, num_processes) (or env DLSRL_PROCESS_ID)",
    )
    return p


def cluster_from_args(args: argparse.Namespace):
    """Flags override the DLSRL_* environment variables."""
    from dlsrl_jax import distributed

    env = distributed.ClusterConfig.from_env()
    cluster = distributed.ClusterConfig(
        coordinator_address=args.coordinator or env.coordinator_address,
        num_processes=args.num_processes if args.num_processes is not None else env.num_processes,
        process_id=args.process_id if args.process_id is not None else env.process_id,
    )
    cluster.validate()
    return cluster


def config_from_args(args: argparse.Namespace) -> config_lib.TrainConfig:
    """The resolved config of the parsed flags: a flag not given leaves its field to the presets."""
    overrides = {}
    for name, s in config_lib.SETTINGS.items():
        if flag_of(name, s) is None:
            continue
        value = getattr(args, name)
        if s.switch is not None:
            value = s.switch if value else None
        elif s.from_flag is not None:
            value = s.from_flag(value)
        overrides[name] = value
    env, preset = overrides.pop("env"), overrides.pop("preset")
    for name, _ in overrides["sweep"]:
        if overrides.get(name) is not None:
            flag = flag_of(name, config_lib.SETTINGS[name])
            raise ValueError(
                f"{flag}={overrides[name]} and --sweep {name}=... both set {name}; the sweep's values would "
                f"replace the flag's: give one of them"
            )
    return config_lib.resolve(env, preset, **overrides)


def default_out(cfg: config_lib.TrainConfig) -> pathlib.Path:
    base = f"runs/{cfg.env}-{cfg.algo}-{cfg.generator}-seed{cfg.seed}"
    if cfg.sweep or cfg.seeds > 1:
        base += "-sweep"
    candidates = [pathlib.Path(base)] + [pathlib.Path(f"{base}-{i}") for i in range(2, 1000)]
    existing = [c for c in candidates if c.exists()]
    if cfg.resume:
        if not existing:
            raise ValueError(f"--resume: no run folder {base} to resume; pass --out")
        return existing[-1]
    return next(c for c in candidates if not c.exists())


def load_base_policy(cfg: config_lib.TrainConfig):
    """The frozen generator of `cfg` (dlsrl_jax.driver.load_base_policy; tests replace this name)."""
    from dlsrl_jax import driver

    return driver.load_base_policy(cfg)


def planned_steps_text(cfg: config_lib.TrainConfig, horizon: int) -> str:
    """The env steps the run will do (per agent, whole evaluation intervals), as the start line says them."""
    if cfg.algo == "base":
        return "the base policy's evaluation only (--algo=base)"
    per = cfg.iterations_per_interval(horizon) * cfg.chunk_env_steps(horizon)
    n = cfg.num_intervals(horizon)
    text = f"{n * per:,} env steps per agent ({n} intervals of {per:,}, each ending in an evaluation"
    if n * per != cfg.steps:
        text += f"; --steps={cfg.steps:,} rounded up to whole intervals"
    return text + ")"


def resume_command(argv: list[str], out: pathlib.Path) -> str:
    """The command that continues this run: its own flags with --resume and --out=<its folder>."""
    kept, skip = [], False
    for token in argv:
        if skip or token == "--resume" or token.startswith("--out="):
            skip = False
            continue
        skip = token == "--out"
        if not skip:
            kept.append(token)
    return shlex.join(["python", "train.py", *kept, "--resume", f"--out={out}"])


def stopped_text(cfg: config_lib.TrainConfig, out: pathlib.Path, argv: list[str], env_steps: int | None) -> str:
    """What a run stopped by Ctrl-C left, and how to continue it. env_steps: what the folder
    holds per agent (None: stopped at once, the folder holds its last checkpoint)."""
    if not (out / "config.json").exists():
        return "stopped before the run wrote anything; there is nothing to resume"
    if env_steps and not cfg.checkpoints:
        return f"stopped at {env_steps:,} env steps per agent; {out} has no checkpoints (--no-checkpoints) to resume"
    if env_steps is None:
        held = "what it saved last (its last checkpoint, or none yet)"
    elif env_steps == 0:
        held = "the base policy's evaluation, no training yet"
    else:
        held = f"{env_steps:,} env steps per agent"
    return f"stopped: {out} holds {held}; continue the run with: {resume_command(argv, out)}"


def training_devices(args: argparse.Namespace) -> int | None:
    """--devices for the training program: as given; 0 means all devices, except on the CPU, whose
    per-core devices serve the evaluations (--eval-devices) while training stays on one, as in the
    committed runs (a split changes a float's last bits)."""
    import jax

    if args.devices:
        return args.devices
    return 1 if jax.default_backend() == "cpu" else None


def _train(cfg: config_lib.TrainConfig, out: pathlib.Path, args: argparse.Namespace, say, stop):
    """Load the base policy and the env, then train (driver.run_training); the result."""
    from dlsrl_jax import compile_cache, distributed, driver

    cache = compile_cache.use_compile_cache(args.compile_cache)
    policy = load_base_policy(cfg)
    config_lib.parse_inject_blocks(cfg.inject_blocks, policy.num_blocks)
    say(
        f"{cfg.algo} on {cfg.env}, {planned_steps_text(cfg, policy.horizon)}, {cfg.seeds} seed(s); run folder "
        f"{out}; compile cache {cache or 'off'}"
    )
    say(f"loaded the frozen {cfg.generator} base policy; building the {cfg.env} model ...")
    import envs

    env = envs.make(cfg.env) if cfg.physics == "mjx" else envs.make(cfg.env, engine=cfg.physics)
    num_agents = len(driver.enumerate_agents(cfg, pathlib.Path(out)))
    placement = distributed.plan_placement(num_agents, cfg.num_envs, devices=training_devices(args), layout=args.shard)
    return driver.run_training(cfg, env, policy, out, progress=not args.no_progress, placement=placement, stop=stop)


def main(argv: list[str] | None = None) -> int:
    """Validate the flags (exit 2 on a bad one), train, print each agent's closing line.

    Exit status: 0 done; 2 a bad flag, base policy or run folder (one line on stderr); 130
    stopped by Ctrl-C (dlsrl_jax/interrupt.py), with the command that continues the run.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
        out = pathlib.Path(args.out) if args.out else default_out(cfg)
        cfg = dataclasses.replace(cfg, out=str(out))
        cluster = cluster_from_args(args)
        if args.devices < 0:
            raise ValueError(f"--devices={args.devices}: must be >= 0 (0 = all devices)")
        from dlsrl_jax import distributed

        if args.shard not in distributed.LAYOUTS:
            raise ValueError(f"--shard={args.shard!r}: choose one of {distributed.LAYOUTS}")
    except ValueError as err:
        parser.error(str(err))
    distributed.initialize(cluster)

    from dlsrl_jax import generator, interrupt, run_summary

    say = (lambda text: None) if args.no_progress else (lambda text: print(text, file=sys.stderr, flush=True))
    try:
        with interrupt.SafeStop(lambda: stopped_text(cfg, out, argv, None)) as stop:
            result = _train(cfg, out, args, say, stop)
    except interrupt.RunInterrupted as stopped:
        print(stopped_text(cfg, out, argv, stopped.env_steps), file=sys.stderr)
        return interrupt.EXIT_STATUS
    # a bad run folder (driver.ResumeMismatchError and every run_folder.RunFolderError) is a ValueError
    except (generator.CheckpointError, FileExistsError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for a in result.agents:
        print(run_summary.closing_line(a.name, a.directory, result.rows[a.name], cfg.selection_episodes, cfg.eval_seed))
    print(f"throughput: {result.env_steps_per_second:.0f} env steps/s (all agents, incl. evaluation)")
    return 0


if __name__ == "__main__":
    from dlsrl_jax import host_devices

    # two CPU devices per core, for the evaluations (--eval-devices); only for the command, not
    # for in-process calls of main (tests, notebooks), whose JAX may not have started yet
    host_devices.request_cpu_devices()
    sys.exit(main())
