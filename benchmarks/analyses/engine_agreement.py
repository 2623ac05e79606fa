"""How closely the mujoco engine (MuJoCo's C engine, envs/mujoco_engine.py) follows MJX (run by hand).

Per task: the clean scripted expert runs closed loop on the mujoco engine for --steps control
steps from --envs seeded resets (keys split from PRNGKey(0)); MJX then replays the same actions
open loop from the same resets. Reported per control step: the largest absolute difference over
the envs of the eef position, the object position and the object quaternion (m / unit quaternion),
and per env the first successful step under each engine. A difference of the object's
quaternion of 0.01 is about 1 degree.

    python benchmarks/analyses/engine_agreement.py --env=lift_mjx --steps=60 --out=docs/data/engine_agreement_lift.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

sys.path.insert(0, ".")  # run from the repository root


def rollouts(name: str, envs_n: int, steps: int):
    """(mujoco's per-step (qpos, success), MJX's per-step (qpos, success)) on the same actions."""
    import jax

    import envs

    em, ej = envs.make(name, engine="mujoco"), envs.make(name)
    expert = envs.expert(name, "clean")
    keys = jax.random.split(jax.random.PRNGKey(0), envs_n)

    @jax.jit
    def closed(keys):
        def body(s, k):
            a = jax.vmap(expert)(s, jax.random.split(k, envs_n))
            s = jax.vmap(em.step)(s, a)
            return s, (a, s.pipeline_state.qpos, s.metrics["success"])

        return jax.lax.scan(body, jax.vmap(em.reset)(keys), jax.random.split(jax.random.PRNGKey(5), steps))[1]

    @jax.jit
    def replay(keys, actions):
        def body(s, a):
            s = jax.vmap(ej.step)(s, a)
            return s, (s.pipeline_state.qpos, s.metrics["success"])

        return jax.lax.scan(body, jax.vmap(ej.reset)(keys), actions)[1]

    actions, q_mj, s_mj = closed(keys)
    q_mjx, s_mjx = replay(keys, actions)
    return em, (q_mj, s_mj), (q_mjx, s_mjx)


def summarise(env, mj, mjx) -> dict:
    """Per-step largest differences of eef pos, object pos and quat; first success per env."""
    import jax
    import numpy as np

    def parts(q):
        eef = jax.vmap(jax.vmap(lambda x: env.hand_pose(x)[0]))(q)
        obj = q[..., env._obj_qadr : env._obj_qadr + 7]
        return np.asarray(eef), obj[..., :3], obj[..., 3:]

    a, b = parts(np.asarray(mj[0])), parts(np.asarray(mjx[0]))
    diff = {k: np.abs(x - y).max(axis=(1, 2)).tolist() for k, x, y in zip(("eef_pos", "obj_pos", "obj_quat"), a, b)}

    def first(s):
        s = np.asarray(s)
        return [int(np.argmax(s[:, i])) + 1 if s[:, i].any() else None for i in range(s.shape[1])]

    return {"max_abs_diff_per_step": diff, "first_success_mujoco": first(mj[1]), "first_success_mjx": first(mjx[1])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="lift_mjx", help="task (lift_mjx, can_mjx, square_mjx)")
    p.add_argument("--envs", type=int, default=4, help="seeded episodes, one batch")
    p.add_argument("--steps", type=int, default=60, help="control steps")
    p.add_argument("--out", default=None, help="JSON file to write (default: print only)")
    a = p.parse_args(argv)
    t = time.time()
    env, mj, mjx = rollouts(a.env, a.envs, a.steps)
    out = {"env": a.env, "envs": a.envs, "steps": a.steps, **summarise(env, mj, mjx), "seconds": time.time() - t}
    d = out["max_abs_diff_per_step"]
    for s in range(0, a.steps, max(1, a.steps // 12)):
        print(f"step {s + 1:4d}: eef {d['eef_pos'][s]:.2e}  obj {d['obj_pos'][s]:.2e}  quat {d['obj_quat'][s]:.2e}")
    print("first success, mujoco:", out["first_success_mujoco"], " mjx:", out["first_success_mjx"])
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
