"""The agents' observation normaliser: per-feature min-max to [-1, 1] from the demonstrations.

DSRL's actor and critics read DPPO's robomimic low-dim observations normalised per feature
to [-1, 1] by the dataset's min and max (DPPO's `normalization.npz`); the frozen generator
keeps its own normaliser (dlsrl_jax/generator/normalizer.py). The statistics ship with each
base policy as `agent_obs_range.json` beside its checkpoint, computed from the recipe's
demonstrations (the same expert, quality, episodes and seed as its pretraining data):

    python -m dlsrl_jax.pretrain.agent_obs_range --env=lift_mjx --data=data/lift_mjx_mh_50ep_seed0.npz

(the data file is collected when missing). This module is the range itself (numpy only; the
checkpoint loader reads it), the command that writes it is part of pretraining. A feature whose demonstrations span less than
2 * MIN_HALF_RANGE (a cube's quaternion components that stay near 0 while it rests flat)
gets that half-range, so that a state the demonstrations never reached maps to a few units
instead of thousands. Observations outside the demonstrations' range map outside [-1, 1]:
nothing is clipped, as in DPPO.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

FILE_NAME = "agent_obs_range.json"
MIN_HALF_RANGE = 1e-2


def fit(observations: np.ndarray) -> dict[str, list[float]]:
    """{"low", "high"} per feature of flat (T, obs_dim) observations, the span floored."""
    obs = np.asarray(observations, np.float64)
    if obs.ndim != 2 or not len(obs):
        raise ValueError(f"observations must be (T, obs_dim) with T >= 1, got shape {obs.shape}")
    if not np.all(np.isfinite(obs)):
        raise ValueError("observations contain NaN or inf")
    lo, hi = obs.min(axis=0), obs.max(axis=0)
    centre, half = (hi + lo) / 2, np.maximum((hi - lo) / 2, MIN_HALF_RANGE)
    return {"low": (centre - half).astype(np.float32).tolist(), "high": (centre + half).astype(np.float32).tolist()}


def normalise(low, high, obs):
    """2 (obs - low) / (high - low) - 1 per feature (numpy or jax arrays)."""
    return 2.0 * (obs - low) / (high - low) - 1.0


def read(policy_dir: str | pathlib.Path) -> dict | None:
    """The range shipped beside a policy checkpoint, or None."""
    path = pathlib.Path(policy_dir) / FILE_NAME
    return json.loads(path.read_text()) if path.exists() else None


def write(policy_dir: str | pathlib.Path, observations: np.ndarray, source: dict) -> pathlib.Path:
    path = pathlib.Path(policy_dir) / FILE_NAME
    path.write_text(json.dumps({**fit(observations), "source": source}, indent=1) + "\n")
    return path
