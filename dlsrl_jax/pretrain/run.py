"""One (env, generator) pretraining run: train with probes, keep the policy nearest the band, save it.

The checkpoint's metadata says how the policy was made (recipe, data, versions), what its
probes and final evaluation gave. Every `save_every` steps the complete training state
(optimiser, EMA, probes, losses) goes to runs/pretrain_resume/<env>_<generator>/latest, so
`resume` continues an interrupted run with the same numbers.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import jax
import numpy as np
from tqdm.auto import tqdm

from configs.pretrain import PretrainRecipe
from dlsrl_jax import io as io_lib
from dlsrl_jax import provenance as provenance_lib
from dlsrl_jax.generator.checkpoint import policy_dir, save_policy
from dlsrl_jax.generator.policy import FrozenPolicy, init_policy
from dlsrl_jax.pretrain.demos import REPO_ROOT, file_sha256, training_pairs
from dlsrl_jax.pretrain.evaluation import band_distance, episode_evaluator, probe_schedule
from dlsrl_jax.pretrain.training import TrainState, bf16_round, make_train_fns, train_policy


def _provenance(
    env_name: str,
    kind: str,
    recipe: PretrainRecipe,
    data_path: pathlib.Path,
    demos,
    finite: np.ndarray,
    training_pairs: int,
    command: str,
    max_train_seconds: float,
) -> dict:
    """What a shipped policy's metadata says about how it was made (recipe, data, versions)."""
    data_meta = demos.get("metadata", "{}")
    data_meta = json.loads(str(data_meta)) if isinstance(data_meta, (str, np.ndarray)) else data_meta
    return {
        "env": env_name,
        "generator": kind,
        "recipe": recipe.to_dict(),
        "data": {
            "path": str(data_path),
            "sha256": file_sha256(data_path),
            "episodes": int(len(demos["episode_ends"])),
            "successful_episodes": int(np.sum(demos["episode_success"])),
            "dropped_nonfinite_episodes": np.flatnonzero(~finite).tolist(),
            "training_pairs": int(training_pairs),
            "metadata": data_meta,
        },
        "versions": {**provenance_lib.package_versions(), "backend": jax.default_backend()},
        "command": command,
        "max_train_seconds": max_train_seconds,
    }


