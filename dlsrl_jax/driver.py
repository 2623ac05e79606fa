"""Many agents in one compiled program, and the host-side driver of every run.

A run is always a *stack* of agents: a plain run is a stack of one. The stack
is the grid of `--sweep NAME=V1,V2,...` settings (any float hyperparameter of
configs.train.FLOAT_HPARAMS, several names make a grid) times `--seeds`
consecutive seeds starting at `--seed`. Float hyperparameters are stacked into
an `algos.hparams.Hparams` pytree and states into a stacked `loop.TrainState`; the
interval program vmaps over both, so 4 lambda_inj values x 3 seeds = 12 agents
train in one compiled program.

The driver (`run_training`) is the only host loop: it calls the compiled
interval, evaluates, writes metrics/plots/checkpoints, and shows progress.
Everything stochastic lives in the agents' keys, so a run is a pure function
of its config: same seed, same numbers; resuming from `checkpoints/latest`
continues exactly as if the run had not stopped.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import pathlib
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from configs import train as config_lib
from configs.train import INJECTING_ALGOS, TrainConfig
from dlsrl_jax import distributed, generator, interrupt, provenance, run_folder, run_summary
from dlsrl_jax import episodes as episodes_lib
from dlsrl_jax import io as io_lib
from dlsrl_jax import loop as loop_lib
from dlsrl_jax import progress as progress_lib
from dlsrl_jax import report as report_lib
from dlsrl_jax.algos.hparams import stack_hparams


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN/inf; raised on the host at the end of the interval."""


# --resume of a run folder made with other settings (a RunFolderError, so a ValueError)
ResumeMismatchError = run_folder.ResumeMismatchError


@dataclasses.dataclass(frozen=True)
class AgentRun:
    name: str
    seed: int
    hparams: dict[str, float]
    setting: dict[str, float]  # the swept values only
    directory: pathlib.Path


def _fmt(v: float) -> str:
    return np.format_float_positional(v, trim="-")


def load_base_policy(cfg: TrainConfig):
    """The frozen generator of a run; the generator's own clear error when its checkpoint is missing."""
    if cfg.policy_path:
        policy = generator.load_policy(cfg.policy_path)
    else:
        policy = generator.load(cfg.env, cfg.generator)
    if policy.kind != cfg.generator:
        raise ValueError(
            f"the base policy at {cfg.policy_path} is a {policy.kind} policy, but --generator={cfg.generator}"
        )
    if cfg.sample_steps:
        policy = policy.with_sample_steps(cfg.sample_steps)
    return policy


def enumerate_agents(cfg: TrainConfig, out_dir: pathlib.Path) -> list[AgentRun]:
    """The grid of sweep settings x seeds; a lone agent writes into out_dir itself."""
    names = [n for n, _ in cfg.sweep]
    grids = list(itertools.product(*[vals for _, vals in cfg.sweep])) or [()]
    runs = []
    single = len(grids) == 1 and not names and cfg.seeds == 1
    for values in grids:
        setting = dict(zip(names, values))
        for i in range(cfg.seeds):
            seed = cfg.seed + i
            hp = {**cfg.float_hparams(), **setting}
            label = "_".join(f"{n}={_fmt(v)}" for n, v in setting.items())
            name = f"{label}_seed={seed}" if label else f"seed={seed}"
            runs.append(
                AgentRun(
                    name=name, seed=seed, hparams=hp, setting=setting, directory=out_dir if single else out_dir / name
                )
            )
    return runs


def setting_label(run: AgentRun) -> str:
    return ", ".join(f"{n}={_fmt(v)}" for n, v in run.setting.items()) or "all seeds"


IDENTITY_OMITTED_AT_DEFAULT = {
    "matmul_dtype": "float32",
    "distill_decode": "per_step",
    "td_regulariser": "soft",
    "inj_ramp_updates": 0.0,
    "dppo_microbatch": 0,
    "physics": "mjx",
    **config_lib.LEGACY_VALUES,
}

