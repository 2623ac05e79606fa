"""Markdown tables of an experiment, drawn from its summary (dlsrl_jax/experiments/summary.py).

Every number is "value [low, high]": the statistic on all seeds and reporting
episodes and its 95 % bootstrap interval over seeds and episodes
(dlsrl_jax/stats.py). Success and its differences are in percent (points),
lengths in control steps, reductions in percent of the reference's length.
"""

from __future__ import annotations

from configs import experiments as exp_cfg


def _pct(est: dict | None) -> str:
    if est is None:
        return "not reached"
    return f"{100 * est['value']:.1f} [{100 * est['low']:.1f}, {100 * est['high']:.1f}]"


def _num(est: dict | None) -> str:
    if est is None or est["value"] != est["value"]:  # NaN: no successful episode
        return "n/a"
    return f"{est['value']:.1f} [{est['low']:.1f}, {est['high']:.1f}]"


def _triple_pct(v: list | None, signed: bool = True) -> str:
    if v is None:
        return "not reached"  # by both arms (a comparison waits for the last budget)
    if v[0] != v[0]:
        return "n/a"
    sign = "+" if signed else ""
    return f"{100 * v[0]:{sign}.1f} [{100 * v[1]:{sign}.1f}, {100 * v[2]:{sign}.1f}]"


def _seeds(arm: dict) -> str:
    done = "" if arm["complete"] else ", arm unfinished"
    return f"{len(arm['seeds'])} x {arm['episodes']}{done}"


def _per_seed(est: dict) -> str:
    return ", ".join(f"{100 * v:.0f}" for v in est["per_seed"])


def curves_table(env: str, arms: list[dict], budgets: list[float]) -> list[str]:
    """Success at the budgets, AUC and fluctuation, one row per arm of `env`."""
    cols = " | ".join(f"success at {int(b):,}" for b in budgets)
    lines = [
        f"| arm | seeds x episodes | {cols} | AUC 0-{int(budgets[-1]):,} | fluctuation | "
        "fall after the peak | final, per seed |",
        "|" + " --- |" * (len(budgets) + 6),
    ]
    for a in arms:
        cells = " | ".join(_pct(a["at_budget"][str(int(b))]) for b in budgets)
        fluct = "-" if a["fluctuation"] is None else _pct(a["fluctuation"])
        fall = "-" if a.get("fall_after_peak") is None else _pct(a["fall_after_peak"])
        lines.append(
            f"| {a['label']} | {_seeds(a)} | {cells} | {_pct(a['auc'])} | {fluct} | {fall} | "
            f"{_per_seed(a['success'])} |"
        )
    return lines


def lengths_table(env: str, arms: list[dict]) -> list[str]:
    """Table I: success and mean episode length (all, successful only) at the last evaluation."""
    lines = [
        "| arm | seeds x episodes | env steps | success (%) | mean length, all episodes | "
        "mean length, successful episodes |",
        "|" + " --- |" * 6,
    ]
    for a in arms:
        lines.append(
            f"| {a['label']} | {_seeds(a)} | {int(a['final_steps']):,} | {_pct(a['success'])} | "
            f"{_num(a['length'])} | {_num(a['length_successful'])} |"
        )
    return lines


def comparisons_table(comparisons: list[dict], lengths: bool) -> list[str]:
    """Paired contrasts of arm vs reference (same reporting episodes, seeds drawn apart)."""
    if lengths:
        head = (
            "| arm vs reference | success difference (points) | length reduction, all (%) | "
            "length reduction, successful (%) |"
        )
        rows = [
            f"| {c['arm']} vs {c['reference']} | {_triple_pct(c['final_success'])} | "
            f"{_triple_pct(c['length_reduction'])} | {_triple_pct(c['length_successful_reduction'])} |"
            for c in comparisons
        ]
        return [head, "| --- | --- | --- | --- |", *rows]
    head = "| arm vs reference | success difference at the last budget (points) | AUC difference (points) |"
    rows = [
        f"| {c['arm']} vs {c['reference']} | {_triple_pct(c['success_at_last_budget'])} | {_triple_pct(c['auc'])} |"
        for c in comparisons
    ]
    return [head, "| --- | --- | --- |", *rows]


def selection_table(arms: list[dict], comparisons: list[dict], budget: float) -> list[str]:
    """Success on the selection episodes at the last budget: what a choice of settings reads."""
    versus = {c["arm"]: c for c in comparisons}
    lines = [
        f"| arm | selection success at {int(budget):,} | per seed | fall after the peak | "
        "vs reference (points) | reference ahead |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for a in arms:
        est, c = a.get("selection_at_last_budget"), versus.get(a["label"], {})
        diff = c.get("selection_at_last_budget")
        ahead = "-" if diff is None else ("yes" if diff[0] < 0 else "no")
        vs = "-" if diff is None else f"{_triple_pct(diff)} vs {c['reference']}"
        fall = a.get("selection_fall_after_peak")
        lines.append(
            f"| {a['label']} | {_pct(est)} | {'-' if est is None else _per_seed(est)} | {_pct(fall)} | {vs} | {ahead} |"
        )
    return lines


def experiment_markdown(
    experiment: exp_cfg.Experiment, scale: exp_cfg.Scale, summary: dict, budgets: dict[str, list[float]], header: dict
) -> str:
    """The experiment's tables, one section per task, with what produced them."""
    lines = [
        f"# {experiment.title} ({scale.name} scale)",
        "",
        f"Paper: {experiment.claim}.",
        "",
        f"Base policies: {experiment.generator}. Eval seed {header['eval_seed']}; every number is over "
        "the reporting episodes (docs/RESULTS.md, Protocol): value [95 % bootstrap interval over seeds "
        "and episodes]; differences are paired by episode. Machine: "
        f"{header['machine']}; wall time of the runs: {header['wall_time']}.",
        "",
    ]
    for env in dict.fromkeys(a["env"] for a in summary["arms"]):
        arms = [a for a in summary["arms"] if a["env"] == env]
        comps = [c for c in summary["comparisons"] if c["env"] == env]
        lines += [f"## {env}", ""]
        lines += lengths_table(env, arms) if experiment.table == "lengths" else curves_table(env, arms, budgets[env])
        if comps:
            lines += ["", *comparisons_table(comps, experiment.table == "lengths")]
        if experiment.chooses_settings:
            lines += [
                "",
                f"Selection episodes (what the choice reads; {experiment.claim}):",
                "",
                *selection_table(arms, comps, budgets[env][-1]),
            ]
        lines.append("")
    return "\n".join(lines)
