"""What an experiment writes beside its run folders: summary.json, <name>.md, <name>.png.

Drawn from whatever the run folders hold at the time (a stopped experiment
gives partial tables, whose unfinished arms are marked so), so they can be redrawn at any point.
"""

from __future__ import annotations

import pathlib

from configs import experiments as exp_cfg
from dlsrl_jax import io as io_lib
from dlsrl_jax import report as report_lib
from dlsrl_jax.experiments import collect, tables
from dlsrl_jax.experiments import plan as plan_lib
from dlsrl_jax.experiments import summary as summary_lib
from dlsrl_jax.experiments.plan import PlannedRun


def budgets_of(plan: list[PlannedRun], scale: exp_cfg.Scale) -> dict[str, list[float]]:
    """Per task, the env-step budgets: the scale's fractions of its trained runs' steps."""
    out: dict[str, list[float]] = {}
    for run in plan:
        if run.config.algo != "base" and run.env not in out:
            out[run.env] = [float(round(f * run.config.steps)) for f in scale.budget_fractions]
    for run in plan:
        out.setdefault(run.env, [0.0])
    return out


def _header(plan: list[PlannedRun], eval_seed: int) -> dict:
    """Machine and the runs' wall time (from run_done.json), for the tables' header."""
    walls = [
        io_lib.read_json(r.directory / plan_lib.DONE_FILE)["wall_time"]
        for r in plan
        if (r.directory / plan_lib.DONE_FILE).exists()
    ]
    done = len(walls) == len(plan)
    wall = f"{sum(walls) / 3600:.2f} h over {len(walls)} runs" + (
        "" if done else f" ({len(plan) - len(walls)} not finished)"
    )
    return {"eval_seed": eval_seed, "machine": _machines(plan), "wall_time": wall}


def _machines(plan: list[PlannedRun]) -> str:
    """The devices the trained runs recorded in their config.json (provenance.record), not the host
    drawing the report: a table redrawn on a laptop from runs made on a GPU names the GPU."""
    seen = []
    for r in plan:
        cfg_path = r.directory / "config.json"
        if not cfg_path.exists():
            continue
        cfg = io_lib.read_json(cfg_path)
        if "backend" not in cfg:
            continue  # not a trained run's record
        # a run saved before config.json recorded `versions` names only its backend
        for v in cfg.get("versions") or [{}]:
            kind = v.get("device_kind", "device not recorded")
            name = f"{v.get('cpu', '?')} CPU" if kind == "cpu" else kind
            name += f", jax {v.get('jax', '?')} {cfg['backend']}"
            if name not in seen:
                seen.append(name)
    return "; ".join(seen) if seen else "not recorded (no trained run has its config.json yet)"


def figure_panels(summary: dict, arms: list[collect.Arm]) -> list[dict]:
    """One panel per task: trained arms as mean curves with bands, the base policy as its line."""
    panels = []
    for env in dict.fromkeys(a["env"] for a in summary["arms"]):
        curves = [
            dict(
                label=a["label"],
                steps=a["steps"],
                seeds=len(a["seeds"]),
                mean=[c["value"] for c in a["curve"]],
                low=[c["low"] for c in a["curve"]],
                high=[c["high"] for c in a["curve"]],
            )
            for a in summary["arms"]
            if a["env"] == env and a["algo"] != "base"
        ]
        panels.append({"title": env, "base": collect.base_success(arms, env), "curves": curves})
    return panels


def write_outputs(
    experiment: exp_cfg.Experiment, scale: exp_cfg.Scale, plan: list[PlannedRun], out: pathlib.Path, eval_seed: int
) -> dict[str, pathlib.Path]:
    """summary.json, the markdown tables and the figure of what the plan's runs hold now."""
    arms = collect.collect_arms(plan)
    if not arms:
        return {}
    budgets = budgets_of(plan, scale)
    summary = summary_lib.summarise(arms, budgets, experiment.comparisons)
    paths = {
        "summary": out / "summary.json",
        "table": out / f"{experiment.name}.md",
        "figure": out / f"{experiment.name}.png",
    }
    io_lib.write_json(
        paths["summary"],
        {"experiment": experiment.name, "scale": scale.name, "eval_seed": eval_seed, "budgets": budgets, **summary},
    )
    paths["table"].write_text(tables.experiment_markdown(experiment, scale, summary, budgets, _header(plan, eval_seed)))
    report_lib.plot_experiment(
        figure_panels(summary, arms), paths["figure"], f"{experiment.title} ({scale.name} scale)"
    )
    return paths