# The published adapter's own settings: they define the computation only with --adapter=published.
PUBLISHED_ADAPTER_FIELDS = (
    "latent_critic_input",
    "adapter_schedule_origin",
    "gate_max",
    "gate_logit_scale",
    "gate_logit_bias",
    "feature_scale",
    "feature_init_std",
    "control_log_std_init",
    *config_lib.TASK_ADAPTER_FIELDS,
)


# The u branch's settings: they define the computation only for an algorithm that injects.
INJECTION_FIELDS = (
    "lambda_inj",
    "inj_ramp_updates",
    "u_dim",
    "mapper_width",
    "per_token_features",
    "mapper_bound",
    "inject_blocks",
    "adapter",
    *PUBLISHED_ADAPTER_FIELDS,
)


def _relevant(identity: dict) -> dict:
    """An identity without the settings its computation does not read: the u branch's where its
    algorithm has none, the published adapter's with the plain one, and the distillation count
    where distillation is not on DSRL's schedule."""
    drop = set()
    if identity.get("algo") not in INJECTING_ALGOS:
        drop.update(INJECTION_FIELDS)
    if identity.get("adapter", "plain") == "plain":
        drop.update(PUBLISHED_ADAPTER_FIELDS)
    if identity.get("distill_schedule", "per_update") == "per_update":
        drop.add("distill_steps")
    return {k: v for k, v in identity.items() if k not in drop}


def config_identity(cfg: TrainConfig) -> dict:
    """The config fields that define the computation (not where/whether to resume).

    The u branch's settings are left out for the algorithms without one (base, dsrl, ...),
    so that a change of, say, the preset's lambda_inj does not orphan their runs.
    """
    d = cfg.to_json()
    # where it runs, not what: the evaluation's split over CPU devices changes only the last bits
    # of a float, as another host does (dlsrl_jax/host_devices.py)
    for k in ("out", "resume", "checkpoints", "eval_devices"):
        d.pop(k, None)
    # Fields added after runs were made are left out at their default value, so those runs
    # (whose saved identity lacks them) still resume and still count as done.
    for k, default in IDENTITY_OMITTED_AT_DEFAULT.items():
        if d.get(k) == default:
            d.pop(k)
    return _relevant(d)


def identity_matches(saved: dict | None, cfg: TrainConfig) -> bool:
    """Whether a saved identity (config.json's) stands for `cfg`'s computation.

    Identities saved before the u branch's settings were left out for the algorithms
    without one still carry them; they are ignored on both sides.
    """
    return saved is not None and _relevant(config_lib.with_current_names(saved)) == config_identity(cfg)


def _host_scalars(tree: dict, i: int) -> dict[str, float]:
    return {k: float(np.asarray(v)[i]) for k, v in tree.items()}


@dataclasses.dataclass
class RunResult:
    agents: list[AgentRun]
    rows: dict[str, list[dict]]  # agent name -> metrics rows
    compile_counts: dict[str, int]
    wall_time: float
    env_steps_per_second: float  # all agents together, training intervals incl. evaluation
    intervals_left: int = 0  # training intervals not run (a stop at `deadline`); 0 when the run is done


def run_setup(
    cfg: TrainConfig, env, policy, out_dir: pathlib.Path, progress_ticks: int = 0, evaluation_progress: bool = False
):
    """A run's agents, their stacked hparams, its compiled programs and each agent's episodes.

    Shared by training and by anything that re-scores a run's agents (benchmarks/analyses/agent_at_init.py),
    so both see the same agents and the same reporting / selection episodes.
    """
    agents = enumerate_agents(cfg, out_dir)
    hp = stack_hparams([a.hparams for a in agents])
    programs = loop_lib.cached_programs(cfg, env, policy, progress_ticks, evaluation_progress)
    # each agent is scored on its training seed's episodes (paired with other methods' same seed)
    episodes = episodes_lib.agent_episodes(
        cfg.eval_seed, [a.seed for a in agents], cfg.eval_episodes, cfg.selection_episodes
    )
    return agents, hp, programs, episodes


def check_engine(cfg: TrainConfig, env) -> None:
    """ValueError where the env steps with another physics engine than cfg.physics asks for
    (an env without an `engine`, such as the tests' toy task, has no physics to check)."""
    engine = getattr(env, "engine", cfg.physics)
    if engine != cfg.physics:
        raise ValueError(
            f"the config asks for physics={cfg.physics!r} but the env steps with {engine!r}; "
            f"build it with envs.make({cfg.env!r}, engine={cfg.physics!r})"
        )


