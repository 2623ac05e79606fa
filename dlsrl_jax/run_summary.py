"""What a run achieved, in its own folder: summary.json and summary.md.

The closing line train.py prints (base -> final, and `checkpoints/best`) goes to
stdout only, and the step `checkpoints/best` came from sits in an orbax metadata
file, so a folder alone would not say what its run achieved. Every agent's folder
therefore holds

- summary.json: the base policy, the final and the best evaluation, each with its
  env steps and its reporting and selection success; the episodes behind them; the
  env steps done and planned; the closing line; the software and machine of every
  invocation that wrote the run (dlsrl_jax/provenance.py);
- summary.md: the same, short, for a person.

Both are rewritten after every evaluation, so a stopped run's say where it stopped.
A sweep's root holds summary.md with one line per agent beside its summary.json
(the curves per setting, dlsrl_jax/driver.py `write_sweep_summary`).
"""

from __future__ import annotations

import dataclasses
import pathlib

from dlsrl_jax import io as io_lib
from dlsrl_jax import provenance

SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"


def base_row(rows: list[dict]) -> dict:
    """The frozen base policy's evaluation (the row marked base; the first row of a run)."""
    return next((r for r in rows if r.get("policy") == "base"), rows[0])


def best_row(rows: list[dict]) -> dict | None:
    """The evaluation `checkpoints/best` holds: the first agent row with the highest selection
    success (dlsrl_jax/driver.py `_save_if_best`); None without selection episodes."""
    best = None
    for row in rows:
        score = row.get("selection_success_rate")
        if row.get("policy") != "base" and score is not None:
            if best is None or score > best["selection_success_rate"]:
                best = row
    return best


def closing_line(name: str, directory: pathlib.Path, rows: list[dict], selection_episodes: int, eval_seed: int) -> str:
    """One agent's result: the base policy, the final policy and checkpoints/best, each on the
    reporting episodes, with the run's wall time (every invocation of a resumed run)."""
    final = rows[-1]
    text = (
        f"{name}: base {100 * base_row(rows)['success_rate']:.0f}% -> final {100 * final['success_rate']:.0f}% "
        f"on {len(final['reporting_success'])} reporting episodes (eval seed {eval_seed}), "
        f"{final['env_steps']} env steps"
    )
    best = best_row(rows)
    if best is not None:
        text += (
            f"; checkpoints/best (chosen on {selection_episodes} selection episodes: "
            f"{100 * best['selection_success_rate']:.0f}% at {best['env_steps']} env steps) "
            f"{100 * best['success_rate']:.0f}% on the reporting ones"
        )
    return text + f", {final['wall_time']:.0f} s -> {directory}"


@dataclasses.dataclass(frozen=True)
class RunFacts:
    """What a summary says beside the rows: the run and where its numbers come from."""

    title: str  # e.g. "dlsrl on lift_mjx (diffusion base policy)"
    eval_seed: int
    selection_episodes: int
    planned_env_steps: int  # per agent, the whole run (whole intervals)
    checkpoints: bool  # whether checkpoints/best is saved (not with --no-checkpoints)
    versions: list[dict]  # config.json's provenance records, one per invocation that changed them


def _point(row: dict | None) -> dict | None:
    """An evaluation as the summary gives it: env steps, reporting and selection success."""
    if row is None:
        return None
    return {
        "env_steps": row["env_steps"],
        "success_rate": row["success_rate"],
        "selection_success_rate": row.get("selection_success_rate"),
    }


def summary(name: str, directory: pathlib.Path, rows: list[dict], facts: RunFacts) -> dict:
    """summary.json's content for one agent."""
    done = rows[-1]["env_steps"]
    return {
        "run": name,
        "title": facts.title,
        "env_steps_done": done,
        "env_steps_planned": facts.planned_env_steps,
        "finished": done >= facts.planned_env_steps,
        "episodes": {
            "eval_seed": facts.eval_seed,
            "reporting": len(rows[-1]["reporting_success"]),
            "selection": facts.selection_episodes,
        },
        "base": _point(base_row(rows)),
        "final": _point(rows[-1]),
        "best": _point(best_row(rows)),
        "best_saved": facts.checkpoints and best_row(rows) is not None,
        "wall_time": rows[-1]["wall_time"],
        "closing_line": closing_line(name, directory, rows, facts.selection_episodes, facts.eval_seed),
        "software": [provenance.software_of(v) for v in facts.versions],
        "machine": [provenance.machine_of(v) for v in facts.versions],
    }


def _percent(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def markdown(s: dict) -> str:
    """summary.md of one agent's summary.json content."""
    episodes = s["episodes"]
    state = "finished" if s["finished"] else "stopped; `--resume` continues it"
    done = f"{s['env_steps_done']:,} of {s['env_steps_planned']:,} env steps ({state})"
    if s["env_steps_planned"] == 0:
        done = "The frozen base policy's evaluation only"
    lines = [
        f"# {s['title']}, {s['run']}",
        "",
        f"{done}. Every evaluation plays {episodes['reporting']} reporting and {episodes['selection']} "
        f"selection episodes of eval seed {episodes['eval_seed']}.",
        "",
        "| | env steps | reporting success | selection success |",
        "| --- | ---: | ---: | ---: |",
    ]
    best = "best (`checkpoints/best`)" if s["best_saved"] else "best (not saved: --no-checkpoints)"
    for label, key in (("base policy", "base"), ("final", "final"), (best, "best")):
        p = s[key]
        if p is not None:
            lines.append(
                f"| {label} | {p['env_steps']:,} | {_percent(p['success_rate'])} | "
                f"{_percent(p['selection_success_rate'])} |"
            )
    lines += ["", s["closing_line"], ""]
    lines += [f"Software: {provenance.describe(v)}" for v in s["software"]]
    lines += [f"Machine: {provenance.describe(v)}" for v in s["machine"]]
    return "\n".join(lines) + "\n"


def write(name: str, directory: pathlib.Path, rows: list[dict], facts: RunFacts) -> dict:
    """summary.json and summary.md in an agent's folder; returns the summary."""
    s = summary(name, directory, rows, facts)
    io_lib.write_json(directory / SUMMARY_JSON, s)
    _write_text(directory / SUMMARY_MD, markdown(s))
    return s


def write_sweep_markdown(directory: pathlib.Path, title: str, summaries: list[dict]) -> None:
    """summary.md at a sweep's root: every agent's closing line, then the software and machine."""
    lines = [f"# {title}: {len(summaries)} agents", "", "Each agent's folder holds its own summary.md.", ""]
    lines += [f"- {s['closing_line']}" for s in summaries]
    if summaries:
        lines += [""] + [f"Software: {provenance.describe(v)}" for v in summaries[0]["software"]]
        lines += [f"Machine: {provenance.describe(v)}" for v in summaries[0]["machine"]]
    _write_text(directory / SUMMARY_MD, "\n".join(lines) + "\n")


def _write_text(path: pathlib.Path, text: str) -> None:
    """Replace a text file atomically (a reader never sees half of it)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
