"""Control steps per second of the MJX task ports (run by hand, not a test).

For each task and batch size, in the same process:
  env      jit(vmap(scan of env.step)) with random actions (the env layer)
  raw      jit(vmap(scan of mjx.step)) of the same model, same batch, from the
           same reset states, SUBSTEPS physics steps counted as one control step
  overhead 1 - env / raw
and once per task, classic MuJoCo `mj_step` on one CPU core (SUBSTEPS
mj_step per control step, ctrl held).

--physics=mujoco times the env on the mujoco engine (MuJoCo's C engine by a host
callback, envs/mujoco_engine.py; --threads host threads) instead; raw mjx is
then not measured.

CPU:  python benchmarks/env_throughput.py --batch-sizes=16,64,256
GPU:  XLA_FLAGS=--xla_gpu_triton_gemm_any=true \
        python benchmarks/env_throughput.py --batch-sizes=1024,4096,16384 --steps=100
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

sys.path.insert(0, ".")  # run from the repository root


def _bench(fn, *args, repeats: int):
    import jax

    jax.block_until_ready(fn(*args))  # compile + warm up
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def measure(env_name: str, batch: int, steps: int, repeats: int, physics: dict, engine: dict | None = None):
    import jax
    from mujoco import mjx

    import envs
    from envs import scene

    env = envs.make(env_name, **physics, **(engine or {}))
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    states = jax.jit(jax.vmap(env.reset))(keys)

    def env_roll(state, key):
        def body(s, k):
            return env.step(s, jax.random.uniform(k, (7,), minval=-1.0, maxval=1.0)), ()

        s, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s.obs

    def raw_roll(d):
        d = jax.lax.fori_loop(0, steps * scene.SUBSTEPS, lambda _, x: mjx.step(env.sys, x), d)
        return d.qpos

    f_env = jax.jit(jax.vmap(env_roll))
    f_raw = jax.jit(jax.vmap(raw_roll))
    t_env = _bench(f_env, states, keys, repeats=repeats)
    if env.engine != "mjx":
        return batch * steps / t_env, float("nan")
    t_raw = _bench(f_raw, states.pipeline_state, repeats=repeats)
    return batch * steps / t_env, batch * steps / t_raw


def classic(env_name: str, steps: int, physics: dict):
    """Classic mujoco.mj_step on one core from a reset state, ctrl held."""
    import jax
    import mujoco
    import numpy as np

    import envs
    from envs import scene

    env = envs.make(env_name, **physics)
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(s.pipeline_state.qpos)
    d.ctrl[:] = np.asarray(s.pipeline_state.ctrl)
    mujoco.mj_forward(m, d)
    n = steps * scene.SUBSTEPS
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return steps / (time.perf_counter() - t)


def main(argv=None) -> None:
    import envs

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", default=",".join(envs.ENV_NAMES), help=f"comma-separated subset of {envs.ENV_NAMES}")
    p.add_argument("--batch-sizes", default="16,64,256", help="comma-separated batch sizes (each 1..65536)")
    p.add_argument("--steps", type=int, default=50, help="control steps per timed rollout (1..2000)")
    p.add_argument("--repeats", type=int, default=2, help="timed repeats, best kept (1..20)")
    p.add_argument(
        "--classic-steps", type=int, default=400, help="control steps for the classic mj_step timing (0 skips it)"
    )
    p.add_argument(
        "--cone",
        default=None,
        choices=("elliptic", "pyramidal"),
        help="override the friction cone (default: the env's)",
    )
    p.add_argument(
        "--physics",
        default="mjx",
        choices=envs.ENGINES,
        help="physics engine of the env: mjx (default) or mujoco (MuJoCo's C engine on the host, for the CPU)",
    )
    p.add_argument("--threads", type=int, default=None, help="host threads of --physics=mujoco (default: one per core)")
    p.add_argument("--out", default=None, help="optional JSON file for the results")
    a = p.parse_args(argv)
    names = [n for n in a.envs.split(",") if n]
    bad = [n for n in names if n not in envs.ENV_NAMES]
    if bad:
        p.error(f"unknown env(s) {bad}; available: {envs.ENV_NAMES}")
    try:
        batches = [int(b) for b in a.batch_sizes.split(",") if b]
    except ValueError:
        p.error("--batch-sizes must be comma-separated integers")
    if not batches or any(not 1 <= b <= 65536 for b in batches):
        p.error("--batch-sizes must each be in 1..65536")
    if not 1 <= a.steps <= 2000 or not 1 <= a.repeats <= 20 or a.classic_steps < 0:
        p.error("--steps in 1..2000, --repeats in 1..20, --classic-steps >= 0")
    physics = {"cone": a.cone} if a.cone else {}
    if a.threads is not None and (a.physics != "mujoco" or a.threads < 1):
        p.error("--threads is a whole number >= 1, and only for --physics=mujoco")
    engine = {"engine": a.physics} if a.threads is None else {"engine": a.physics, "threads": a.threads}

    import jax

    dev = jax.devices()[0]
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    print(
        f"# device: {dev.platform} {getattr(dev, 'device_kind', '')}; host: {machine}; "
        f"jax {jax.__version__}; physics overrides: {physics or 'none'}; engine: {engine}"
    )
    print(f"{'env':<11} {'batch':>6} {'env steps/s':>12} {'raw mjx':>12} {'overhead':>9} {'classic 1 core':>15}")
    results = []
    for name in names:
        cl = classic(name, a.classic_steps, physics) if a.classic_steps else float("nan")
        for b in batches:
            env_rate, raw_rate = measure(name, b, a.steps, a.repeats, physics, engine)
            row = dict(
                env=name,
                batch=b,
                env_steps_per_s=env_rate,
                raw_mjx_steps_per_s=raw_rate,
                overhead=1.0 - env_rate / raw_rate,
                classic_steps_per_s=cl,
                device=f"{dev.platform} {getattr(dev, 'device_kind', '')}",
                physics=a.physics,
                threads=a.threads,
            )
            results.append(row)
            print(
                f"{name:<11} {b:>6} {env_rate:>12.0f} {raw_rate:>12.0f} {row['overhead']:>8.1%} {cl:>15.0f}", flush=True
            )
            if a.out:  # after every row, so a run cut off by a time limit keeps what it measured
                with open(a.out, "w") as f:
                    json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