def run_training(
    cfg: TrainConfig,
    env,
    policy,
    out_dir: str | pathlib.Path,
    *,
    progress: bool = True,
    stop_after_intervals: int | None = None,
    placement: distributed.Placement | None = None,
    on_interval: Callable[[int], None] | None = None,
    deadline: float | None = None,
    stop: interrupt.SafeStop | None = None,
) -> RunResult:
    """Train every agent of `cfg`, writing each run folder; see io.py for the layout.

    Every evaluation runs the eval seed's reporting and selection episodes
    (dlsrl_jax/episodes.py) in one batch: the reporting ones give `success_rate`
    and the per-episode lists, the selection ones choose `checkpoints/best`.
    stop_after_intervals: stop (as if interrupted) after that many training
    intervals of this call; used to test resume.
    placement: how the state is spread over devices (dlsrl_jax.distributed;
    None: one device). The same compiled program runs either way; XLA
    partitions it from the shardings of its inputs.
    on_interval: called with the env steps per agent done so far, at the start,
    about 20 times inside every interval and after it (an experiment's progress
    bar; dlsrl_jax/progress.py). Progress changes no number.
    deadline: a time.time() by which this call should end. Before each training interval
    after its first, the run stops (its last checkpoint written, resumable) if the interval
    would end past it at the previous interval's duration, so a caller with a time limit
    stops at an evaluation instead of being killed inside an interval; `intervals_left`
    says how many remain.
    stop: Ctrl-C handling (dlsrl_jax/interrupt.py): the run raises RunInterrupted
    at the first safe point after one; None: Python's own KeyboardInterrupt.
    """
    check_engine(cfg, env)
    out_dir, stop = pathlib.Path(out_dir), stop or interrupt.NeverStops()
    stop.check(None)  # a Ctrl-C while the env and policy loaded: nothing written yet
    shown = progress_lib.RunProgress(progress, on_interval)
    agents, hp, programs, episodes = run_setup(cfg, env, policy, out_dir, shown.ticks, shown.shown)
    n_intervals = 0 if cfg.algo == "base" else cfg.num_intervals(policy.horizon)
    steps_per_interval = programs.iterations_per_interval * programs.env_steps_per_iteration
    start = time.time()
    run, point = _open_run_folder(cfg, agents, programs, policy, out_dir, n_intervals * steps_per_interval, stop)
    states, done_intervals, best, time_offset, rows = _initial_state(run, hp, point)
    states, hp, gen_params, episodes = place_arguments(placement, states, hp, policy.params, episodes)
    if rows is None:
        rows = _evaluate_base(run, (states, hp, gen_params, episodes), shown, start)
    run.stop.check(done_intervals * steps_per_interval)
    shown.start_training(
        n_intervals * steps_per_interval,
        done_intervals * steps_per_interval,
        programs.env_steps_per_iteration,
        f"{cfg.algo} {cfg.env} x{len(agents)}",
    )
    stop_at = n_intervals if stop_after_intervals is None else min(n_intervals, done_intervals + stop_after_intervals)
    try:
        states, train_seconds, train_steps, intervals_run = _train_intervals(
            run, (states, hp, gen_params, episodes), rows, best, range(done_intervals, stop_at), time_offset - start,
            shown, deadline,
        )  # fmt: skip
    finally:
        shown.close()
    _write_summaries(run, rows)
    if len(agents) > 1:
        write_sweep_summary(cfg, agents, rows, out_dir)
    compiles = {"train_interval": programs.train_interval._cache_size(), "evaluate": programs.evaluate._cache_size()}
    sps = train_steps / train_seconds if train_seconds else float("nan")
    left = n_intervals - done_intervals - intervals_run
    return RunResult(agents, rows, compiles, time.time() - start, env_steps_per_second=sps, intervals_left=left)


