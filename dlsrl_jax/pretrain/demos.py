"""The demonstrations a base policy is cloned from, as (observation, action chunk) training pairs.

The recipe's demonstrations (configs/tasks.py: expert quality, episodes, seed) come from
`dlsrl_jax.data.load_or_collect`, collected when the .npz is missing; episodes with a NaN/inf
are dropped, and with `successful_only` the failed ones too.
"""

from __future__ import annotations

import hashlib
import pathlib

import numpy as np

from configs.pretrain import PretrainRecipe

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
DEFAULT_DATA_DIR = REPO_ROOT / "data"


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


def training_pairs(env_name: str, recipe: PretrainRecipe, data_path: pathlib.Path, horizon: int):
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
