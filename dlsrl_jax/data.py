"""Demonstrations from the scripted experts (the base policies' training data).

    python -m dlsrl_jax.data --env=can_mjx --episodes=300 --quality=mh --out=data/can_mh.npz

Episodes are rolled out with one jitted, vmapped `lax.scan` over a whole
episode, in chunks of `--chunk` episodes (a tqdm bar counts episodes).  Each
episode keeps its steps up to and including the step that ended it (success
or horizon).  The .npz holds (see docs/INTERFACES.md):

  observations float32 (T, obs_dim)   obs before each action
  actions      float32 (T, 7)
  episode_ends int64 (E,)             exclusive end of each episode in T
  episode_success bool (E,)
  metadata     JSON string: env, quality, episodes, seed, versions

Episode i uses the key fold_in(PRNGKey(seed), i), so the data do not depend
on the chunk size.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

import envs
from configs import tasks as tasks_lib
from dlsrl_jax import provenance
from envs import experts


def _episode_fn(env, policy):
    """(key) -> per-step (obs, action, done, success) of one full-horizon episode."""

    def episode(key):
        k_reset, k_policy = jax.random.split(key)
        state = env.reset(k_reset)

        def body(state, k):
            action = policy(state, k)
            nxt = env.step(state, action)
            return nxt, (state.obs, action, nxt.done, nxt.metrics["success"])

        _, out = jax.lax.scan(body, state, jax.random.split(k_policy, env.max_episode_steps))
        return out

    return episode


# Collection is run-time bound (whole episodes of contact-rich physics), so its program is
# always compiled at XLA's full backend optimisation, whatever XLA_FLAGS says (the test suite
# compiles everything else at level 0, where compilation, not running, dominates).
FULL_OPTIMISATION = {"xla_backend_optimization_level": 3}


@functools.cache
def _runner(env_name: str, quality: str):
    """(env, jitted vmapped episode function), compiled once per process and batch size."""
    env = envs.make(env_name)
    policy = envs.expert(env_name, quality)
    return env, jax.jit(jax.vmap(_episode_fn(env, policy)), compiler_options=FULL_OPTIMISATION)


def collect(
    env_name: str, episodes: int, quality: str = "clean", seed: int = 0, chunk: int = 16, progress: bool = True
) -> dict:
    """Roll out `episodes` expert episodes; returns the .npz arrays as a dict."""
    tasks_lib.task(env_name)  # a ValueError naming the known tasks
    if quality not in experts.QUALITIES:
        raise ValueError(f"quality must be one of {experts.QUALITIES}, got {quality!r}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    env, run = _runner(env_name, quality)
    base = jax.random.PRNGKey(seed)
    chunk = min(chunk, episodes)
    obs_list, act_list, ends, success = [], [], [], []
    total = 0
    from tqdm import tqdm

    bar = tqdm(total=episodes, desc=f"{env_name} {quality}", unit="ep", disable=not progress)
    for start in range(0, episodes, chunk):
        idx = jnp.arange(start, start + chunk)  # fixed chunk: one compilation
        keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(idx)
        obs, act, done, succ = jax.device_get(run(keys))
        for b in range(min(chunk, episodes - start)):
            d = np.asarray(done[b]) > 0
            length = int(np.argmax(d)) + 1 if d.any() else len(d)
            obs_list.append(np.asarray(obs[b, :length], np.float32))
            act_list.append(np.asarray(act[b, :length], np.float32))
            total += length
            ends.append(total)
            success.append(bool(succ[b, length - 1] > 0))
        bar.update(min(chunk, episodes - start))
    bar.close()
    metadata = dict(
        env=env_name,
        quality=quality,
        episodes=episodes,
        seed=seed,
        versions=provenance.package_versions(),
        obs_dim=env.observation_size,
        max_episode_steps=env.max_episode_steps,
        control_dt=env.control_dt,
    )
    return dict(
        observations=np.concatenate(obs_list),
        actions=np.concatenate(act_list),
        episode_ends=np.asarray(ends, np.int64),
        episode_success=np.asarray(success, bool),
        metadata=json.dumps(metadata),
    )


def save(path: str, data: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, **data)
    os.replace(tmp, path)  # never leave a half-written file behind


def load(path: str) -> dict:
    with np.load(path, allow_pickle=False) as f:
        out = {k: f[k] for k in f.files}
    out["metadata"] = str(out["metadata"])
    return out


def load_or_collect(env_name: str, episodes: int, quality: str, seed: int, path: str, progress: bool = True) -> dict:
    """Load `path` if it exists (checking it was made with these settings), else collect."""
    if os.path.exists(path):
        data = load(path)
        meta = json.loads(data["metadata"])
        want = dict(env=env_name, episodes=episodes, quality=quality, seed=seed)
        got = {k: meta.get(k) for k in want}
        if got != want:
            raise ValueError(f"{path} holds {got}, asked for {want}; delete it or pass another path")
        return data
    # Episodes per compiled call: small on a CPU (memory, progress), large on an
    # accelerator, where a batch of 16 leaves the device mostly idle. The data do
    # not depend on it (episode i always uses fold_in(PRNGKey(seed), i)).
    chunk = 16 if jax.default_backend() == "cpu" else 128
    data = collect(env_name, episodes, quality, seed, chunk=chunk, progress=progress)
    save(path, data)
    return data


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", required=True, choices=envs.ENV_NAMES, help="task to collect")
    p.add_argument("--episodes", type=int, default=300, help="number of episodes (>= 1)")
    p.add_argument(
        "--quality",
        default="mh",
        choices=experts.QUALITIES,
        help="clean: proficient expert; mh: mixture of operators (robomimic MH-like)",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed (>= 0)")
    p.add_argument(
        "--chunk", type=int, default=16, help="episodes per jitted batch (1..4096); larger is faster, uses more memory"
    )
    p.add_argument("--out", required=True, help="output .npz path")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be >= 1")
    if a.seed < 0:
        p.error("--seed must be >= 0")
    if not 1 <= a.chunk <= 4096:
        p.error("--chunk must be in 1..4096")
    data = collect(a.env, a.episodes, a.quality, a.seed, chunk=a.chunk)
    save(a.out, data)
    n = len(data["episode_ends"])
    print(
        f"wrote {a.out}: {n} episodes, {len(data['actions'])} steps, success {data['episode_success'].mean():.3f}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