def _final_metadata(
    provenance: dict, chosen_steps: int, probes: list[dict], train_seconds: float, losses: np.ndarray, evaluation: dict
) -> dict:
    """The complete checkpoint's metadata: provenance, probes, training summary, evaluation."""
    window = max(1, min(500, len(losses) // 10))
    return dict(
        provenance,
        complete=True,
        steps_done=int(chosen_steps),
        probes=probes,
        train={
            "seconds": round(train_seconds, 1),
            "steps_trained": int(len(losses)),
            "steps_of_kept_policy": int(chosen_steps),
            "loss_first": float(losses[:window].mean()),
            "loss_last": float(losses[-window:].mean()),
        },
        eval=evaluation,
    )


def default_resume_dir(env_name: str, kind: str) -> pathlib.Path:
    return REPO_ROOT / "runs" / "pretrain_resume" / f"{env_name}_{kind}"


class RunRecord:
    """What a pretraining run has learnt besides its TrainState: probes, the best probed policy
    (nearest the band), losses and training time; saved beside the state so a run resumes."""

    def __init__(self, band):
        self.band, self.probes, self.best = band, [], None
        self.seconds_before = 0.0  # training time of the earlier invocations a resumed run continues
        self.started, self.stopped = time.time(), None

    @property
    def train_seconds(self) -> float:
        """Training time so far (probes included), over every invocation of the run."""
        return self.seconds_before + (self.stopped or time.time()) - self.started

    def add(self, result: dict, frozen_p: FrozenPolicy) -> None:
        self.probes.append(result)
        if self.best is None or band_distance(result["success_rate"], self.band) < band_distance(
            self.best[0]["success_rate"], self.band
        ):
            self.best = (result, frozen_p)


def save_resume(
    path: pathlib.Path,
    identity: dict,
    state: TrainState,
    losses: np.ndarray,
    progress: RunRecord,
    steps: int,
    fallback_params,
) -> None:
    padded = np.full((steps,), np.nan, np.float32)
    padded[: len(losses)] = losses
    best_params = progress.best[1].params if progress.best else fallback_params
    io_lib.save_replacing(
        path,
        {"train": state, "losses": padded, "best_params": best_params},
        {
            "identity": identity,
            "steps_done": int(state.step),
            "losses": int(len(losses)),
            "probes": progress.probes,
            "best": progress.best[0] if progress.best else None,
            "train_seconds": progress.train_seconds,
        },
    )


def load_resume(
    path: pathlib.Path, identity: dict, like_state: TrainState, policy: FrozenPolicy, steps: int, progress: RunRecord
):
    """(TrainState, losses) of the run saved at `path`; fills `progress`. Refuses other settings."""
    like = {"train": like_state, "losses": np.zeros((steps,), np.float32), "best_params": policy.params}
    tree, meta = io_lib.restore(path, like)
    identity = json.loads(json.dumps(identity))  # as the saved JSON reads back (tuples become lists)
    if meta["identity"] != identity:
        diff = sorted(k for k in identity if meta["identity"].get(k) != identity[k])
        raise ValueError(
            f"{path} was saved by a pretraining run of other settings ({', '.join(diff)} "
            "differ): resume it with the same recipe and data, or start afresh without --resume"
        )
    progress.probes, progress.seconds_before = meta["probes"], float(meta["train_seconds"])
    if meta["best"] is not None:
        progress.best = (meta["best"], dataclasses.replace(policy, params=tree["best_params"]))
    return tree["train"], np.asarray(tree["losses"])[: meta["losses"]]


def _resume_point(
    latest: pathlib.Path, identity: dict, like: TrainState, policy: FrozenPolicy, steps: int, run: RunRecord, label: str
):
    """`start` for train_policy: the state saved at `latest`, or None (a fresh run) if none is."""
    if not io_lib.checkpoint_exists(latest):
        print(f"{label} no saved state at {latest}: starting afresh", flush=True)
        return None
    start = load_resume(latest, identity, like, policy, steps, run)
    print(f"{label} resuming at step {int(start[0].step)} from {latest}", flush=True)
    return start


def _keep_and_save(
    trained: FrozenPolicy,
    losses: np.ndarray,
    recipe: PretrainRecipe,
    run: RunRecord,
    probe,
    evaluate,
    provenance: dict,
    out_dir: pathlib.Path,
) -> dict:
    """Evaluate the policy to ship (the probed one nearest the band, or the last), save it with its
    complete metadata, and return that metadata."""
    steps_trained = len(losses)
    frozen = dataclasses.replace(trained, params=bf16_round(trained.params))
    chosen_steps = steps_trained
    if recipe.probe_every:
        if not run.probes or run.probes[-1]["steps"] != steps_trained:  # the last one not probed yet
            probe(trained, steps_trained)
        best, frozen = run.best
        chosen_steps = best["steps"]
    evaluation = evaluate(frozen.params, recipe.eval_seed)
    meta = _final_metadata(provenance, chosen_steps, run.probes, run.train_seconds, losses, evaluation)
    save_policy(dataclasses.replace(frozen, metadata=meta), out_dir)
    return meta


def pretrain_one(
    env_name: str,
    kind: str,
    recipe: PretrainRecipe,
    *,
    out_root: pathlib.Path,
    data_path: pathlib.Path,
    eval_batch: int = 200,
    save_every: int = 5000,
    steps_per_call: int = 100,
    arch: dict | None = None,
    progress: bool = True,
    command: str = "",
    max_train_seconds: float = 0.0,
    resume_dir: pathlib.Path | None = None,
    resume: bool = False,
) -> dict:
    """Train, evaluate and save one base policy; returns its metadata.

    max_train_seconds > 0 ends training at the first probe after that much wall
    time (as if a probe had landed in the band): the probed policy nearest the
    band is kept and evaluated, so a time-limited run (a GPU lease) still ends
    with a complete, evaluated checkpoint. 0: no limit. Every `save_every`
    steps the complete training state goes to `resume_dir/latest` (default
    runs/pretrain_resume/<env>_<generator>); `resume` continues from it, with
    the same numbers as an uninterrupted run.
    """
    arch = dict(arch or {})
    demos, finite, obs, chunks = training_pairs(env_name, recipe, data_path, arch.get("horizon", 4))
    key_init, key_train = jax.random.split(jax.random.PRNGKey(recipe.seed))
    policy = init_policy(key_init, obs.shape[1], chunks.shape[-1], kind, num_train_steps=recipe.num_train_steps, **arch)
    out_dir = policy_dir(env_name, kind, out_root)
    provenance = _provenance(env_name, kind, recipe, data_path, demos, finite, len(obs), command, max_train_seconds)
    latest = pathlib.Path(resume_dir or default_resume_dir(env_name, kind)) / "latest"
    identity = _resume_identity(env_name, kind, recipe, arch, provenance, steps_per_call)
    run = RunRecord(tuple(recipe.target_success))
    start = None
    if resume:
        like = make_train_fns(policy, recipe, steps_per_call)[0](key_train)
        start = _resume_point(latest, identity, like, policy, recipe.steps, run, f"[{env_name} {kind}]")
    save_partial = _partial_saver(provenance, out_dir, latest, identity, run, recipe.steps, policy.params)
    # Probes: the EMA policy (as stored, bf16) every probe_every steps on episodes of another
    # seed than the final evaluation's; training stops once a probe lands in the target band,
    # and the probed policy nearest the band is kept (the final policy is a candidate too).
    evaluate = episode_evaluator(policy, env_name, recipe.eval_episodes, eval_batch, progress)

    probe = _prober(f"[{env_name} {kind}]", run, evaluate, recipe.eval_seed + 1, max_train_seconds)
    run.started = time.time()
    trained, losses = train_policy(
        policy,
        obs,
        chunks,
        recipe,
        key_train,
        steps_per_call=steps_per_call,
        on_checkpoint=save_partial,
        save_every=save_every,
        on_probe=probe,
        probe_steps=probe_schedule(recipe),
        progress=progress,
        start=start,
    )
    run.stopped = time.time()
    meta = _keep_and_save(trained, losses, recipe, run, probe, evaluate, provenance, out_dir)
    _print_kept(f"[{env_name} {kind}]", meta, out_dir)
    return meta


def _resume_identity(env_name: str, kind: str, recipe: PretrainRecipe, arch: dict, provenance: dict, steps_per_call):
    """What a saved training state must match to be resumed: task, generator, recipe, architecture, data, call size."""
    return dict(
        env=env_name,
        generator=kind,
        recipe=recipe.to_dict(),
        arch=arch,
        data_sha256=provenance["data"]["sha256"],
        steps_per_call=steps_per_call,
    )


def _partial_saver(provenance: dict, out_dir, latest, identity: dict, run: RunRecord, steps: int, fallback_params):
    """on_checkpoint for train_policy: the EMA policy (bf16) as an incomplete checkpoint, and the
    complete training state beside it at `latest` (save_resume)."""

    def save_partial(p: FrozenPolicy, steps_done: int, state: TrainState, losses: np.ndarray):
        meta = dict(provenance, complete=False, steps_done=int(steps_done))
        save_policy(dataclasses.replace(p, params=bf16_round(p.params), metadata=meta), out_dir)
        save_resume(latest, identity, state, losses, run, steps, fallback_params)

    return save_partial


def _prober(label: str, run: RunRecord, evaluate, probe_seed: int, max_train_seconds: float):
    """probe(policy, steps done) -> stop?: the EMA policy as stored (bf16) on the probe seed's
    episodes; stop once its success is in the run's target band or the time limit has passed."""

    def probe(p: FrozenPolicy, steps_done: int) -> bool:
        frozen_p = dataclasses.replace(p, params=bf16_round(p.params))
        result = evaluate(frozen_p.params, probe_seed)
        result["steps"] = int(steps_done)
        run.add(result, frozen_p)
        tqdm.write(
            f"{label} probe at {steps_done} steps: success {result['success_rate']:.3f} (target band {run.band})"
        )
        out_of_time = 0 < max_train_seconds < run.train_seconds
        if out_of_time:
            tqdm.write(f"{label} training time limit ({max_train_seconds:.0f} s) reached")
        return out_of_time or run.band[0] <= result["success_rate"] <= run.band[1]

    return probe


def _print_kept(label: str, meta: dict, out_dir: pathlib.Path) -> None:
    """The kept policy's evaluation, training loss and folder, in one line."""
    evaluation = meta["eval"]
    print(
        f"{label} kept the policy after {meta['steps_done']} steps: success "
        f"{evaluation['success_rate']:.3f} over "
        f"{evaluation['episodes']} episodes, mean length {evaluation['mean_episode_length']:.1f}"
        f" / {evaluation['max_episode_steps']}; loss {meta['train']['loss_first']:.4f} -> "
        f"{meta['train']['loss_last']:.4f}; saved {out_dir}",
        flush=True,
    )
