"""Roll out one episode and write a video with MuJoCo's renderer.

    MUJOCO_GL=egl python -m envs.play --env=can_mjx --policy=expert --video=out.mp4

The episode runs in MJX (jitted step); each frame is rendered from the
classic `mujoco.MjModel` after copying the MJX state into a `mujoco.MjData`.
Headless machines need an offscreen GL: MUJOCO_GL=egl (GPU / libEGL) or
MUJOCO_GL=osmesa (CPU, apt install libosmesa6).
"""

from __future__ import annotations

import argparse
import sys

POLICIES = ("expert", "expert_mh", "random", "zero")


def rollout(env_name: str, policy: str, seed: int, steps: int | None):
    """Returns (env, list of qpos (nq,), per-episode info, success flags)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import envs

    env = envs.make(env_name)
    if policy == "expert":
        pi = envs.expert(env_name, "clean")
    elif policy == "expert_mh":
        pi = envs.expert(env_name, "mh")
    elif policy == "random":
        pi = lambda s, k: jax.random.uniform(k, (7,), minval=-1.0, maxval=1.0)
    else:
        pi = lambda s, k: jnp.zeros(7)

    @jax.jit
    def act_and_step(state, key):
        return env.step(state, pi(state, key))

    key = jax.random.PRNGKey(seed)
    k_reset, key = jax.random.split(key)
    state = jax.jit(env.reset)(k_reset)
    qpos, success = [np.asarray(state.pipeline_state.qpos)], [0.0]
    horizon = steps or env.max_episode_steps
    for _ in range(horizon):
        key, k = jax.random.split(key)
        state = act_and_step(state, k)
        qpos.append(np.asarray(state.pipeline_state.qpos))
        success.append(float(state.metrics["success"]))
        if float(state.done) > 0 and steps is None:
            break
    return env, qpos, jax.device_get(state.info), success


def render(env, qpos_list, info, camera: str, width: int, height: int):
    import mujoco
    import numpy as np

    m = env.mj_model
    if "cube_half" in info:  # this episode's cube size (Lift randomises it)
        m.geom_size[env._cube_geom] = np.asarray(info["cube_half"])
    data = mujoco.MjData(m)
    frames = []
    with mujoco.Renderer(m, height=height, width=width) as renderer:
        for q in qpos_list:
            data.qpos[:] = q
            mujoco.mj_forward(m, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render().copy())
    return frames


def main(argv=None) -> None:
    import envs

    p = argparse.ArgumentParser(description="Roll out one episode and write an mp4.")
    p.add_argument("--env", required=True, choices=envs.ENV_NAMES, help="task")
    p.add_argument(
        "--policy", default="expert", choices=POLICIES, help="expert (clean), expert_mh, random or zero actions"
    )
    p.add_argument("--video", required=True, help="output .mp4 (or .gif) path")
    p.add_argument("--seed", type=int, default=0, help="episode seed (>= 0)")
    p.add_argument(
        "--steps", type=int, default=None, help="fixed number of control steps (1..1000); default: until done"
    )
    p.add_argument("--camera", default="frontview", choices=("frontview", "agentview"), help="camera of the scene")
    p.add_argument("--width", type=int, default=480, help="frame width (64..640)")
    p.add_argument("--height", type=int, default=360, help="frame height (64..480)")
    a = p.parse_args(argv)
    if a.seed < 0:
        p.error("--seed must be >= 0")
    if a.steps is not None and not 1 <= a.steps <= 1000:
        p.error("--steps must be in 1..1000")
    if not (64 <= a.width <= 640 and 64 <= a.height <= 480):
        p.error("--width must be in 64..640 and --height in 64..480")
    env, qpos, info, success = rollout(a.env, a.policy, a.seed, a.steps)
    try:
        frames = render(env, qpos, info, a.camera, a.width, a.height)
    except Exception as e:  # no GL context: say what to install
        sys.exit(
            f"rendering failed ({e}); set MUJOCO_GL=egl (GPU) or MUJOCO_GL=osmesa "
            "(apt install libosmesa6) -- see docs/envs.md"
        )
    import imageio.v2 as imageio

    imageio.mimsave(a.video, frames, fps=int(round(1.0 / env.control_dt)))
    print(f"wrote {a.video}: {len(frames)} frames, success={max(success) > 0}", file=sys.stderr)


if __name__ == "__main__":
    main()
