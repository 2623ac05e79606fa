"""Demonstration files: format of docs/INTERFACES.md, episode boundaries,
reproducible keys, load_or_collect."""

import json

import jax
import numpy as np
import pytest

import envs
from dlsrl_jax import data


@pytest.fixture(scope="module")
def lift_demos():
    # 3 episodes in chunks of 2: exercises a partial last chunk
    return data.collect("lift_mjx", episodes=3, quality="clean", seed=11, chunk=2, progress=False)


def test_format_and_dtypes(lift_demos):
    d = lift_demos
    T = d["observations"].shape[0]
    assert d["observations"].dtype == np.float32 and d["observations"].shape == (T, 19)
    assert d["actions"].dtype == np.float32 and d["actions"].shape == (T, 7)
    assert d["episode_ends"].dtype == np.int64 and d["episode_ends"].shape == (3,)
    assert d["episode_success"].dtype == bool and d["episode_success"].shape == (3,)
    meta = json.loads(d["metadata"])
    assert meta["env"] == "lift_mjx" and meta["quality"] == "clean"
    assert meta["episodes"] == 3 and meta["seed"] == 11
    assert "jax" in meta["versions"] and "mujoco" in meta["versions"]


def test_episode_boundaries_and_success(lift_demos):
    d = lift_demos
    ends = d["episode_ends"]
    assert np.all(np.diff(ends) > 0) and ends[-1] == len(d["actions"])
    lengths = np.diff(np.concatenate([[0], ends]))
    assert np.all(lengths <= 300)
    assert np.all(d["episode_success"])  # clean expert
    # episodes end at success: the last kept step lifted the cube, earlier ones did not
    env = envs.make("lift_mjx")
    reset = jax.jit(env.reset)
    starts = np.concatenate([[0], ends[:-1]])
    for i, (s, e) in enumerate(zip(starts, ends)):
        # first observation is the reset observation of episode i's key
        k_reset, _ = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(11), i))
        np.testing.assert_allclose(d["observations"][s], np.asarray(reset(k_reset).obs), atol=1e-6)
        assert np.all(d["observations"][s:e, 2] <= 0.84 + 1e-6)  # cube z before each action
    assert np.all(np.abs(d["actions"]) <= 1.0)


def test_save_load_and_load_or_collect(lift_demos, tmp_path):
    path = str(tmp_path / "lift.npz")
    data.save(path, lift_demos)
    got = data.load_or_collect("lift_mjx", 3, "clean", 11, path)  # loads, no collection
    for k in ("observations", "actions", "episode_ends", "episode_success"):
        np.testing.assert_array_equal(got[k], lift_demos[k])
    assert json.loads(got["metadata"]) == json.loads(lift_demos["metadata"])
    with pytest.raises(ValueError, match="asked for"):
        data.load_or_collect("lift_mjx", 4, "clean", 11, path)


def test_cli_and_collect_validate_arguments():
    with pytest.raises(SystemExit):
        data.main(["--env=lift_mjx", "--episodes=0", "--out=/tmp/x.npz"])
    with pytest.raises(SystemExit):
        data.main(["--env=lift", "--out=/tmp/x.npz"])
    with pytest.raises(ValueError, match="quality"):
        data.collect("lift_mjx", 1, quality="great")