def _open_run_folder(cfg, agents, programs, policy, out_dir: pathlib.Path, planned_env_steps: int, stop):
    """(the run's fixed parts, where it resumes or None): the folder checked (`_check_run_folder`,
    before anything compiles) and its config.json files written."""
    latest = out_dir / "checkpoints" / "latest"
    point = _check_run_folder(cfg, agents, out_dir, latest)
    versions = _versions_record(out_dir, point is not None)
    run = _Run(cfg, agents, programs, latest, _summary_facts(cfg, planned_env_steps, versions), stop)
    with run.stop.writing():
        _write_run_configs(cfg, agents, out_dir, policy, versions)
    return run, point


@dataclasses.dataclass(frozen=True)
class _Run:
    """What the host loop of one run holds fixed: its config, agents, programs, checkpoint path,
    what its summaries say beside the rows, and its Ctrl-C handling."""

    cfg: TrainConfig
    agents: list[AgentRun]
    programs: Any
    latest: pathlib.Path
    facts: run_summary.RunFacts
    stop: interrupt.SafeStop


def _summary_facts(cfg: TrainConfig, planned_env_steps: int, versions: list[dict]) -> run_summary.RunFacts:
    """What every agent's summary says beside its rows (run_summary.py)."""
    return run_summary.RunFacts(
        title=f"{cfg.algo} on {cfg.env} ({cfg.generator} base policy)",
        eval_seed=cfg.eval_seed,
        selection_episodes=cfg.selection_episodes,
        planned_env_steps=planned_env_steps,
        checkpoints=cfg.checkpoints,
        versions=versions,
    )


def _write_summaries(run: _Run, rows: dict[str, list[dict]]) -> None:
    """Every agent's summary.json and summary.md (run_summary.py), and a sweep root's summary.md."""
    with run.stop.writing():
        summaries = [run_summary.write(a.name, a.directory, rows[a.name], run.facts) for a in run.agents]
        if len(run.agents) > 1:
            run_summary.write_sweep_markdown(out_dir_of(run.latest), run.facts.title, summaries)


def _train_intervals(run: _Run, args, rows, best, intervals: range, wall_offset, shown, deadline: float | None):
    """The training intervals `intervals` of a run, each with its evaluation, rows and checkpoints,
    and a safe point for Ctrl-C after it, stopping early before one that would end past `deadline`
    (run_training); returns (states, seconds spent, env steps of all agents done, intervals run)."""
    states, hp, gen_params, episodes = args
    steps_per_interval = run.programs.iterations_per_interval * run.programs.env_steps_per_iteration
    seconds, done, dt = 0.0, 0, None
    for interval in intervals:
        if deadline is not None and dt is not None and time.time() + dt > deadline:
            shown.say(f"stopping before interval {interval + 1}: it would end past the deadline; --resume continues")
            break
        t0 = time.time()
        states = _train_and_record(run, (states, hp, gen_params, episodes), rows, best, interval, wall_offset, shown)
        dt = time.time() - t0
        seconds, done = seconds + dt, done + 1
        succ = np.asarray([rows[a.name][-1]["success_rate"] for a in run.agents])
        shown.interval_done(
            (interval + 1) * steps_per_interval,
            sps=f"{steps_per_interval * len(run.agents) / dt:.0f}",
            success=f"{100 * succ.mean():.0f}%",
        )
        run.stop.check((interval + 1) * steps_per_interval)
    return states, seconds, done * steps_per_interval * len(run.agents), done


def _evaluate_base(run: _Run, args, shown, start: float):
    """The frozen base policy's evaluation rows (the first row of every agent), with its phase lines."""
    cfg, agents = run.cfg, run.agents
    parts = run.programs.evaluation_parts
    layout = "in one batch" if parts == 1 else f"split over {parts} CPU devices (--eval-devices)"
    shown.say(
        f"evaluating the frozen base policy: {cfg.eval_episodes} reporting + {cfg.selection_episodes} "
        f"selection episodes x {len(agents)} agents {layout} (the first evaluation compiles)"
    )
    shown.evaluating(cfg.eval_episodes + cfg.selection_episodes, len(agents), "base policy")
    try:
        # blocked on, so that the base rows' wall time covers the evaluation and not only its dispatch
        base_eval = jax.block_until_ready(run.programs.evaluate_base(*args))
    finally:
        shown.close_evaluation()
    with run.stop.writing():
        rows = _write_base_rows(cfg, agents, base_eval, time.time() - start)
    _write_summaries(run, rows)
    shown.phase_done(
        f"base policy: {100 * np.mean([r[0]['success_rate'] for r in rows.values()]):.1f} % reporting success"
    )
    return rows


