"""Behaviour cloning of one generator: AdamW (linear warm-up, cosine decay), EMA weights, fused steps.

`train_policy` runs `steps_per_call` gradient steps per jitted call on the device-resident
normalised pairs, calls back for probes and checkpoints between calls, and continues a saved
TrainState with the same numbers as an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from configs.pretrain import PretrainRecipe
from dlsrl_jax.generator import normalizer
from dlsrl_jax.generator.policy import FrozenPolicy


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

    def checkpoint(s):
        if on_checkpoint is not None:
            on_checkpoint(current_policy(s), int(s.step), s, _concatenated(losses))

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
            if _crossed(save_every, steps_done, steps_per_call):  # after the probe: a resumed run has its result
                checkpoint(state)
    except KeyboardInterrupt:
        checkpoint(state)
        raise
    finally:
        bar.close()
    return current_policy(state), _concatenated(losses)[: recipe.steps]


def _crossed(every: int, steps_done: int, steps_per_call: int) -> bool:
    """Whether the call that ended at `steps_done` passed a multiple of `every` (0: never)."""
    return bool(every) and steps_done // every > (steps_done - steps_per_call) // every


def _concatenated(losses: list[np.ndarray]) -> np.ndarray:
    """The per-step losses of the calls so far, as one array."""
    return np.concatenate(losses) if losses else np.zeros((0,), np.float32)
