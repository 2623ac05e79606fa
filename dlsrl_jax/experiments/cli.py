"""The paper's experiments, one command each (configs/experiments.py).

    python -m dlsrl_jax.experiments fig4 --scale=cpu                  # Lift and Can: base, dsrl, dlsrl
    python -m dlsrl_jax.experiments fig4 --scale=cpu --env=can_mjx --seeds=5
    python -m dlsrl_jax.experiments fig6 --scale=cpu                  # DLSRL-Rep vs base on Can
    python -m dlsrl_jax.experiments fig7 --scale=cpu                  # lambda_inj 0 / 0.03 / 0.06 / 0.09
    python -m dlsrl_jax.experiments table1 --scale=cpu                # flow-matching base policies
    python -m dlsrl_jax.experiments departures --scale=cpu            # cpu preset's departures reverted
    python -m dlsrl_jax.experiments fig4 --scale=cpu --plan           # what would run, time expected
    python -m dlsrl_jax.experiments fig4 --scale=cpu --report         # tables + figure of what exists

Giving the same command again continues a stopped experiment: finished runs
are skipped, a run stopped mid-way resumes from its last checkpoint. Writes
under --out (default results/<name>-<scale>): one train.py run folder per
task, method and seed group, experiment.json (the plan of every command that
wrote there), summary.json (every number, per seed too), <name>.md (tables) and
<name>.png (the figure). A .gitignore there keeps the checkpoints out of git.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

from configs import experiments as exp_cfg
from configs import tasks as tasks_lib
from dlsrl_jax import io as io_lib
from dlsrl_jax import run_folder
from dlsrl_jax.compile_cache import DEFAULT_COMPILE_CACHE, use_compile_cache
from dlsrl_jax.experiments import lock as lock_lib
from dlsrl_jax.experiments import plan as plan_lib
from dlsrl_jax.experiments import runner


@dataclasses.dataclass(frozen=True)
class Setup:
    """A validated experiment command."""

    experiment: exp_cfg.Experiment
    scale: exp_cfg.Scale
    envs: tuple[str, ...]
    methods: list[str]
    skipped_methods: list[str]
    seeds: int
    eval_seed: int
    agents_per_program: int
    out: pathlib.Path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m dlsrl_jax.experiments",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", help=f"the experiment, one of {sorted(exp_cfg.EXPERIMENTS)}")
    p.add_argument(
        "--scale",
        default="cpu",
        help=f"one of {sorted(exp_cfg.SCALES)}: gpu is the paper's "
        "budget, cpu a few hours of a 2-core CPU per experiment, smoke a few minutes' check "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="training seeds 0..N-1 per method, in [1, 100] (default: the scale's, gpu 4, cpu 3, smoke 1)",
    )
    p.add_argument(
        "--env",
        action="append",
        default=None,
        metavar="TASK",
        help="task to run (repeatable, or "
        f"comma separated), of {sorted(tasks_lib.TASKS)} (default: the experiment's at that scale)",
    )
    p.add_argument(
        "--methods",
        default=None,
        help="comma separated subset of the experiment's methods (default: all of them that train.py can run)",
    )
    p.add_argument("--out", default=None, help="experiment folder (default: results/<name>-<scale>)")
    p.add_argument(
        "--eval-seed",
        type=int,
        default=0,
        help="seed of the reporting and selection episodes, "
        "in [0, 2^31 - 1]; the same for every method and training seed (default: %(default)s)",
    )
    per_scale = ", ".join(f"{s.name} {s.agents_per_program}" for s in exp_cfg.SCALES.values())
    p.add_argument(
        "--agents-per-program",
        type=int,
        default=None,
        help="agents (seeds x sweep values) "
        "trained in one vmapped program, in [1, 4096]; a seed group holds at least one seed "
        f"(default: the scale's, {per_scale})",
    )
    p.add_argument(
        "--compile-cache",
        default="auto",
        metavar="DIR",
        help="folder of XLA's persistent "
        "compilation cache, so that programs of the same shapes compile once: 'auto' keeps one "
        "already set (JAX_COMPILATION_CACHE_DIR) or uses "
        + str(DEFAULT_COMPILE_CACHE)
        + "; 'none' sets no folder (one already configured stays) (default: %(default)s)",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop by this many seconds after the start, at the last evaluation that ends in time (the run "
        "stays resumable; no later run starts), in (0, 10^7] (default: no limit)",
    )
    p.add_argument("--plan", action="store_true", help="print the runs and their state; run nothing")
    p.add_argument("--report", action="store_true", help="redraw the tables and figure; run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _choose(value: str, options, what: str):
    if value not in options:
        raise ValueError(f"unknown {what} {value!r}; allowed: {sorted(options)}")
    return options[value]


def _in_range(name: str, value: int | None, lo: int, hi: int) -> None:
    if value is not None and not lo <= value <= hi:
        raise ValueError(f"{name}={value} is out of range: allowed [{lo}, {hi}]")


def _methods(experiment: exp_cfg.Experiment, spec: str | None) -> tuple[list[str], list[str]]:
    """(methods to run, methods of the experiment that train.py cannot run yet)."""
    ok, missing = plan_lib.available_methods(experiment)
    if spec is None:
        return ok, missing
    asked = [m.strip() for m in spec.split(",") if m.strip()]
    for m in asked:
        if m not in experiment.methods:
            raise ValueError(
                f"--methods: {m!r} is not a method of {experiment.name}; allowed: {list(experiment.methods)}"
            )
        if m in missing:
            raise ValueError(
                f"--methods: {m!r} needs --algo={exp_cfg.METHODS[m].algo} in train.py, which "
                f"does not exist yet; available: {ok}"
            )
    return asked, []


def setup_from_args(args: argparse.Namespace) -> Setup:
    """Validate the command; ValueError naming what was wrong and what is allowed."""
    experiment = _choose(args.name, exp_cfg.EXPERIMENTS, "experiment")
    scale = _choose(args.scale, exp_cfg.SCALES, "scale")
    if scale.name in experiment.refused_scales:
        allowed = [s for s in exp_cfg.SCALES if s not in experiment.refused_scales]
        raise ValueError(
            f"{experiment.name} does not run at --scale={scale.name}; allowed: {allowed} ({experiment.title})"
        )
    _in_range("--seeds", args.seeds, 1, 100)
    _in_range("--eval-seed", args.eval_seed, 0, 2**31 - 1)
    _in_range("--agents-per-program", args.agents_per_program, 1, 4096)
    if args.time_limit is not None and not 0 < args.time_limit <= 1e7:
        raise ValueError(f"--time-limit={args.time_limit:g} is out of range: allowed (0, 10^7] seconds")
    envs = tuple(e.strip() for spec in (args.env or []) for e in spec.split(",") if e.strip())
    for e in envs:
        _choose(e, tasks_lib.TASKS, "task (--env)")
    methods, skipped = _methods(experiment, args.methods)
    return Setup(
        experiment=experiment,
        scale=scale,
        envs=envs or experiment.default_envs(scale),
        methods=methods,
        skipped_methods=skipped,
        seeds=args.seeds or scale.seeds,
        eval_seed=args.eval_seed,
        agents_per_program=args.agents_per_program or scale.agents_per_program,
        out=pathlib.Path(args.out or f"results/{experiment.name}-{scale.name}"),
    )


def make_plan(setup: Setup) -> list[plan_lib.PlannedRun]:
    return plan_lib.make_plan(
        setup.experiment,
        setup.scale,
        setup.out,
        envs=setup.envs,
        methods=setup.methods,
        seeds=setup.seeds,
        eval_seed=setup.eval_seed,
        agents_per_program=setup.agents_per_program,
    )


def write_manifest(setup: Setup, plan: list[plan_lib.PlannedRun], argv: list[str]) -> None:
    """experiment.json (the plan of every command that wrote here) and a .gitignore that keeps checkpoints out.

    A second command on the same experiment, scale and reporting episodes (beside
    the first on part of its tasks or methods, or adding a method later) adds its
    runs and its command line to the plan instead of replacing it.
    """
    path = setup.out / "experiment.json"
    held = io_lib.read_json(path) if path.exists() else None
    io_lib.write_json(path, merged_manifest(held, _manifest(setup, plan, argv)))
    (setup.out / ".gitignore").write_text("checkpoints/\n*.lock\n")  # lock: see experiments/lock.py


def merged_manifest(held: dict | None, new: dict) -> dict:
    """`new` with `held`'s runs, tasks, methods, seeds and commands kept, where both plan one experiment.

    A held plan of another experiment, scale or eval seed is replaced. Runs are
    keyed by label (the new command's entry wins); lists keep their first order.
    """
    identity = ("experiment", "scale", "eval_seed")
    if held is None or any(held.get(k) != new[k] for k in identity):
        return new
    runs = {r["label"]: r for r in held.get("runs", [])} | {r["label"]: r for r in new["runs"]}
    methods = _union(held.get("methods", []), new["methods"])
    return {
        **new,
        "envs": _union(held.get("envs", []), new["envs"]),
        "methods": methods,
        "methods_not_available": [
            m for m in _union(held.get("methods_not_available", []), new["methods_not_available"]) if m not in methods
        ],
        "seeds": max(held.get("seeds", 0), new["seeds"]),  # seeds 0..N-1 of the widest command
        "commands": _union(held.get("commands", [held["argv"]] if "argv" in held else []), new["commands"]),
        "runs": list(runs.values()),
    }


def _union(first: list, second: list) -> list:
    return first + [x for x in second if x not in first]


def _manifest(setup: Setup, plan: list[plan_lib.PlannedRun], argv: list[str]) -> dict:
    return {
        "experiment": setup.experiment.name,
        "scale": setup.scale.name,
        "envs": list(setup.envs),
        "methods": setup.methods,
        "methods_not_available": setup.skipped_methods,
        "seeds": setup.seeds,
        "eval_seed": setup.eval_seed,
        "agents_per_program": setup.agents_per_program,
        "commands": [list(argv)],
        "runs": [
            {"label": r.label, "dir": str(r.directory), "agents": r.num_agents, "env_steps": r.work} for r in plan
        ],
    }


def describe(setup: Setup, plan: list[plan_lib.PlannedRun]) -> str:
    """The plan in a few lines: runs, their state, and the time expected at the scale's reference rates."""
    lines = [
        f"{setup.experiment.name} at {setup.scale.name} scale -> {setup.out}: {len(plan)} runs, "
        f"{setup.seeds} seeds, tasks {', '.join(setup.envs)}, eval seed {setup.eval_seed}"
    ]
    if setup.skipped_methods:
        lines.append(f"  not run (no --algo in train.py yet): {', '.join(setup.skipped_methods)}")
    for r in plan:
        agents = f"{r.num_agents} agent" + ("s" if r.num_agents > 1 else "")
        held = lock_lib.holder(r.directory)
        running = f", being run by pid {held['pid']}" if held else ""
        lines.append(f"  {r.label}: {agents}, {r.work:,} env steps, {plan_lib.run_status(r)}{running}")
    expected = runner.expected_seconds(plan, setup.scale)
    if expected is not None:
        rates = ", ".join(f"{k} {v:g}" for k, v in setup.scale.reference_steps_per_second)
        evals = ", ".join(f"{k} {v:g}" for k, v in setup.scale.reference_eval_seconds)
        lines.append(
            f"  expected: about {runner.format_hours(expected)} left at the {setup.scale.name} scale's "
            f"reference rates (env steps/s of a program, all its agents together: {rates}; "
            f"s per agent of a base run's evaluation: {evals}); the bar shows the measured rate"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None, loaders: runner.Loaders | None = None) -> int:
    started = time.time()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        setup = setup_from_args(args)
        plan = make_plan(setup)
        print(describe(setup, plan))
    except (ValueError, plan_lib.ExperimentMismatchError) as err:
        parser.error(str(err))
    if args.plan:
        return 0
    from dlsrl_jax.experiments import outputs

    if not args.report:
        try:
            use_compile_cache(args.compile_cache)
        except ValueError as err:
            parser.error(str(err))
        write_manifest(setup, plan, argv)
        deadline = None if args.time_limit is None else started + args.time_limit
        try:
            runner.run_plan(plan, loaders or runner.default_loaders(), progress=not args.no_progress, deadline=deadline)
        except run_folder.RunFolderError as err:  # a damaged run folder: one line naming the file
            print(f"error: {err}", file=sys.stderr)
            return 2
    paths = outputs.write_outputs(setup.experiment, setup.scale, plan, setup.out, setup.eval_seed)
    for what, path in paths.items():
        print(f"{what}: {path}")
    if not paths:
        print(f"no results in {setup.out} yet")
    return 0