def _train_and_record(run: _Run, args, rows: dict, best: dict, interval: int, wall_offset: float, shown):
    """One training interval and its evaluation: rows appended, best and latest checkpoints and the
    summaries saved (one stretch of writing, which a second Ctrl-C lets finish).

    wall_offset + time.time() is the run's wall time (earlier calls of a resumed run included).
    """
    cfg, agents, programs, latest = run.cfg, run.agents, run.programs, run.latest
    states, hp, gen_params, episodes = args
    t0 = time.time()
    states, m = jax.block_until_ready(programs.train_interval(states, hp, gen_params))
    t1 = time.time()
    shown.evaluating(cfg.eval_episodes + cfg.selection_episodes, len(agents), "evaluation", leave=False)
    try:
        ev = programs.evaluate(states, hp, gen_params, episodes)
        if programs.diagnose is not None:
            m = {**m, **programs.diagnose(states, hp, gen_params)}
        m, ev, counters = jax.device_get(
            (m, ev, (states.env_steps, states.iteration, states.updates, states.nonfinite_iteration))
        )
    finally:
        shown.close_evaluation()
    env_steps, iteration, updates, bad = (np.asarray(c) for c in counters)
    with run.stop.writing():
        _append_timing(
            out_dir_of(latest),
            interval=interval,
            agents=len(agents),
            env_steps=int(env_steps[0]),
            interval_env_steps=programs.iterations_per_interval * programs.env_steps_per_iteration,
            train_seconds=t1 - t0,
            eval_seconds=time.time() - t1,
            eval_parts=programs.evaluation_parts,
        )
        check_finite(agents, bad, programs.env_steps_per_iteration, latest if cfg.checkpoints else None)
        wall = wall_offset + time.time()
        _record_interval(cfg, agents, rows, best, states.params, ev, m, (env_steps, iteration, updates), wall)
        if cfg.checkpoints:
            io_lib.save_replacing(
                latest,
                states,
                {"intervals_done": interval + 1, "env_steps": int(env_steps[0]), "best": best, "wall_time": wall},
            )
        _write_summaries(run, rows)
    return states


TIMINGS_FILE = "timings.jsonl"


def out_dir_of(latest: pathlib.Path) -> pathlib.Path:
    """The run folder of its `checkpoints/latest` path."""
    return latest.parent.parent


def _append_timing(out_dir: pathlib.Path, **timing) -> None:
    """One line of the run folder's timings.jsonl: an interval's training and evaluation seconds
    (env steps per agent: at its end and in it), with the time it was written.

    Kept out of metrics.jsonl, whose rows are compared bit for bit across runs; a resumed run
    appends to it, so each call's throughput can be read from the folder (benchmarks/gpu).
    """
    io_lib.append_metrics(out_dir / TIMINGS_FILE, {**timing, "time": time.time()})


def _record_interval(
    cfg: TrainConfig,
    agents: list[AgentRun],
    rows: dict[str, list[dict]],
    best: dict,
    params,
    ev,
    m,
    counters,
    wall: float,
) -> None:
    """One metrics row per agent after an interval (and its best checkpoint, if it improved)."""
    env_steps, iteration, updates = counters
    for i, a in enumerate(agents):
        row = dict(
            env_steps=int(env_steps[i]),
            iteration=int(iteration[i]),
            updates=int(updates[i]),
            wall_time=wall,
            policy="agent",
            algo=cfg.algo,
            **evaluation_fields(ev, i, cfg.eval_episodes),
            **_host_scalars(m, i),
        )
        _append_row(cfg, a, rows, row)
        if cfg.checkpoints:
            _save_if_best(a, row, loop_lib.slice_agent(params, i), best)


