"""A tiny pure-JAX point-reaching task with the brax/`envs` State contract, and its tests.

Other test files import `ToyReachEnv` and `tiny_policy` from here: the
training loop is tested on this toy task (cheap to compile) and on a tiny,
randomly initialised generator, as the real MJX envs cost minutes to compile.

Task: a point in [-1, 1]^2 must reach a goal; action entries 0-1 move it by
at most `speed` per step (the other entries are ignored), success when within
`radius` of the goal (the episode terminates), truncation at
`max_episode_steps`. Observation: (position, goal, 0-padding) of `obs_dim`.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

from configs.train import TrainConfig, validate
from dlsrl_jax import generator
from dlsrl_jax import loop as loop_lib


class ToyReachEnv(Env):
    def __init__(self, obs_dim: int = 6, max_episode_steps: int = 12, speed: float = 0.25, radius: float = 0.25):
        self._obs_dim = obs_dim
        self.max_episode_steps = max_episode_steps
        self.speed = speed
        self.radius = radius

    @property
    def observation_size(self) -> int:
        return self._obs_dim

    @property
    def action_size(self) -> int:
        return 7

    @property
    def backend(self) -> str:
        return "toy"

    def _obs(self, pos, goal):
        pad = jnp.zeros((self._obs_dim - 4,), jnp.float32)
        return jnp.concatenate([pos, goal, pad])

    def reset(self, rng) -> State:
        k_pos, k_goal = jax.random.split(rng)
        pos = jax.random.uniform(k_pos, (2,), minval=-1.0, maxval=1.0)
        goal = jax.random.uniform(k_goal, (2,), minval=-0.8, maxval=0.8)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state={"pos": pos, "goal": goal},
            obs=self._obs(pos, goal),
            reward=zero,
            done=zero,
            metrics={"success": zero, "unstable": zero},
            info={"steps": jnp.zeros((), jnp.int32), "truncation": zero},
        )

    def step(self, state: State, action) -> State:
        action = jnp.clip(action, -1.0, 1.0)
        pos = jnp.clip(state.pipeline_state["pos"] + self.speed * action[:2], -1.0, 1.0)
        goal = state.pipeline_state["goal"]
        success = (jnp.linalg.norm(pos - goal) < self.radius).astype(jnp.float32)
        steps = state.info["steps"] + 1
        timeout = (steps >= self.max_episode_steps).astype(jnp.float32)
        done = jnp.maximum(success, timeout)
        truncation = timeout * (1.0 - success)
        return State(
            pipeline_state={"pos": pos, "goal": goal},
            obs=self._obs(pos, goal),
            reward=success,
            done=done,
            metrics={"success": success, "unstable": jnp.zeros((), jnp.float32)},
            info={"steps": steps, "truncation": truncation},
        )


def tiny_policy(obs_dim: int = 6, kind: str = "diffusion", seed: int = 0):
    """A randomly initialised, very small frozen generator (untrained base policy).

    `init_policy` zero-initialises the denoiser's output head (an untrained net
    predicts 0, so its samples would not depend on obs or delta); the head gets
    random weights here so that obs, z and delta all shape the actions.
    """
    policy = generator.init_policy(
        jax.random.PRNGKey(seed),
        obs_dim,
        7,
        kind,
        width=16,
        num_blocks=2,
        num_heads=2,
        mlp_ratio=2,
        time_embed_dim=8,
        num_sample_steps=4,
    )
    params = policy.params
    head = params["net"]["head"]
    kernel = 0.1 * jax.random.normal(jax.random.PRNGKey(seed + 1), head["kernel"].shape)
    net = {**params["net"], "head": {**head, "kernel": kernel}}
    # the agents' observation range, as a shipped policy's agent_obs_range.json gives it
    obs_range = {"low": [-2.0] * obs_dim, "high": [2.0] * obs_dim}
    return dataclasses.replace(policy, params={**params, "net": net}, metadata={"agent_obs_range": obs_range})


@functools.cache
def shared_env() -> ToyReachEnv:
    """One env object per test run (pytest process), so compiled training programs are reused across files."""
    return ToyReachEnv()


@functools.cache
def shared_policy():
    """The toy generator, its params committed to the device as a loaded checkpoint's are
    (a run must not compile its interval twice when the fresh state is not committed)."""
    policy = tiny_policy(shared_env().observation_size)
    return dataclasses.replace(policy, params=jax.device_put(policy.params, jax.devices()[0]))


def tiny_config(**overrides) -> TrainConfig:
    """A training config small enough to compile and run in seconds on the toy task."""
    base = dict(
        env="lift_mjx",
        algo="dlsrl",
        preset="cpu",
        num_envs=4,
        utd=2,
        batch_size=8,
        buffer_size=256,
        initial_rollout_iterations=2,
        hidden_width=16,
        hidden_layers=1,
        mapper_width=8,
        u_dim=4,
        eval_every=32,
        eval_episodes=6,
        selection_episodes=4,
        steps=96,
        distill_steps=2,
        adapter_warmup=0,
        adapter_ramp=16,
    )
    base.update(overrides)
    return validate(TrainConfig(**base))


def without_wall_time(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


def interrupted_and_resumed_rows(cfg: TrainConfig, out) -> list[dict]:
    """Metrics rows (without wall_time) of `cfg` on the toy task, stopped after one interval and resumed."""
    from dlsrl_jax import driver

    driver.run_training(cfg, shared_env(), shared_policy(), out, progress=False, stop_after_intervals=1)
    resumed = driver.run_training(
        dataclasses.replace(cfg, resume=True), shared_env(), shared_policy(), out, progress=False
    )
    return without_wall_time(resumed.rows["seed=0"])


# ----------------------------------------------------------------------------
# Tests of the chunk executor and resets on the toy task.
# ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def env():
    return ToyReachEnv()


def _states(env, n, seed=0):
    return jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(seed), n))


def test_chunk_stops_accruing_after_done_and_freezes_state(env):
    state = _states(env, 3)
    # env 0 starts 3 steps from the horizon so it is truncated after 3 of the 4 steps.
    steps = state.info["steps"].at[0].set(env.max_episode_steps - 3)
    state = state.replace(info={**state.info, "steps": steps})
    actions = jnp.zeros((3, 4, 7))  # standing still: no success, -1 per executed step
    final, chunk = jax.jit(lambda s, a: loop_lib.execute_chunk(env, s, a, jnp.ones(3), -1.0))(state, actions)
    np.testing.assert_allclose(np.asarray(chunk["steps"]), [3.0, 4.0, 4.0])
    np.testing.assert_allclose(np.asarray(chunk["reward"]), [-3.0, -4.0, -4.0])
    np.testing.assert_allclose(np.asarray(chunk["done"]), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(np.asarray(chunk["truncated"]), [1.0, 0.0, 0.0])
    # the truncated env's state is the one of its last executed step
    assert int(final.info["steps"][0]) == env.max_episode_steps


def test_chunk_success_mid_chunk(env):
    state = _states(env, 1, seed=3)
    goal = jnp.array([0.5, 0.0])
    # place the point 2.5 steps from its goal along x: inside the radius after 2 steps
    pos = goal - jnp.array([2.5 * env.speed, 0.0])
    ps = {"pos": pos[None], "goal": goal[None]}
    state = state.replace(pipeline_state=ps)
    actions = jnp.zeros((1, 4, 7)).at[0, :, 0].set(1.0)
    final, chunk = loop_lib.execute_chunk(env, state, actions, jnp.ones(1), -1.0)
    # success at the second step: rewards (0 - 1) + (1 - 1) = -1, 2 steps, terminal
    assert float(chunk["steps"][0]) == 2.0
    assert float(chunk["reward"][0]) == -1.0
    assert float(chunk["success"][0]) == 1.0
    assert float(chunk["truncated"][0]) == 0.0
    # frozen after success: position did not move past the success step
    np.testing.assert_allclose(
        np.asarray(final.pipeline_state["pos"][0]), np.asarray(pos + jnp.array([2 * env.speed, 0.0])), atol=1e-6
    )


def test_reset_done_uses_fresh_keys(env):
    state = _states(env, 4)
    state = state.replace(done=jnp.ones(4))
    a = loop_lib.reset_done(env, state, jax.random.PRNGKey(1))
    b = loop_lib.reset_done(env, state, jax.random.PRNGKey(2))
    # new episodes differ across resets (not the same initial state every time) and envs
    assert not np.allclose(np.asarray(a.obs), np.asarray(b.obs))
    assert len({tuple(np.round(np.asarray(o), 5)) for o in a.obs}) == 4
    assert float(jnp.sum(a.done)) == 0.0
    # envs that are not done are untouched
    partly = state.replace(done=jnp.array([0.0, 1.0, 0.0, 0.0]))
    c = loop_lib.reset_done(env, partly, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(np.asarray(c.obs[0]), np.asarray(state.obs[0]))
    assert not np.allclose(np.asarray(c.obs[1]), np.asarray(state.obs[1]))
