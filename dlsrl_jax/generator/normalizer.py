"""Observation and action normalisation, computed from the demonstrations.

- Observations: z-score per dimension (mean, std floored at `MIN_OBS_STD`),
  then clipped to +-`OBS_CLIP` so that far out-of-distribution states cannot
  blow up the network's inputs.
- Actions: per-dimension min-max to [-1, 1] (Diffusion Policy's "limits"
  normaliser), so that clipping the predicted x_0 to [-1, 1] keeps every
  generated action inside the range seen in the data. The half-range is
  floored at `MIN_ACTION_HALF_RANGE` so a constant dimension stays constant.

The statistics are arrays inside the policy's params pytree (under
"normalizer") so that save/load and jit handle them like any other frozen
parameter; `FrozenPolicy.sample` stops gradients through them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

MIN_OBS_STD = 1e-3
OBS_CLIP = 10.0
MIN_ACTION_HALF_RANGE = 1e-3


def fit_normalizer(observations: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics from flat (T, obs_dim) observations and (T, d_a) actions."""
    observations = np.asarray(observations, np.float64)
    actions = np.asarray(actions, np.float64)
    if observations.ndim != 2 or actions.ndim != 2 or len(observations) != len(actions):
        raise ValueError(
            "fit_normalizer expects observations (T, obs_dim) and actions (T, d_a) with the "
            f"same T; got {observations.shape} and {actions.shape}."
        )
    if not (np.all(np.isfinite(observations)) and np.all(np.isfinite(actions))):
        raise ValueError("fit_normalizer: the demonstrations contain NaN or inf.")
    lo, hi = actions.min(axis=0), actions.max(axis=0)
    return {
        "obs_mean": observations.mean(axis=0).astype(np.float32),
        "obs_std": np.maximum(observations.std(axis=0), MIN_OBS_STD).astype(np.float32),
        "action_center": ((hi + lo) / 2).astype(np.float32),
        "action_half_range": np.maximum((hi - lo) / 2, MIN_ACTION_HALF_RANGE).astype(np.float32),
    }


def identity_normalizer(obs_dim: int, action_dim: int) -> dict[str, np.ndarray]:
    """No-op statistics for an untrained policy."""
    return {
        "obs_mean": np.zeros((obs_dim,), np.float32),
        "obs_std": np.ones((obs_dim,), np.float32),
        "action_center": np.zeros((action_dim,), np.float32),
        "action_half_range": np.ones((action_dim,), np.float32),
    }


def normalize_obs(stats, obs: jax.Array) -> jax.Array:
    return jnp.clip((obs - stats["obs_mean"]) / stats["obs_std"], -OBS_CLIP, OBS_CLIP)


def normalize_actions(stats, actions: jax.Array) -> jax.Array:
    return (actions - stats["action_center"]) / stats["action_half_range"]


def unnormalize_actions(stats, actions_normalized: jax.Array) -> jax.Array:
    return actions_normalized * stats["action_half_range"] + stats["action_center"]