def _initial_state(run: _Run, hp, point: ResumePoint | None):
    """(states, intervals done, best selection scores, wall time so far, rows; None: evaluate the base policy).

    A run resumed from checkpoints/latest restores it exactly; one resumed from the start of
    training begins from the initial state, with its base rows when every agent has one. Either
    rewrites each agent's metrics.jsonl to the rows it continues from (`_rewrite_rows`).
    """
    keys = loop_lib.agent_keys([a.seed for a in run.agents])
    no_best = {a.name: -1.0 for a in run.agents}
    if point is None:
        return run.programs.init(keys, hp), 0, no_best, 0.0, None
    if point.meta is None:
        _rewrite_rows(run, point.rows, 0)
        wall = 0.0 if point.rows is None else max(rows[0]["wall_time"] for rows in point.rows.values())
        return run.programs.init(keys, hp), 0, no_best, wall, point.rows
    like = jax.eval_shape(run.programs.init, keys, hp)
    states, meta = run_folder.restore_checkpoint(run.latest, like, out_dir_of(run.latest))
    _rewrite_rows(run, point.rows, int(meta["env_steps"]))
    best = {k: float(v) for k, v in meta["best"].items()}
    return states, int(meta["intervals_done"]), best, float(meta["wall_time"]), point.rows


def _rewrite_rows(run: _Run, rows: dict[str, list[dict]] | None, env_steps: int) -> None:
    """Each agent's metrics.jsonl as the resumed run continues it (`rows`; None: no row yet) and
    timings.jsonl with the intervals up to `env_steps`: what the interrupted run wrote past them
    (or cut off) goes, and is written again as the run gets there."""
    timings = out_dir_of(run.latest) / TIMINGS_FILE
    with run.stop.writing():
        for a in run.agents:
            path = a.directory / run_folder.METRICS_FILE
            if rows is None:
                path.unlink(missing_ok=True)
            else:
                io_lib.write_metrics(path, rows[a.name])
        if timings.exists():
            io_lib.write_metrics(timings, run_folder.timings_up_to(timings, env_steps))


def evaluation_fields(ev: dict, i: int, num_reporting: int) -> dict:
    """One agent's metrics row fields from an evaluation's per-episode results (host arrays).

    success_rate / episode_length: means over the reporting episodes (what is
    reported); reporting_success / reporting_length: the per-episode values (for
    intervals over seeds and episodes, dlsrl_jax/stats.py); selection_*: the
    selection episodes (what checkpoints/best and tuning read), absent without any.
    """
    rep_s, sel_s = episodes_lib.split_families(np.asarray(ev["success"])[i], num_reporting)
    rep_l, sel_l = episodes_lib.split_families(np.asarray(ev["length"])[i], num_reporting)
    fields = dict(
        success_rate=float(rep_s.mean()),
        episode_length=float(rep_l.mean()),
        reporting_success=rep_s.astype(int).tolist(),
        reporting_length=rep_l.astype(int).tolist(),
    )
    if sel_s.size:
        fields.update(
            selection_success_rate=float(sel_s.mean()),
            selection_episode_length=float(sel_l.mean()),
            selection_success=sel_s.astype(int).tolist(),
        )
    return fields


def files_missing_for_resume(agents: list[AgentRun], out_dir: pathlib.Path) -> list[pathlib.Path]:
    """What a run folder with a checkpoint also needs to be continued: its config.json and every
    agent's metrics.jsonl (without them the continued run would lack its earlier evaluations)."""
    needed = [out_dir / "config.json"] + [a.directory / "metrics.jsonl" for a in agents]
    return [f for f in needed if not f.exists()]


@dataclasses.dataclass(frozen=True)
class ResumePoint:
    """Where a resumed run continues (`_check_run_folder`).

    meta: checkpoints/latest's progress; None: training starts from its beginning.
    rows: each agent's metrics rows up to there; None: the base policy is evaluated again.
    """

    meta: dict | None
    rows: dict[str, list[dict]] | None


