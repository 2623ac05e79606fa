"""Running an experiment's plan: skip finished runs, resume stopped ones, show progress and time left.

Every run goes through train.py's own driver (`dlsrl_jax.driver.run_training`),
in this process, with train.py's resume machinery: a run stopped at any point
continues from its last `checkpoints/latest` when the experiment command is
given again. One progress bar counts the env steps of every agent of every run
(finished runs included), so its rate and remaining time are this process's.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

from tqdm.auto import tqdm

from configs import experiments as exp_cfg
from configs import tasks as tasks_lib
from configs.train import TrainConfig
from dlsrl_jax import driver
from dlsrl_jax.experiments import lock as lock_lib
from dlsrl_jax.experiments import plan as plan_lib
from dlsrl_jax.experiments.plan import PlannedRun


@dataclasses.dataclass(frozen=True)
class Loaders:
    """Where a run's env and frozen base policy come from (tests pass the toy task's)."""

    env: Callable[[str], Any]
    policy: Callable[[TrainConfig], Any]


def default_loaders() -> Loaders:
    """envs.make and the shipped (or --policy-path) base policies, each built once per process.

    One env object per task keeps the compiled programs of one run reusable by the
    next (loop.cached_programs keys on the env's identity).
    """
    import envs

    @functools.cache
    def policy(env: str, generator: str, path: str | None, sample_steps: int):
        return driver.load_base_policy(
            TrainConfig(env=env, generator=generator, policy_path=path, sample_steps=sample_steps)
        )

    return Loaders(
        env=functools.lru_cache(maxsize=None)(envs.make),
        policy=lambda cfg: policy(cfg.env, cfg.generator, cfg.policy_path, cfg.sample_steps),
    )


def expected_seconds(plan: list[PlannedRun], scale: exp_cfg.Scale) -> float | None:
    """Time left at the scale's reference rates and evaluation times; None if either is unknown.

    A training run takes its env steps left (all its agents') over the task's program rate; a base
    run that is not done, one evaluation per agent; the runs go one after another.
    """
    rates, evals = dict(scale.reference_steps_per_second), dict(scale.reference_eval_seconds)
    total = 0.0
    for r in plan:
        if r.work:
            left = r.work - plan_lib.work_done(r)
            if left <= 0:
                continue
            if r.env not in rates:
                return None
            total += left / rates[r.env]
        elif plan_lib.run_status(r) != "done":
            if r.env not in evals:
                return None
            total += r.num_agents * evals[r.env]
    return total


class Progress:
    """One bar over all env steps of the plan; the runs report through `callback`."""

    def __init__(self, plan: list[PlannedRun], enabled: bool, log: Callable[[str], None] = print):
        self.enabled, self.log = enabled, log
        self.total = sum(r.work for r in plan)
        self.initial = self.done = sum(plan_lib.work_done(r) for r in plan)
        self.started = time.time()
        self.bar = tqdm(
            total=self.total,
            initial=self.done,
            unit="step",
            unit_scale=True,
            disable=not enabled,
            dynamic_ncols=True,
            desc="experiment",
        )
        self._run_steps = 0
        self._run_agents = 1
        self._run_label = ""
        self._run_started = time.time()
        self._per_agent = self._per_interval = 0  # the run's env steps per agent, in all and per interval

    def _advance(self, steps: int) -> None:
        self.done += steps
        self.bar.update(steps)

    def start(self, run: PlannedRun) -> None:
        self._run_steps = plan_lib.work_done(run)
        self._run_agents = run.num_agents
        self._run_label, self._run_started = run.label, time.time()
        self._per_agent = run.work // run.num_agents
        self._per_interval = self._per_agent // max(1, run.config.num_intervals(tasks_lib.CHUNK_HORIZON))
        self.bar.set_postfix_str(run.label)

    def callback(self, env_steps_per_agent: int) -> None:
        """driver.run_training's on_interval (at the start, inside and after every interval): the
        run's agents are at `env_steps_per_agent`. Without the bar (a log file, a device call), a
        line at each evaluation's step count instead."""
        steps = env_steps_per_agent * self._run_agents
        at_evaluation = self._per_interval and env_steps_per_agent % self._per_interval == 0
        if not self.enabled and steps > self._run_steps and at_evaluation:
            self.log(
                f"  {self._run_label}: {env_steps_per_agent:,} of {self._per_agent:,} env steps per agent, "
                f"{time.time() - self._run_started:.0f} s into this command's part of the run"
            )
        self._advance(max(0, steps - self._run_steps))
        self._run_steps = max(steps, self._run_steps)

    def finish(self, run: PlannedRun) -> None:
        self._advance(max(0, run.work - self._run_steps))

    def remaining(self) -> str:
        """Time left at this process's measured rate (env steps of all agents per second)."""
        gained, left = self.done - self.initial, self.total - self.done
        if left <= 0:
            return "all runs done"
        if gained <= 0:
            return f"{left:,} env steps left"
        seconds = left * (time.time() - self.started) / gained
        return f"{left:,} env steps left, about {format_hours(seconds)} at this process's rate"

    def close(self) -> None:
        self.bar.close()


def execute_run(run: PlannedRun, loaders: Loaders, progress: Progress, deadline: float | None = None) -> str:
    """Run (or continue) one run to its end under its lock.

    'skipped' when it was done already, 'busy' when another live process
    holds its lock (another experiment command is running it), 'paused' when it
    stopped at an evaluation before `deadline` (driver.run_training) with intervals left.
    """
    with lock_lib.held(run.directory) as ok:
        return _execute_locked(run, loaders, progress, deadline) if ok else "busy"


def _execute_locked(run: PlannedRun, loaders: Loaders, progress: Progress, deadline: float | None) -> str:
    status = plan_lib.run_status(run)
    if status == "done":
        return "skipped"
    if status == "fresh":
        plan_lib.clear_unfinished(run)
    cfg = dataclasses.replace(run.config, resume=status == "resume")
    progress.start(run)
    result = driver.run_training(
        cfg,
        loaders.env(run.env) if cfg.physics == "mjx" else loaders.env(run.env, engine=cfg.physics),
        loaders.policy(cfg),
        run.directory,
        progress=False,
        on_interval=progress.callback,
        deadline=deadline,
    )
    if result.intervals_left:
        return "paused"
    progress.finish(run)
    wall = max(rows[-1]["wall_time"] for rows in result.rows.values())
    plan_lib.mark_done(run, wall)
    return "resumed" if status == "resume" else "ran"


def run_plan(
    plan: list[PlannedRun],
    loaders: Loaders,
    *,
    progress: bool = True,
    log: Callable[[str], None] = print,
    deadline: float | None = None,
) -> dict[str, str]:
    """Every run of the plan in order; returns run label -> 'skipped' / 'resumed' / 'ran' / 'busy' /
    'paused'. With a `deadline` (a time.time()), a run stops at the evaluation before it would pass
    it ('paused', resumable) and no later run starts."""
    bar = Progress(plan, progress, log)
    outcome: dict[str, str] = {}
    try:
        for i, run in enumerate(plan):
            t0 = time.time()
            if plan_lib.run_status(run) != "done":
                log(
                    f"[{i + 1}/{len(plan)}] {run.label}: starting; its first evaluation and interval compile "
                    "their programs first (minutes on a CPU, unless the compile cache has them)"
                )
            outcome[run.label] = execute_run(run, loaders, bar, deadline)
            if outcome[run.label] == "paused":
                log(
                    f"[{i + 1}/{len(plan)}] {run.label}: stopped at its last evaluation before the time limit; "
                    "give the same command again to continue from its checkpoint"
                )
                break
            if outcome[run.label] == "busy":
                log(
                    f"[{i + 1}/{len(plan)}] {run.label}: another process is running it "
                    f"(pid {(lock_lib.holder(run.directory) or {}).get('pid', '?')}); going on to the next run"
                )
            elif outcome[run.label] != "skipped":
                log(
                    f"[{i + 1}/{len(plan)}] {run.label}: {outcome[run.label]} in {time.time() - t0:.0f} s; "
                    f"{bar.remaining()}"
                )
    except KeyboardInterrupt:
        log("stopped: give the same command again to continue from the last checkpoints")
        raise
    finally:
        bar.close()
    return outcome


def format_hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min"
