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

Runs unchanged on CPU or GPU (JAX picks the backend). The package, by idea:

  demos.py       the demonstrations as (observation, action chunk) training pairs
  training.py    AdamW with warm-up and cosine decay, EMA weights, steps fused per jitted call
  evaluation.py  the frozen policy on seeded episodes; when to probe, how near the band
  run.py         one (env, generator) run: probes, the kept policy, metadata, resume state
  cli.py         the flags and main
  agent_obs_range.py  the agents' observation range beside each policy (its own command:
                 python -m dlsrl_jax.pretrain.agent_obs_range)
"""

from __future__ import annotations

from dlsrl_jax.pretrain.cli import main, parse_args
from dlsrl_jax.pretrain.demos import build_chunks, finite_episodes, load_demonstrations
from dlsrl_jax.pretrain.evaluation import band_distance, episode_evaluator, make_evaluator, probe_schedule
from dlsrl_jax.pretrain.run import pretrain_one
from dlsrl_jax.pretrain.training import TrainState, bf16_round, make_train_fns, train_policy

__all__ = [
    "TrainState",
    "band_distance",
    "bf16_round",
    "build_chunks",
    "episode_evaluator",
    "finite_episodes",
    "load_demonstrations",
    "main",
    "make_evaluator",
    "make_train_fns",
    "parse_args",
    "pretrain_one",
    "probe_schedule",
    "train_policy",
]