def _check_run_folder(
    cfg: TrainConfig, agents: list[AgentRun], out_dir: pathlib.Path, latest: pathlib.Path
) -> ResumePoint | None:
    """None for a run that starts fresh, else where the resumed run continues; before anything is
    compiled, a clear error (dlsrl_jax/run_folder.py) for a folder that cannot be used."""
    metrics = [a.directory / run_folder.METRICS_FILE for a in agents]
    if not cfg.resume:
        run_folder.check_fresh(out_dir, metrics, latest)
        return None
    saved = run_folder.saved_config(out_dir, metrics, latest)
    check_resume_identity(saved["identity"], cfg, out_dir)
    if io_lib.checkpoint_exists(latest):
        meta = run_folder.checkpoint_meta(latest, out_dir)
        return ResumePoint(
            meta, {a.name: run_folder.rows_at_checkpoint(m, meta, out_dir) for a, m in zip(agents, metrics)}
        )
    rows = {a.name: run_folder.rows_before_first_checkpoint(m, out_dir) for a, m in zip(agents, metrics)}
    return ResumePoint(None, rows if all(rows.values()) else None)


def check_resume_identity(saved_identity: dict, cfg: TrainConfig, out_dir: pathlib.Path) -> None:
    """ResumeMismatchError, naming each differing setting with its saved and its new value, unless
    the saved run computes what `cfg` does. A larger --steps alone extends the run (steps is
    compiled into no program, so the extended run is the longer run's)."""
    saved, now = _relevant(config_lib.with_current_names(saved_identity)), config_identity(cfg)
    differs = sorted(k for k in set(saved) | set(now) if saved.get(k, _UNSET) != now.get(k, _UNSET))
    if not differs or (differs == ["steps"] and now["steps"] > saved["steps"]):
        return
    changes = ", ".join(f"{k} {_shown(saved, k)} -> {_shown(now, k)}" for k in differs)
    raise ResumeMismatchError(
        f"--resume: the run in {out_dir} was made with other settings ({changes}); resume with its own "
        "flags (only --steps may differ, by being larger: that extends the run)"
    )


_UNSET = object()


def _shown(identity: dict, key: str) -> str:
    """A setting's value in a mismatch error, as config.json writes it."""
    return json.dumps(identity[key]) if key in identity else "(unset)"


def _versions_record(out_dir: pathlib.Path, resumed: bool) -> list[dict[str, str]]:
    """The package versions and host CPU of each invocation that wrote this run, oldest first
    (dlsrl_jax/provenance.py).

    A resume keeps the earlier records and says when the versions changed under the
    run: its later numbers are then not bitwise those of an uninterrupted run.
    """
    now = provenance.record()
    earlier = io_lib.read_json(out_dir / "config.json").get("versions", []) if resumed else []
    if not earlier:
        return [now]
    changes = provenance.version_changes(earlier[-1], now)
    if not changes:
        return earlier
    print(
        f"warning: {out_dir} was started on other package versions or CPU ({', '.join(changes)}); "
        "from here on its numbers are not bitwise those of an uninterrupted run",
        file=sys.stderr,
    )
    return earlier + [now]


def _write_run_configs(
    cfg: TrainConfig, agents: list[AgentRun], out_dir: pathlib.Path, policy, versions: list[dict[str, str]]
) -> None:
    """config.json at the run root (config, identity, agents, generator, devices, package
    versions) and per agent."""
    io_lib.write_json(
        out_dir / "config.json",
        {
            "config": cfg.to_json(),
            "identity": config_identity(cfg),
            "agents": [{"name": a.name, "seed": a.seed, "setting": a.setting, "dir": str(a.directory)} for a in agents],
            "generator": {
                "kind": policy.kind,
                "num_sample_steps": policy.num_sample_steps,
                "metadata": getattr(policy, "metadata", {}),
            },
            "devices": [str(d) for d in jax.devices()],
            "backend": jax.default_backend(),
            "versions": versions,
        },
    )
    for a in agents:
        if a.directory != out_dir:
            io_lib.write_json(
                a.directory / "config.json",
                {
                    "config": cfg.to_json(),
                    "name": a.name,
                    "seed": a.seed,
                    "hparams": a.hparams,
                    "setting": a.setting,
                    "sweep_root": str(out_dir),
                },
            )


