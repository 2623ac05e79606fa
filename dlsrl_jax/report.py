"""Plots of a run and of a sweep, drawn from metrics.jsonl rows.

success.png: evaluation success rate vs env steps, with the frozen base
policy's success (the first row, env_steps 0) as a horizontal dashed line,
like the paper's figures, and the evaluation `checkpoints/best` holds starred. The sweep plot shows, per hyperparameter setting,
the mean over seeds with a +-1 std band; an experiment's figure
(`plot_experiment`, python -m dlsrl_jax.experiments) the mean over seeds and
episodes with a 95 % bootstrap band per task.
"""

from __future__ import annotations

import pathlib
import textwrap

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _curve(rows: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    steps = np.asarray([r["env_steps"] for r in rows], np.float64)
    success = np.asarray([r["success_rate"] for r in rows], np.float64)
    return steps, success


def base_success(rows: list[dict]) -> float | None:
    """The frozen base policy's success (the row marked `base`, else the first row)."""
    for r in rows:
        if r.get("policy") == "base":
            return float(r["success_rate"])
    return float(rows[0]["success_rate"]) if rows else None


def draw_success(rows: list[dict], title: str = "", best: dict | None = None):
    """success.png's figure of one run: reporting success per evaluation (the legend says how many
    episodes each point holds), the base policy dashed and `best` (the row checkpoints/best
    holds, chosen on the selection episodes) starred."""
    fig, ax = plt.subplots(figsize=(6, 4))
    if rows:
        steps, success = _curve(rows)
        episodes = len(rows[-1].get("reporting_success", []))
        label = rows[-1].get("algo", "agent") + (f" ({episodes} reporting episodes per point)" if episodes else "")
        ax.plot(steps, 100 * success, marker="o", ms=3, label=label)
        base = base_success(rows)
        if base is not None:
            ax.axhline(100 * base, ls="--", color="gray", label="base policy")
    if best is not None:
        chosen = len(best.get("selection_success", []))
        ax.plot(
            [best["env_steps"]],
            [100 * best["success_rate"]],
            ls="none",
            marker="*",
            ms=14,
            color="tab:red",
            label=f"checkpoints/best (chosen on {chosen} selection episodes: {100 * best['selection_success_rate']:.0f} %)",
        )
    _finish(ax, title, legend_loc="best")  # where it hides the fewest points, the star included
    fig.tight_layout()
    return fig


def plot_success(rows: list[dict], path: str | pathlib.Path, title: str = "", best: dict | None = None) -> pathlib.Path:
    """success.png of one run (`draw_success`)."""
    path = pathlib.Path(path)
    fig = draw_success(rows, title, best)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def aggregate(runs: list[list[dict]], key: str = "success_rate") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std of `key` (reporting success by default) over runs at the env steps all reached."""
    n = min(len(r) for r in runs)
    steps = np.asarray([r["env_steps"] for r in runs[0][:n]], np.float64)
    success = np.asarray([[row[key] for row in r[:n]] for r in runs], np.float64)
    return steps, success.mean(axis=0), success.std(axis=0)


def plot_sweep(groups: dict[str, list[list[dict]]], path: str | pathlib.Path, title: str = "") -> pathlib.Path:
    """Aggregate plot: one mean +- std curve per setting (label -> runs over seeds)."""
    path = pathlib.Path(path)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    bases = []
    for label, runs in groups.items():
        runs = [r for r in runs if r]
        if not runs:
            continue
        steps, mean, std = aggregate(runs)
        (line,) = ax.plot(steps, 100 * mean, label=f"{label} (n={len(runs)})")
        ax.fill_between(steps, 100 * (mean - std), 100 * (mean + std), color=line.get_color(), alpha=0.2)
        bases.extend(base_success(r) for r in runs)
    if bases:
        ax.axhline(100 * float(np.mean(bases)), ls="--", color="gray", label="base policy")
    _finish(ax, title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# Characters of the default title font that fit one inch of figure width, with a margin.
_TITLE_CHARS_PER_INCH = 9


def plot_experiment(panels: list[dict], path: str | pathlib.Path, title: str = "") -> pathlib.Path:
    """An experiment's figure, drawn like the paper's: one panel per task, per arm the mean success
    over seeds and episodes with its 95 % interval as a band, the frozen base policy dashed.

    panels: [{"title": task, "base": base success or None, "curves": [{"label", "steps", "mean",
    "low", "high", "seeds"}]}], success as fractions (drawn in percent).
    """
    path = pathlib.Path(path)
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(5.5 * max(1, len(panels)), 4.2), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        for c in panel["curves"]:
            steps = np.asarray(c["steps"], np.float64)
            (line,) = ax.plot(
                steps, 100 * np.asarray(c["mean"]), marker="o", ms=3, label=f"{c['label']} (n={c['seeds']})"
            )
            ax.fill_between(
                steps, 100 * np.asarray(c["low"]), 100 * np.asarray(c["high"]), color=line.get_color(), alpha=0.2
            )
        if panel["base"] is not None:
            ax.axhline(100 * panel["base"], ls="--", color="gray", label="base policy")
        _finish(ax, panel["title"])
    if title:  # wrapped to the figure's width, so a one-panel figure keeps its whole title
        width = int(_TITLE_CHARS_PER_INCH * fig.get_figwidth())
        fig.suptitle(textwrap.fill(title, width=width, break_on_hyphens=False))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _finish(ax, title: str, legend_loc: str = "lower right") -> None:
    ax.set_xlabel("env steps")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(loc=legend_loc, fontsize=8)
