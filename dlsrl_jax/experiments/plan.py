"""An experiment as a list of train.py runs, and where each run stands on disk.

Layout under the experiment's folder:
  <out>/<env>/<method>/seeds=<first>-<last>/   one run (train.py's layout; one
                                                subfolder per agent when it holds several)
  <out>/<env>/base/                             the frozen base policy (evaluation only)
A finished run holds `run_done.json`; an unfinished one continues from its
`checkpoints/latest` (train.py's --resume); one that stopped before its first
checkpoint starts again.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
import shutil

from configs import experiments as exp_cfg
from configs import tasks as tasks_lib
from configs import train as config_lib
from configs.train import TrainConfig
from dlsrl_jax import driver
from dlsrl_jax import io as io_lib

DONE_FILE = "run_done.json"


class ExperimentMismatchError(ValueError):
    """The experiment folder holds a finished run made with other settings."""


@dataclasses.dataclass(frozen=True)
class PlannedRun:
    """One train.py program of an experiment: a method on a task for a group of seeds."""

    env: str
    method: str
    seeds: tuple[int, ...]
    directory: pathlib.Path
    config: TrainConfig

    @property
    def label(self) -> str:
        if self.config.algo == "base":
            return f"{self.env} {self.method}"
        if len(self.seeds) == 1:
            return f"{self.env} {self.method} seed {self.seeds[0]}"
        return f"{self.env} {self.method} seeds {self.seeds[0]}-{self.seeds[-1]}"

    @property
    def num_agents(self) -> int:
        return len(driver.enumerate_agents(self.config, self.directory))

    @property
    def work(self) -> int:
        """Env steps of all its agents together (0 for the base policy's evaluation), sized with the
        shipped policies' chunk length before any policy is loaded."""
        if self.config.algo == "base":
            return 0
        horizon = tasks_lib.CHUNK_HORIZON
        per_interval = self.config.iterations_per_interval(horizon) * self.config.chunk_env_steps(horizon)
        return self.num_agents * self.config.num_intervals(horizon) * per_interval


def available_methods(experiment: exp_cfg.Experiment) -> tuple[list[str], list[str]]:
    """(methods train.py can run, methods skipped because their --algo does not exist yet)."""
    ok = [m for m in experiment.methods if exp_cfg.METHODS[m].algo in config_lib.ALGOS]
    return ok, [m for m in experiment.methods if m not in ok]


def seed_groups(
    seeds: int, settings: int, agents_per_program: int, skip: frozenset[int] = frozenset()
) -> list[tuple[int, ...]]:
    """Seeds 0..seeds-1 less `skip`; consecutive ones in groups of max(1, agents_per_program // settings)."""
    size = max(1, agents_per_program // max(1, settings))
    groups: list[tuple[int, ...]] = []
    for s in (s for s in range(seeds) if s not in skip):
        if groups and groups[-1][-1] == s - 1 and len(groups[-1]) < size:
            groups[-1] = groups[-1] + (s,)
        else:
            groups.append((s,))
    return groups


def groups_on_disk(method_dir: pathlib.Path, seeds: int) -> list[tuple[int, ...]]:
    """The seed groups `method_dir` already holds (`seeds=<a>-<b>/config.json`), within 0..seeds-1.

    An experiment's tasks may have been run at different --agents-per-program
    (Lift's seeds as one program, Can's one seed per program, so that each fits
    the time a machine is held); the folders on disk say how, so that a later command resumes and
    reports them whatever its own grouping. Overlapping groups are an error.
    """
    found = []
    for d in method_dir.glob("seeds=*-*") if method_dir.is_dir() else []:
        m = re.fullmatch(r"seeds=(\d+)-(\d+)", d.name)
        if m and (d / "config.json").exists() and int(m[2]) < seeds:
            found.append(tuple(range(int(m[1]), int(m[2]) + 1)))
    found.sort()
    for a, b in zip(found, found[1:]):
        if b[0] <= a[-1]:
            raise ExperimentMismatchError(
                f"{method_dir} holds overlapping seed groups seeds={a[0]}-{a[-1]} and seeds={b[0]}-{b[-1]}; "
                "delete one of them"
            )
    return found


def method_groups(
    method_dir: pathlib.Path, seeds: int, settings: int, agents_per_program: int
) -> list[tuple[int, ...]]:
    """The groups on disk, then the seeds they leave out grouped by `agents_per_program`."""
    on_disk = groups_on_disk(method_dir, seeds)
    covered = frozenset(s for g in on_disk for s in g)
    return sorted(on_disk + seed_groups(seeds, settings, agents_per_program, skip=covered))


def run_config(
    env: str,
    method: exp_cfg.Method,
    experiment: exp_cfg.Experiment,
    scale: exp_cfg.Scale,
    seeds: tuple[int, ...],
    eval_seed: int,
    directory: pathlib.Path,
) -> TrainConfig:
    """The validated TrainConfig of one run (what train.py would resolve from its flags)."""
    overrides = {**experiment.overrides_at(scale), **dict(method.settings)}
    return config_lib.resolve(
        env,
        scale.preset,
        preset_values=dict(scale.preset_values),
        **overrides,
        algo=method.algo,
        generator=experiment.generator,
        seed=seeds[0],
        seeds=len(seeds),
        sweep=method.sweep,
        eval_seed=eval_seed,
        out=str(directory),
        checkpoints=True,
        resume=False,
    )


def make_plan(
    experiment: exp_cfg.Experiment,
    scale: exp_cfg.Scale,
    out: pathlib.Path,
    *,
    envs: tuple[str, ...],
    methods: list[str],
    seeds: int,
    eval_seed: int,
    agents_per_program: int | None = None,
) -> list[PlannedRun]:
    """Every run of the experiment, in the order they are run (task by task, then methods)."""
    per_program = agents_per_program or scale.agents_per_program
    plan = []
    for env in envs:
        for name in methods:
            method = exp_cfg.METHODS[name]
            settings = 1
            for _, values in method.sweep:
                settings *= len(values)
            # the base policy: one evaluation-only program over every seed (each seed's own
            # episodes, so that every trained seed has its paired base score)
            groups = (
                [tuple(range(seeds))]
                if method.algo == "base"
                else method_groups(out / env / name, seeds, settings, per_program)
            )
            for group in groups:
                sub = "base" if method.algo == "base" else f"{name}/seeds={group[0]}-{group[-1]}"
                directory = out / env / sub
                cfg = run_config(env, method, experiment, scale, group, eval_seed, directory)
                plan.append(PlannedRun(env=env, method=name, seeds=group, directory=directory, config=cfg))
    return plan


def run_status(run: PlannedRun) -> str:
    """'done' (skip), 'resume' (continue from checkpoints/latest) or 'fresh' (start, clearing leftovers).

    A finished run made with other settings is an ExperimentMismatchError: its
    results would silently stand for another configuration.
    """
    if (run.directory / DONE_FILE).exists():
        saved = io_lib.read_json(run.directory / "config.json").get("identity")
        if not driver.identity_matches(saved, run.config):
            raise ExperimentMismatchError(
                f"{run.directory} holds a finished run made with other settings than this command's "
                f"({run.label}); use another --out, or delete that folder to redo it"
            )
        return "done"
    return "resume" if resumable(run) else "fresh"


def resumable(run: PlannedRun) -> bool:
    """A checkpoints/latest with the run's config.json and every agent's metrics.jsonl beside it.

    A checkpoint whose metrics are gone (a copy that kept only the ignored checkpoints, say)
    would continue into a run with its earlier evaluations missing: it starts again instead.
    """
    if not io_lib.checkpoint_exists(run.directory / "checkpoints" / "latest"):
        return False
    return not driver.files_missing_for_resume(driver.enumerate_agents(run.config, run.directory), run.directory)


def clear_unfinished(run: PlannedRun) -> None:
    """Remove what a run that cannot be resumed left: one stopped before its first checkpoint,
    or a checkpoint without its metrics."""
    if (run.directory / DONE_FILE).exists() or resumable(run):
        raise ValueError(f"{run.directory} holds a finished or resumable run; it is not cleared")
    if run.directory.exists():
        shutil.rmtree(run.directory)


def work_done(run: PlannedRun) -> int:
    """Env steps (all agents) a run already holds: all of it when done, else up to its checkpoint."""
    status = run_status(run)
    if status == "done":
        return run.work
    if status == "resume":
        meta = io_lib.read_checkpoint_meta(run.directory / "checkpoints" / "latest")
        return run.num_agents * int(meta["env_steps"])
    return 0


def mark_done(run: PlannedRun, wall_time: float) -> None:
    io_lib.write_json(run.directory / DONE_FILE, {"run": run.label, "wall_time": wall_time, "agents": run.num_agents})