def _write_base_rows(cfg: TrainConfig, agents: list[AgentRun], base_eval, wall: float) -> dict[str, list[dict]]:
    """The first metrics row of every agent: the frozen base policy at env_steps 0."""
    ev = jax.device_get(base_eval)
    rows: dict[str, list[dict]] = {a.name: [] for a in agents}
    for i, a in enumerate(agents):
        row = dict(
            env_steps=0,
            iteration=0,
            updates=0,
            wall_time=wall,
            policy="base",
            algo=cfg.algo,
            **evaluation_fields(ev, i, cfg.eval_episodes),
        )
        _append_row(cfg, a, rows, row)
    return rows


def _append_row(cfg: TrainConfig, a: AgentRun, rows: dict[str, list[dict]], row: dict) -> None:
    """Append to metrics.jsonl (flushed) and to `rows`; redraw success.png."""
    io_lib.append_metrics(a.directory / "metrics.jsonl", row)
    rows[a.name].append(row)
    best = run_summary.best_row(rows[a.name])
    report_lib.plot_success(rows[a.name], a.directory / "success.png", _title(cfg, a), best)


def _save_if_best(a: AgentRun, row: dict, params, best: dict[str, float]) -> None:
    """checkpoints/best on the *selection* episodes (never the reporting ones); none without them."""
    score = row.get("selection_success_rate")
    if score is None or score <= best[a.name]:
        return
    best[a.name] = score
    io_lib.save_replacing(
        a.directory / "checkpoints" / "best",
        params,
        {"env_steps": row["env_steps"], "selection_success_rate": score, "name": a.name},
    )


def place_arguments(placement: distributed.Placement | None, states, hp, gen_params, episodes=None):
    """Put the programs' arguments where they run: the placement's meshes, or one device.

    The evaluation episodes (optional; per agent, or shared by every agent) are replicated,
    like the generator's params.
    """
    if placement is None:
        placed = loop_lib.commit_to_device((states, hp, gen_params, episodes))
    else:
        placed = (
            placement.place_state(states),
            placement.place_hparams(hp),
            placement.place_shared(gen_params),
            None if episodes is None else placement.place_shared(episodes),
        )
    return placed if episodes is not None else placed[:3]


def check_finite(
    agents: list[AgentRun], nonfinite_iteration, env_steps_per_iteration: int, checkpoint: pathlib.Path | None
) -> None:
    """Raise NonFiniteLossError naming the first agent whose losses went NaN/inf, and when."""
    for i, a in enumerate(agents):
        it = int(nonfinite_iteration[i])
        if it >= 0:
            raise NonFiniteLossError(
                f"non-finite loss in agent {a.name} at iteration {it} (env steps {it * env_steps_per_iteration}"
                f"-{(it + 1) * env_steps_per_iteration}); the last finite state is "
                f"{checkpoint if checkpoint else 'not saved (checkpoints off)'}"
            )


def _title(cfg: TrainConfig, a: AgentRun) -> str:
    return f"{cfg.algo} on {cfg.env} ({cfg.generator}) {a.name}"


def write_sweep_summary(
    cfg: TrainConfig, agents: list[AgentRun], rows: dict[str, list[dict]], out_dir: pathlib.Path
) -> None:
    """Aggregate plot (mean +- std over seeds per setting) and summary.json at the sweep root.

    summary.json holds the reporting curves (what is reported) and the selection
    curves (what a choice between settings may read) apart.
    """
    groups: dict[str, list[list[dict]]] = {}
    for a in agents:
        groups.setdefault(setting_label(a), []).append(rows[a.name])
    report_lib.plot_sweep(groups, out_dir / "sweep_success.png", f"{cfg.algo} on {cfg.env}")
    summary: dict[str, Any] = {}
    for label, runs in groups.items():
        steps, mean, std = report_lib.aggregate(runs)
        summary[label] = {
            "env_steps": steps.tolist(),
            "success_mean": mean.tolist(),
            "success_std": std.tolist(),
            "final_success": [r[-1]["success_rate"] for r in runs],
        }
        if all("selection_success_rate" in row for r in runs for row in r):
            _, sel_mean, _ = report_lib.aggregate(runs, key="selection_success_rate")
            summary[label]["selection_success_mean"] = sel_mean.tolist()
    io_lib.write_json(out_dir / "summary.json", summary)
