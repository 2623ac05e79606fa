"""Behaviour cloning of the frozen base policies, and their evaluation.

    python -m dlsrl_jax.pretrain --env=can_mjx --generator=diffusion
    python -m dlsrl_jax.pretrain --env=all --generator=all        # the six shipped ones

For each (env, generator): load the demonstrations (collected with
`dlsrl_jax.data.load_or_collect` when the .npz is missing), fit the
normaliser, train with AdamW (linear warm-up, cosine decay) keeping EMA
weights, round the EMA weights to bfloat16 (what is stored), evaluate that
frozen policy (z ~ N(0, I), no injection) on seeded episodes, and write an
orbax checkpoint whose metadata holds the recipe, the data's provenance and
the evaluation. A checkpoint of the EMA weights is also written every
`--save-every` steps and on Ctrl-C (metadata "complete": false), with the
complete training state (optimiser, EMA, probes, losses) beside it in
runs/pretrain_resume/: `--resume` continues an interrupted run with the same
numbers as an uninterrupted one.

Runs unchanged on CPU or GPU (JAX picks the backend).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import pathlib
import sys
import time
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from configs.pretrain import SMOKE_OVERRIDES, PretrainRecipe, recipe_for
from configs.tasks import ENV_NAMES
from dlsrl_jax import io as io_lib
from dlsrl_jax import provenance
from dlsrl_jax.generator import normalizer
from dlsrl_jax.generator.checkpoint import POLICIES_DIR, policy_dir, save_policy
from dlsrl_jax.generator.policy import KINDS, FrozenPolicy, init_policy

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent
DEFAULT_DATA_DIR = REPO_ROOT / "data"


# ----------------------------------------------------------------------------
# Data
# ----------------------------------------------------------------------------


def build_chunks(
    observations: np.ndarray,
    actions: np.ndarray,
    episode_ends: np.ndarray,
    horizon: int,
    episode_mask: np.ndarray | None = None,
):
    """(o_t, a_{t:t+H}) pairs for every step t of every (kept) episode.

    Chunks never cross an episode boundary: past the episode's last action
    they repeat it (as Diffusion Policy pads). Returns observations (N,
    obs_dim) and chunks (N, H, d_a), float32.
    """
    observations = np.asarray(observations, np.float32)
    actions = np.asarray(actions, np.float32)
    episode_ends = np.asarray(episode_ends, np.int64)
    if (
        len(episode_ends) == 0
        or episode_ends[-1] != len(actions)
        or len(observations) != len(actions)
        or np.any(np.diff(episode_ends) <= 0)
        or episode_ends[0] <= 0
    ):
        raise ValueError(
            "Demonstrations are inconsistent: need observations and actions of equal length T "
            "and strictly increasing episode_ends ending at T; got "
            f"{observations.shape}, {actions.shape}, episode_ends[-3:]={episode_ends[-3:]}."
        )
    starts = np.concatenate([[0], episode_ends[:-1]])
    if episode_mask is None:
        episode_mask = np.ones(len(episode_ends), bool)
    obs_out, idx_out = [], []
    offsets = np.arange(horizon)
    for start, end, keep in zip(starts, episode_ends, episode_mask):
        if not keep:
            continue
        t = np.arange(start, end)
        idx_out.append(np.minimum(t[:, None] + offsets[None, :], end - 1))
        obs_out.append(observations[start:end])
    if not obs_out:
        raise ValueError("No demonstration episodes left to train on (all filtered out).")
    idx = np.concatenate(idx_out)
    return np.concatenate(obs_out), actions[idx]


def finite_episodes(demos: dict) -> np.ndarray:
    """(E,) bool: episodes whose observations and actions are all finite."""
    ends = np.asarray(demos["episode_ends"], np.int64)
    row_ok = np.isfinite(demos["observations"]).all(axis=1) & np.isfinite(demos["actions"]).all(axis=1)
    bad_prefix = np.concatenate([[0], np.cumsum(~row_ok)])
    starts = np.concatenate([[0], ends[:-1]])
    return bad_prefix[ends] - bad_prefix[starts] == 0


def default_data_path(env_name: str, recipe: PretrainRecipe, data_dir: pathlib.Path = DEFAULT_DATA_DIR) -> pathlib.Path:
    return data_dir / f"{env_name}_{recipe.quality}_{recipe.episodes}ep_seed{recipe.data_seed}.npz"


def load_demonstrations(env_name: str, recipe: PretrainRecipe, path: pathlib.Path) -> dict:
    """The demonstrations dict of dlsrl_jax.data, collected first if `path` is missing."""
    from dlsrl_jax import data  # imported late: it pulls in the MJX envs

    return data.load_or_collect(env_name, recipe.episodes, recipe.quality, recipe.data_seed, str(path))


def file_sha256(path: pathlib.Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# ----------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------


class TrainState(NamedTuple):
    net_params: Any
    ema_params: Any
    opt_state: Any
    step: jax.Array
    key: jax.Array


def make_optimizer(recipe: PretrainRecipe) -> optax.GradientTransformation:
    """AdamW with linear warm-up to lr, then cosine decay to lr * final_lr_ratio."""
    warmup = min(recipe.warmup_steps, max(recipe.steps - 1, 0))
    schedule = optax.warmup_cosine_decay_schedule(
        init_value=0.0,
        peak_value=recipe.lr,
        warmup_steps=warmup,
        decay_steps=max(recipe.steps, warmup + 1),
        end_value=recipe.lr * recipe.final_lr_ratio,
    )
    return optax.chain(
        optax.clip_by_global_norm(recipe.grad_clip), optax.adamw(schedule, weight_decay=recipe.weight_decay)
    )


def make_train_fns(policy: FrozenPolicy, recipe: PretrainRecipe, steps_per_call: int):
    """init_state(key) and train_many(state, obs_n, chunks_n) -> (state, losses).

    `train_many` runs `steps_per_call` AdamW steps in one jitted lax.scan;
    minibatches are drawn uniformly (with replacement) from the device-resident
    normalised dataset.
    """
    optimizer = make_optimizer(recipe)
    batch_size = recipe.batch_size

    def init_state(key):
        net = policy.params["net"]
        return TrainState(net, net, optimizer.init(net), jnp.zeros((), jnp.int32), key)

    def one_step(state: TrainState, obs_n, chunks_n):
        key, k_idx, k_loss = jax.random.split(state.key, 3)
        idx = jax.random.randint(k_idx, (batch_size,), 0, obs_n.shape[0])
        loss, grads = jax.value_and_grad(policy.loss)(state.net_params, obs_n[idx], chunks_n[idx], k_loss)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.net_params)
        net = optax.apply_updates(state.net_params, updates)
        # EMA with warm-up: decay min(ema, (1 + n) / (10 + n)).
        n = state.step.astype(jnp.float32)
        decay = jnp.minimum(recipe.ema_decay, (1.0 + n) / (10.0 + n))
        ema = jax.tree_util.tree_map(lambda e, p: decay * e + (1.0 - decay) * p, state.ema_params, net)
        return TrainState(net, ema, opt_state, state.step + 1, key), loss

    @jax.jit
    def train_many(state, obs_n, chunks_n):
        return jax.lax.scan(lambda s, _: one_step(s, obs_n, chunks_n), state, None, length=steps_per_call)

    return init_state, train_many


def bf16_round(tree):
    """Round float32 params through bfloat16: what a checkpoint stores."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.bfloat16).astype(jnp.float32), tree)


