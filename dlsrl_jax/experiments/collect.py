"""An experiment's results as arrays: per arm, success and length over (seed, evaluation, episode).

An *arm* is a (task, method, sweep setting): one curve of a figure or one row
of a table. Its seeds may come from several runs (seed groups); they are
stacked at the evaluation points every one of them reached.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dlsrl_jax import driver
from dlsrl_jax import io as io_lib
from dlsrl_jax.experiments import plan as plan_lib
from dlsrl_jax.experiments.plan import PlannedRun


@dataclasses.dataclass(frozen=True)
class Arm:
    """One arm's reporting-episode results: success and length (S, P, E) at env steps (P,).

    `selection` is the same arm's success on its selection episodes (S, P, E_sel),
    for choices of settings; None when a metrics row predates per-episode
    selection results.
    """

    env: str
    label: str  # the method, and the sweep setting when it has one ("dlsrl_lambda lambda_inj=0.03")
    algo: str
    steps: np.ndarray
    success: np.ndarray
    length: np.ndarray
    seeds: tuple[int, ...]
    complete: bool  # every run of the arm has finished
    selection: np.ndarray | None = None

    @property
    def is_base(self) -> bool:
        return self.algo == "base"


def _agent_arrays(rows: list[dict]) -> tuple[np.ndarray, ...]:
    """(steps (P,), success (P, E), length (P, E), selection success (P, E_sel) or None) of one agent."""
    missing = [r["env_steps"] for r in rows if "reporting_success" not in r]
    if missing:
        raise ValueError(
            f"metrics rows at env steps {missing} have no per-episode results "
            "(written before the evaluation protocol); rerun them"
        )
    return (
        np.asarray([r["env_steps"] for r in rows], np.float64),
        np.asarray([r["reporting_success"] for r in rows], np.float64),
        np.asarray([r["reporting_length"] for r in rows], np.float64),
        np.asarray([r["selection_success"] for r in rows], np.float64)
        if all("selection_success" in r for r in rows)
        else None,
    )


def _stack(env: str, label: str, algo: str, agents: list[tuple[int, list[dict]]], complete: bool) -> Arm:
    arrays = [(seed, *_agent_arrays(rows)) for seed, rows in agents]
    n = min(a[1].size for a in arrays)
    steps = arrays[0][1][:n]
    for seed, s, *_ in arrays:
        if not np.array_equal(s[:n], steps):
            raise ValueError(
                f"{env} {label}: seed {seed} was evaluated at other env steps ({s[:n].tolist()} vs {steps.tolist()})"
            )
    selection = None if any(a[4] is None for a in arrays) else np.stack([a[4][:n] for a in arrays])
    return Arm(
        env=env,
        label=label,
        algo=algo,
        steps=steps,
        success=np.stack([a[2][:n] for a in arrays]),
        length=np.stack([a[3][:n] for a in arrays]),
        seeds=tuple(a[0] for a in arrays),
        complete=complete,
        selection=selection,
    )


def collect_arms(plan: list[PlannedRun]) -> list[Arm]:
    """The arms of the plan that have results so far, in plan order (task by task)."""
    found: dict[tuple[str, str], dict] = {}
    for run in plan:
        done = (run.directory / plan_lib.DONE_FILE).exists()
        for agent in driver.enumerate_agents(run.config, run.directory):
            rows = io_lib.read_metrics(agent.directory / "metrics.jsonl")
            setting = "" if not agent.setting else " " + driver.setting_label(agent)
            key = (run.env, run.method + setting)
            entry = found.setdefault(key, {"algo": run.config.algo, "agents": [], "complete": True})
            entry["complete"] &= done
            if rows:
                entry["agents"].append((agent.seed, rows))
    return [
        _stack(env, label, e["algo"], e["agents"], e["complete"]) for (env, label), e in found.items() if e["agents"]
    ]


def base_success(arms: list[Arm], env: str) -> float | None:
    """The frozen base policy's reporting success on `env` (its own run, else any run's first row)."""
    for arm in arms:
        if arm.env == env and arm.is_base:
            return float(arm.success[:, 0].mean())
    for arm in arms:
        if arm.env == env:
            return float(arm.success[:, 0].mean())
    return None
