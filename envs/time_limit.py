"""Training episodes as robomimic runs them for DSRL: success does not end an episode.

robomimic's done is never set by success: an episode runs on to its time limit, every step
pays the sparse reward of that step (1 while the success predicate holds), and DSRL stores
the time limit as terminal (no bootstrap; ajwagen/dsrl). `RunsToTimeLimit` wraps one of
our envs, whose own episodes end at the first success (what evaluation reads), so that:

  - done is set only by the time limit (or a simulation gone non-finite, envs/base.py);
  - info["truncation"] is 0: the time limit is terminal, not a cut to bootstrap over;
  - metrics["episode_success"] is 1 once any step of the episode succeeded.

Physics, observations and the per-step success predicate are the wrapped env's.
"""

from __future__ import annotations

import jax.numpy as jnp


class RunsToTimeLimit:
    """An env whose episodes end at the time limit only (attributes pass through to `env`)."""

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, key):
        state = self.env.reset(key)
        return state.replace(metrics={**state.metrics, "episode_success": jnp.zeros(())})

    def step(self, state, action):
        new = self.env.step(state, action)
        timeout = (new.info["steps"] >= self.env.max_episode_steps).astype(jnp.float32)
        done = jnp.maximum(timeout, new.metrics["unstable"])
        info = {**new.info, "truncation": jnp.zeros_like(new.info["truncation"])}
        ever = jnp.maximum(state.metrics["episode_success"], new.metrics["success"])
        return new.replace(done=done, info=info, metrics={**new.metrics, "episode_success": ever})