def _normalized_pairs(obs: np.ndarray, chunks: np.ndarray):
    """(normaliser stats, normalised obs, normalised chunks) of the training pairs.

    chunks[:, 0] holds every demonstrated action exactly once (padding repeats one of them), so
    the action range is fitted on it.
    """
    stats = normalizer.fit_normalizer(obs, chunks[:, 0])
    stats = {k: jnp.asarray(v) for k, v in stats.items()}
    return (
        stats,
        normalizer.normalize_obs(stats, jnp.asarray(obs)),
        normalizer.normalize_actions(stats, jnp.asarray(chunks)),
    )


def _calls_done(step: int, steps_per_call: int, num_calls: int, total_steps: int) -> int:
    """Training calls a (resumed) state has done; ValueError if its step is not a whole number of
    calls of this size within the run."""
    if step % steps_per_call or step > num_calls * steps_per_call:
        raise ValueError(
            f"cannot continue from step {step} in calls of {steps_per_call} "
            f"steps up to {total_steps}: resume with the --steps-per-call it was saved with"
        )
    return step // steps_per_call


def train_policy(
    policy: FrozenPolicy,
    obs: np.ndarray,
    chunks: np.ndarray,
    recipe: PretrainRecipe,
    key: chex.PRNGKey,
    *,
    steps_per_call: int = 100,
    on_checkpoint=None,
    save_every: int = 0,
    on_probe=None,
    probe_steps=(),
    progress: bool = True,
    start=None,
):
    """Behaviour-clone `policy` on (obs, chunks) (raw env units). Returns (policy, losses).

    The returned policy holds the EMA weights and the normaliser fitted on
    the data. `on_checkpoint(policy, steps_done, state, losses)` is called
    every `save_every` steps and on KeyboardInterrupt (then re-raised), with
    the complete TrainState and the losses so far; `start = (state, losses)`
    from such a call continues that run exactly (same steps, same numbers).
    `on_probe(policy, steps_done) -> stop` after each call that passes one of
    `probe_steps`, and training ends early when it returns True.
    """
    if recipe.steps < 1:
        raise ValueError(f"steps={recipe.steps} must be >= 1.")
    stats, obs_n, chunks_n = _normalized_pairs(obs, chunks)
    steps_per_call = max(1, min(steps_per_call, recipe.steps))
    num_calls = math.ceil(recipe.steps / steps_per_call)
    init_state, train_many = make_train_fns(policy, recipe, steps_per_call)
    state, losses = start if start is not None else (init_state(key), [])
    losses = [np.asarray(losses, np.float32)] if len(losses) else []
    done_calls = _calls_done(int(state.step), steps_per_call, num_calls, recipe.steps)

    def current_policy(s):
        return dataclasses.replace(policy, params={"net": s.ema_params, "normalizer": stats})

    def crossed(every, steps_done):
        return every and steps_done // every > (steps_done - steps_per_call) // every

    def losses_so_far():
        return np.concatenate(losses) if losses else np.zeros((0,), np.float32)

    def checkpoint(s):
        if on_checkpoint is not None:
            on_checkpoint(current_policy(s), int(s.step), s, losses_so_far())

    bar = tqdm(
        range(done_calls, num_calls),
        desc=f"pretrain {policy.kind}",
        unit=f"x{steps_per_call} steps",
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        for call in bar:
            state, loss_chunk = train_many(state, obs_n, chunks_n)
            losses.append(np.asarray(loss_chunk))
            bar.set_postfix(loss=f"{losses[-1].mean():.4f}")
            steps_done = (call + 1) * steps_per_call
            passed_probe = any(steps_done - steps_per_call < p <= steps_done for p in probe_steps)
            if on_probe is not None and passed_probe and call + 1 < num_calls:
                if on_probe(current_policy(state), steps_done):
                    break
            if crossed(save_every, steps_done):  # after the probe: a resumed run has its result
                checkpoint(state)
    except KeyboardInterrupt:
        checkpoint(state)
        raise
    finally:
        bar.close()
    return current_policy(state), losses_so_far()[: recipe.steps]


# ----------------------------------------------------------------------------
# Evaluation
# ----------------------------------------------------------------------------


def make_evaluator(policy: FrozenPolicy, env, batch_size: int, peaks=None, noise=None):
    """A jitted fn(params, key, noise_scale=1) -> (success (B,), episode_length (B,), peaks (B, K)).

    Each chunk: z ~ s N(0, I) (s = noise_scale, 1 unless the noise
    sensitivity is measured; `noise`, an optional fn(key, shape) -> z, replaces
    N(0, I), e.g. the noise an untrained actor draws), a = G_phi(o, z) (no injection), all H actions
    executed, then re-plan. An episode succeeds if any step's success
    predicate held before the episode ended; its length is the number of
    control steps until done (success or `max_episode_steps`). `peaks`, an
    optional fn(batched env state) -> (B, K), gives per-step statistics whose
    maximum over each episode's steps is returned (K = 0 without it), e.g. the
    object's angular speed.
    """
    horizon, action_dim = policy.horizon, policy.action_dim
    num_chunks = math.ceil(env.max_episode_steps / horizon)
    reset = jax.vmap(env.reset)
    step = jax.vmap(env.step)
    peaks = peaks or (lambda state: jnp.zeros((batch_size, 0)))
    noise = noise or jax.random.normal

    @jax.jit
    def evaluate(params, key, noise_scale=1.0):
        k_reset, k_noise = jax.random.split(key)
        state = reset(jax.random.split(k_reset, batch_size))
        done = jnp.zeros((batch_size,), bool)
        success = jnp.zeros((batch_size,), bool)
        length = jnp.zeros((batch_size,), jnp.int32)
        peak = jnp.full_like(peaks(state), -jnp.inf)

        def chunk_step(carry, chunk_key):
            state = carry[0]
            z = noise_scale * noise(chunk_key, (batch_size, horizon, action_dim))
            actions = policy.sample(params, state.obs, z)

            def env_step(carry, action):
                state, done, success, length, peak = carry
                state = step(state, action)
                length = length + (~done).astype(jnp.int32)
                success = success | ((state.metrics["success"] > 0) & ~done)
                peak = jnp.where(done[:, None], peak, jnp.maximum(peak, peaks(state)))
                done = done | (state.done > 0)
                return (state, done, success, length, peak), None

            carry, _ = jax.lax.scan(env_step, carry, jnp.swapaxes(actions, 0, 1))
            return carry, None

        (_, _, success, length, peak), _ = jax.lax.scan(
            chunk_step, (state, done, success, length, peak), jax.random.split(k_noise, num_chunks)
        )
        return success, length, peak

    return evaluate


def episode_evaluator(
    policy: FrozenPolicy, env_name: str, num_episodes: int, batch_size: int = 200, progress: bool = True, noise=None
):
    """fn(params, seed, noise_scale=1) -> {success_rate, mean_episode_length, ...} over `num_episodes`.

    Compiled once (params are an argument), so probes during training and the
    final evaluation reuse the same program. `noise`: make_evaluator's.
    """
    import envs  # late: MJX is heavy

    if num_episodes < 1:
        raise ValueError(f"num_episodes={num_episodes} must be >= 1.")
    env = envs.make(env_name)
    if env.observation_size != policy.obs_dim:
        raise ValueError(
            f"{env_name} observations have {env.observation_size} dims; the policy expects {policy.obs_dim}."
        )
    batch_size = max(1, min(batch_size, num_episodes))
    num_batches = math.ceil(num_episodes / batch_size)
    evaluate = make_evaluator(policy, env, batch_size, noise=noise)

    def run(params, seed: int, noise_scale: float = 1.0) -> dict:
        keys = jax.random.split(jax.random.PRNGKey(seed), num_batches)
        successes, lengths = [], []
        t0 = time.time()
        for k in tqdm(keys, desc=f"eval {env_name}", disable=not progress, dynamic_ncols=True, leave=False):
            success, length, _ = evaluate(params, k, noise_scale)
            successes.append(np.asarray(success))
            lengths.append(np.asarray(length))
        success = np.concatenate(successes)[:num_episodes]
        length = np.concatenate(lengths)[:num_episodes]
        return {
            "episodes": int(num_episodes),
            "seed": int(seed),
            "success_rate": float(success.mean()),
            "mean_episode_length": float(length.mean()),
            "max_episode_steps": int(env.max_episode_steps),
            "eval_seconds": round(time.time() - t0, 1),
        }

    return run


def probe_schedule(recipe: PretrainRecipe) -> list[int]:
    """Steps after which to probe: probe_first, doubling up to probe_every, then every probe_every.

    Early probes are dense because an easy task (Lift) can pass its whole
    target band within a few hundred steps.
    """
    if recipe.probe_every <= 0:
        return []
    steps = set(range(recipe.probe_every, recipe.steps, recipe.probe_every))
    first = recipe.probe_first
    while 0 < first < min(recipe.probe_every, recipe.steps):
        steps.add(first)
        first *= 2
    return sorted(steps)


def band_distance(success: float, band: tuple[float, float]) -> tuple[float, float]:
    """Sort key of a probe: distance to the target band, then to its centre."""
    lo, hi = band
    outside = max(lo - success, success - hi, 0.0)
    return outside, abs(success - (lo + hi) / 2)


# ----------------------------------------------------------------------------
# One (env, generator) run
# ----------------------------------------------------------------------------


def _training_pairs(env_name: str, recipe: PretrainRecipe, data_path: pathlib.Path, horizon: int):
    """The recipe's demonstrations and their (observation, action chunk) pairs.

    Episodes with a NaN/inf are dropped with a warning (a physics blow-up in the data), and with
    `successful_only` the failed ones too. Returns (demos, finite mask, obs, chunks).
    """
    demos = load_demonstrations(env_name, recipe, data_path)
    finite = finite_episodes(demos)
    if not finite.all():
        print(
            f"warning: {env_name} demonstrations {data_path}: dropping {int((~finite).sum())} "
            f"episode(s) with NaN/inf (indices {np.flatnonzero(~finite)[:10].tolist()}): a "
            "physics blow-up in the data; report it to the envs owner.",
            flush=True,
        )
    keep = finite & np.asarray(demos["episode_success"], bool) if recipe.successful_only else finite
    obs, chunks = build_chunks(demos["observations"], demos["actions"], demos["episode_ends"], horizon, keep)
    return demos, finite, obs, chunks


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
        "versions": {**provenance.package_versions(), "backend": jax.default_backend()},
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


class _Progress:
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


def _save_resume(
    path: pathlib.Path,
    identity: dict,
    state: TrainState,
    losses: np.ndarray,
    progress: _Progress,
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


def _load_resume(
    path: pathlib.Path, identity: dict, like_state: TrainState, policy: FrozenPolicy, steps: int, progress: _Progress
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
    latest: pathlib.Path, identity: dict, like: TrainState, policy: FrozenPolicy, steps: int, run: _Progress, label: str
):
    """`start` for train_policy: the state saved at `latest`, or None (a fresh run) if none is."""
    if not io_lib.checkpoint_exists(latest):
        print(f"{label} no saved state at {latest}: starting afresh", flush=True)
        return None
    start = _load_resume(latest, identity, like, policy, steps, run)
    print(f"{label} resuming at step {int(start[0].step)} from {latest}", flush=True)
    return start


def _keep_and_save(
    trained: FrozenPolicy,
    losses: np.ndarray,
    recipe: PretrainRecipe,
    run: _Progress,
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
    demos, finite, obs, chunks = _training_pairs(env_name, recipe, data_path, arch.get("horizon", 4))
    key_init, key_train = jax.random.split(jax.random.PRNGKey(recipe.seed))
    policy = init_policy(key_init, obs.shape[1], chunks.shape[-1], kind, num_train_steps=recipe.num_train_steps, **arch)
    out_dir = policy_dir(env_name, kind, out_root)
    provenance = _provenance(env_name, kind, recipe, data_path, demos, finite, len(obs), command, max_train_seconds)
    latest = pathlib.Path(resume_dir or default_resume_dir(env_name, kind)) / "latest"
    identity = {
        "env": env_name,
        "generator": kind,
        "recipe": recipe.to_dict(),
        "arch": arch,
        "data_sha256": provenance["data"]["sha256"],
        "steps_per_call": steps_per_call,
    }
    band = tuple(recipe.target_success)
    run = _Progress(band)
    start = None
    if resume:
        like = make_train_fns(policy, recipe, steps_per_call)[0](key_train)
        start = _resume_point(latest, identity, like, policy, recipe.steps, run, f"[{env_name} {kind}]")

    def save_partial(p: FrozenPolicy, steps_done: int, state: TrainState, losses: np.ndarray):
        meta = dict(provenance, complete=False, steps_done=int(steps_done))
        save_policy(dataclasses.replace(p, params=bf16_round(p.params), metadata=meta), out_dir)
        _save_resume(latest, identity, state, losses, run, recipe.steps, policy.params)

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


def _prober(label: str, run: _Progress, evaluate, probe_seed: int, max_train_seconds: float):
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


# ----------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------


def _in_range(cast, lo, hi):
    """An argparse type: `cast` the text and require lo <= value <= hi."""

    def parse(s: str):
        v = cast(s)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside the allowed range [{lo}, {hi}]")
        return v

    return parse


def _positive_int(lo: int, hi: int):
    return _in_range(int, lo, hi)


def _float_in(lo: float, hi: float):
    return _in_range(float, lo, hi)


def _add_task_flags(p: argparse.ArgumentParser) -> None:
    """Which policies are pretrained, from which data, into which folder."""
    p.add_argument(
        "--env",
        default="lift_mjx",
        choices=list(ENV_NAMES) + ["all"],
        help="task to pretrain on, or 'all' for the three tasks",
    )
    p.add_argument(
        "--generator", default="diffusion", choices=list(KINDS) + ["all"], help="generator kind, or 'all' for both"
    )
    p.add_argument(
        "--out",
        default=None,
        help="root directory of the checkpoints (<out>/<env>_<generator>/); "
        "default: the shipped dlsrl_jax/policies (runs/pretrain_smoke with "
        "--smoke, so a smoke run never overwrites shipped policies)",
    )
    p.add_argument(
        "--data-dir",
        default=str(DEFAULT_DATA_DIR),
        help="where demonstration .npz files are read from / collected into",
    )
    p.add_argument(
        "--smoke",
        action="store_true",
        help="tiny CPU budget (8 episodes, 200 steps, 8 eval episodes) to check the "
        "pipeline end to end; the policies are useless",
    )


def _add_recipe_flags(p: argparse.ArgumentParser) -> None:
    """Overrides of the per-task recipe (configs/pretrain.py): data, optimiser and the probes' band."""
    p.add_argument(
        "--episodes", type=_positive_int(1, 100_000), help="number of demonstrations (default: per-task recipe)"
    )
    p.add_argument("--quality", choices=["clean", "mh"], help="demonstration quality")
    p.add_argument("--steps", type=_positive_int(1, 10_000_000), help="gradient steps")
    p.add_argument("--batch-size", type=_positive_int(1, 65_536), help="minibatch size")
    p.add_argument("--lr", type=_float_in(1e-7, 1.0), help="peak learning rate")
    p.add_argument("--warmup-steps", type=_positive_int(0, 1_000_000), help="lr warm-up steps")
    p.add_argument("--ema-decay", type=_float_in(0.0, 0.99999), help="EMA decay")
    p.add_argument("--num-train-steps", type=int, choices=[20, 100], help="DDPM steps T (diffusion)")
    p.add_argument(
        "--successful-only",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="train on successful demonstrations only",
    )
    p.add_argument(
        "--probe-every",
        type=_positive_int(0, 10_000_000),
        help="evaluate every N steps and stop once success is inside the target band "
        "(0: off; default: per-task recipe)",
    )
    p.add_argument(
        "--probe-first",
        type=_positive_int(0, 10_000_000),
        help="first probe step, doubled up to --probe-every (0: regular probes only)",
    )
    p.add_argument(
        "--target-success",
        type=_float_in(0.0, 1.0),
        nargs=2,
        metavar=("LO", "HI"),
        help="target band of the base policy's success rate (default: per-task recipe)",
    )


def _add_run_flags(p: argparse.ArgumentParser) -> None:
    """Evaluation, checkpoints, resuming and progress."""
    p.add_argument("--eval-episodes", type=_positive_int(1, 100_000), help="seeded evaluation episodes (default 200)")
    p.add_argument(
        "--eval-batch", type=_positive_int(1, 16_384), default=200, help="episodes evaluated in parallel (lower on CPU)"
    )
    p.add_argument("--seed", type=_positive_int(0, 2**31 - 1), help="training seed")
    p.add_argument(
        "--save-every",
        type=_positive_int(0, 10_000_000),
        default=5000,
        help="write an intermediate checkpoint every N steps (0: only at the end)",
    )
    p.add_argument(
        "--steps-per-call",
        type=_positive_int(1, 100_000),
        default=100,
        help="gradient steps fused into one jitted call",
    )
    p.add_argument(
        "--max-train-seconds",
        type=_float_in(0.0, 1e7),
        default=0.0,
        help="end training at the first probe after this wall time, keeping the probed "
        "policy nearest the band (0: no limit; for time-limited machines)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the complete training state saved every --save-every steps "
        "(in --resume-dir), with the same numbers as an uninterrupted run; the same "
        "recipe, data and --steps-per-call are required",
    )
    p.add_argument(
        "--resume-dir",
        default=None,
        help="where that state is kept (default: runs/pretrain_resume/<env>_<generator>; one (env, generator) only)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def parse_args(argv=None) -> argparse.Namespace:
    """The pretraining CLI's flags, with the errors argparse cannot see itself."""
    p = argparse.ArgumentParser(
        prog="python -m dlsrl_jax.pretrain", description="Behaviour-clone, evaluate and save the frozen base policies."
    )
    _add_task_flags(p)
    _add_recipe_flags(p)
    _add_run_flags(p)
    args = p.parse_args(argv)
    if args.resume_dir is not None and "all" in (args.env, args.generator):
        p.error("--resume-dir names one run's folder: give one --env and one --generator")
    return args


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    command = " ".join(["python -m dlsrl_jax.pretrain"] + list(sys.argv[1:] if argv is None else argv))
    envs_list = list(ENV_NAMES) if args.env == "all" else [args.env]
    kinds = list(KINDS) if args.generator == "all" else [args.generator]
    flag_to_field = {
        "episodes": "episodes",
        "quality": "quality",
        "steps": "steps",
        "batch_size": "batch_size",
        "lr": "lr",
        "warmup_steps": "warmup_steps",
        "ema_decay": "ema_decay",
        "num_train_steps": "num_train_steps",
        "successful_only": "successful_only",
        "eval_episodes": "eval_episodes",
        "probe_every": "probe_every",
        "probe_first": "probe_first",
        "target_success": "target_success",
        "seed": "seed",
    }
    overrides = dict(SMOKE_OVERRIDES) if args.smoke else {}
    overrides.update(
        {field: getattr(args, flag) for flag, field in flag_to_field.items() if getattr(args, flag) is not None}
    )
    if args.out is None:
        args.out = str(REPO_ROOT / "runs" / "pretrain_smoke") if args.smoke else str(POLICIES_DIR)
    print(f"JAX backend: {jax.default_backend()} ({jax.devices()[0].device_kind})", flush=True)
    results = []
    for env_name in envs_list:
        recipe = recipe_for(env_name, **overrides)
        data_path = default_data_path(env_name, recipe, pathlib.Path(args.data_dir))
        for kind in kinds:
            results.append(
                pretrain_one(
                    env_name,
                    kind,
                    recipe,
                    out_root=pathlib.Path(args.out),
                    data_path=data_path,
                    eval_batch=args.eval_batch,
                    save_every=args.save_every,
                    steps_per_call=args.steps_per_call,
                    progress=not args.no_progress,
                    command=command,
                    max_train_seconds=args.max_train_seconds,
                    resume_dir=args.resume_dir and pathlib.Path(args.resume_dir),
                    resume=args.resume,
                )
            )
    print("\nenv          generator   success  mean_len  loss_last")
    for m in results:
        print(
            f"{m['env']:<12} {m['generator']:<10} {m['eval']['success_rate']:>7.3f} "
            f"{m['eval']['mean_episode_length']:>9.1f} {m['train']['loss_last']:>10.4f}"
        )
    return results


if __name__ == "__main__":
    main()
