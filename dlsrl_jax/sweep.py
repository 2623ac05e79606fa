"""Many agents in one compiled program, and the host-side driver of every run.

A run is always a *stack* of agents: a plain run is a stack of one. The stack
is the grid of `--sweep NAME=V1,V2,...` settings (any float hyperparameter of
configs.train.FLOAT_HPARAMS, several names make a grid) times `--seeds`
consecutive seeds starting at `--seed`. Float hyperparameters are stacked into
an `agent.Hparams` pytree and states into a stacked `loop.TrainState`; the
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
import pathlib
import time
from typing import Any

import jax
import numpy as np
from tqdm.auto import tqdm

from configs.train import TrainConfig
from dlsrl_jax import distributed
from dlsrl_jax import agent as agent_lib
from dlsrl_jax import io as io_lib
from dlsrl_jax import loop as loop_lib
from dlsrl_jax import report as report_lib


class NonFiniteLossError(FloatingPointError):
    """A loss became NaN/inf; raised on the host at the end of the interval."""


class ResumeMismatchError(ValueError):
    """--resume of a run folder made with other settings."""


@dataclasses.dataclass(frozen=True)
class AgentRun:
    name: str
    seed: int
    hparams: dict[str, float]
    setting: dict[str, float]  # the swept values only
    directory: pathlib.Path


def _fmt(v: float) -> str:
    return np.format_float_positional(v, trim="-")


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
            runs.append(AgentRun(name=name, seed=seed, hparams=hp, setting=setting,
                                 directory=out_dir if single else out_dir / name))
    return runs


def setting_label(run: AgentRun) -> str:
    return ", ".join(f"{n}={_fmt(v)}" for n, v in run.setting.items()) or "all seeds"


def _config_identity(cfg: TrainConfig) -> dict:
    """The config fields that define the computation (not where/whether to resume)."""
    d = cfg.to_json()
    for k in ("out", "resume", "checkpoints"):
        d.pop(k, None)
    return d


def _host_scalars(tree: dict, i: int) -> dict[str, float]:
    return {k: float(np.asarray(v)[i]) for k, v in tree.items()}


@dataclasses.dataclass
class RunResult:
    agents: list[AgentRun]
    rows: dict[str, list[dict]]  # agent name -> metrics rows
    compile_counts: dict[str, int]
    wall_time: float
    env_steps_per_second: float  # all agents together, training intervals incl. evaluation


def run_training(cfg: TrainConfig, env, policy, out_dir: str | pathlib.Path, *, progress: bool = True,
                 stop_after_intervals: int | None = None,
                 placement: distributed.Placement | None = None) -> RunResult:
    """Train every agent of `cfg`, writing each run folder; see io.py for the layout.

    stop_after_intervals: stop (as if interrupted) after that many training
    intervals of this call; used to test resume.
    placement: how the state is spread over devices (dlsrl_jax.distributed;
    None: one device). The same compiled program runs either way; XLA
    partitions it from the shardings of its inputs.
    """
    out_dir = pathlib.Path(out_dir)
    agents = enumerate_agents(cfg, out_dir)
    hp = agent_lib.stack_hparams([a.hparams for a in agents])
    programs = loop_lib.cached_programs(cfg, env, policy)
    gen_params = policy.params
    horizon = policy.horizon
    n_intervals = 0 if cfg.algo == "base" else cfg.num_intervals(horizon)
    steps_per_interval = programs.iterations_per_interval * programs.env_steps_per_iteration
    latest = out_dir / "checkpoints" / "latest"
    identity = _config_identity(cfg)
    start = time.time()

    resumed = cfg.resume and io_lib.checkpoint_exists(latest)
    if not cfg.resume and (io_lib.checkpoint_exists(latest) or any(
            (a.directory / "metrics.jsonl").exists() for a in agents)):
        raise FileExistsError(f"{out_dir} already holds a run; pass --resume to continue it or "
                              "choose another --out")
    if cfg.resume and not resumed and any((a.directory / "metrics.jsonl").exists() for a in agents):
        raise FileExistsError(f"--resume: {out_dir} holds metrics but no checkpoints/latest to continue "
                              "from (a run with checkpoints off, or --algo=base, cannot be resumed)")
    if resumed:
        saved = io_lib.read_json(out_dir / "config.json")
        if saved.get("identity") != identity:
            diff = sorted(k for k in identity if saved.get("identity", {}).get(k) != identity[k])
            raise ResumeMismatchError(f"--resume: the run in {out_dir} was made with other settings "
                             f"(differs in {diff}); resume with the same flags")
    io_lib.write_json(out_dir / "config.json", {
        "config": cfg.to_json(), "identity": identity, "agents": [
            {"name": a.name, "seed": a.seed, "setting": a.setting, "dir": str(a.directory)}
            for a in agents],
        "generator": {"kind": policy.kind, "num_sample_steps": policy.num_sample_steps,
                      "metadata": getattr(policy, "metadata", {})},
        "devices": [str(d) for d in jax.devices()], "backend": jax.default_backend()})
    for a in agents:
        if a.directory != out_dir:
            io_lib.write_json(a.directory / "config.json", {
                "config": cfg.to_json(), "name": a.name, "seed": a.seed, "hparams": a.hparams,
                "setting": a.setting, "sweep_root": str(out_dir)})

    keys = loop_lib.agent_keys([a.seed for a in agents])
    rows: dict[str, list[dict]] = {a.name: [] for a in agents}
    if resumed:
        like = jax.eval_shape(programs.init, keys, hp)
        states, meta = io_lib.restore(latest, like)
        done_intervals = int(meta["intervals_done"])
        best = {k: float(v) for k, v in meta["best"].items()}
        time_offset = float(meta["wall_time"])
        for a in agents:
            rows[a.name] = io_lib.truncate_metrics(a.directory / "metrics.jsonl", int(meta["env_steps"]))
        states, hp, gen_params = place_arguments(placement, states, hp, gen_params)
    else:
        states = programs.init(keys, hp)
        states, hp, gen_params = place_arguments(placement, states, hp, gen_params)
        done_intervals, best, time_offset = 0, {a.name: -1.0 for a in agents}, 0.0
        base_eval = jax.device_get(programs.evaluate_base(states, hp, gen_params))
        for i, a in enumerate(agents):
            row = dict(env_steps=0, iteration=0, updates=0, wall_time=time.time() - start,
                       policy="base", algo=cfg.algo, **_host_scalars(base_eval, i))
            io_lib.append_metrics(a.directory / "metrics.jsonl", row)
            rows[a.name].append(row)
            report_lib.plot_success(rows[a.name], a.directory / "success.png", _title(cfg, a))

    bar = tqdm(total=n_intervals * steps_per_interval, initial=done_intervals * steps_per_interval,
               unit="step", disable=not progress, dynamic_ncols=True,
               desc=f"{cfg.algo} {cfg.env} x{len(agents)}")
    train_seconds, train_steps = 0.0, 0
    stopped = 0
    for interval in range(done_intervals, n_intervals):
        if stop_after_intervals is not None and stopped >= stop_after_intervals:
            break
        t0 = time.time()
        states, m = programs.train_interval(states, hp, gen_params)
        ev = programs.evaluate(states, hp, gen_params)
        m, ev, counters = jax.device_get((m, ev, (states.env_steps, states.iteration, states.updates,
                                                   states.nonfinite_iteration)))
        env_steps, iteration, updates, bad = (np.asarray(c) for c in counters)
        check_finite(agents, bad, programs.env_steps_per_iteration,
                     latest if cfg.checkpoints else None)
        dt = time.time() - t0
        train_seconds += dt
        train_steps += steps_per_interval * len(agents)
        wall = time_offset + time.time() - start
        for i, a in enumerate(agents):
            row = dict(env_steps=int(env_steps[i]), iteration=int(iteration[i]), updates=int(updates[i]),
                       wall_time=wall, policy="agent", algo=cfg.algo, **_host_scalars(ev, i),
                       **_host_scalars(m, i))
            io_lib.append_metrics(a.directory / "metrics.jsonl", row)
            rows[a.name].append(row)
            report_lib.plot_success(rows[a.name], a.directory / "success.png", _title(cfg, a))
            if cfg.checkpoints and row["success_rate"] > best[a.name]:
                best[a.name] = row["success_rate"]
                io_lib.save_replacing(a.directory / "checkpoints" / "best",
                                      loop_lib.slice_agent(states.params, i),
                                      {"env_steps": row["env_steps"], "success_rate": row["success_rate"],
                                       "name": a.name})
        if cfg.checkpoints:
            io_lib.save_replacing(latest, states, {
                "intervals_done": interval + 1, "env_steps": int(env_steps[0]), "best": best,
                "wall_time": wall})
        stopped += 1
        bar.update(steps_per_interval)
        succ = np.asarray(ev["success_rate"])
        bar.set_postfix(sps=f"{steps_per_interval * len(agents) / dt:.0f}",
                        success=f"{100 * succ.mean():.0f}%" if len(agents) > 1 else f"{100 * succ[0]:.0f}%")
    bar.close()

    if len(agents) > 1:
        write_sweep_summary(cfg, agents, rows, out_dir)
    return RunResult(agents=agents, rows=rows, compile_counts={
        "train_interval": programs.train_interval._cache_size(),
        "evaluate": programs.evaluate._cache_size()},
        wall_time=time.time() - start,
        env_steps_per_second=train_steps / train_seconds if train_seconds else float("nan"))


def place_arguments(placement: distributed.Placement | None, states, hp, gen_params):
    """Put the programs' arguments where they run: the placement's meshes, or one device."""
    if placement is None:
        return loop_lib.commit_to_device((states, hp, gen_params))
    return (placement.place_state(states), placement.place_hparams(hp),
            placement.place_shared(gen_params))


def check_finite(agents: list[AgentRun], nonfinite_iteration, env_steps_per_iteration: int,
                 checkpoint: pathlib.Path | None) -> None:
    """Raise NonFiniteLossError naming the first agent whose losses went NaN/inf, and when."""
    for i, a in enumerate(agents):
        it = int(nonfinite_iteration[i])
        if it >= 0:
            raise NonFiniteLossError(
                f"non-finite loss in agent {a.name} at iteration {it} (env steps {it * env_steps_per_iteration}"
                f"-{(it + 1) * env_steps_per_iteration}); the last finite state is "
                f"{checkpoint if checkpoint else 'not saved (checkpoints off)'}")


def _title(cfg: TrainConfig, a: AgentRun) -> str:
    return f"{cfg.algo} on {cfg.env} ({cfg.generator}) {a.name}"


def write_sweep_summary(cfg: TrainConfig, agents: list[AgentRun], rows: dict[str, list[dict]],
                        out_dir: pathlib.Path) -> None:
    """Aggregate plot (mean +- std over seeds per setting) and summary.json at the sweep root."""
    groups: dict[str, list[list[dict]]] = {}
    for a in agents:
        groups.setdefault(setting_label(a), []).append(rows[a.name])
    report_lib.plot_sweep(groups, out_dir / "sweep_success.png", f"{cfg.algo} on {cfg.env}")
    summary: dict[str, Any] = {}
    for label, runs in groups.items():
        steps, mean, std = report_lib.aggregate(runs)
        summary[label] = {"env_steps": steps.tolist(), "success_mean": mean.tolist(),
                          "success_std": std.tolist(),
                          "final_success": [r[-1]["success_rate"] for r in runs]}
    io_lib.write_json(out_dir / "summary.json", summary)
