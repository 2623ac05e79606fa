"""An evaluation's time with its episodes in one batch and split over CPU devices (run by hand).

The frozen base policy on N episodes of the reporting family (dlsrl_jax/loop.py rollout_episodes),
as the training runs' evaluations run it: one batch on one device (--eval-devices=1), or split into
equal parts over k CPU devices (dlsrl_jax/host_devices.py), for each k of --devices. Each layout is
compiled and run once, then run again (the second run is reported, with the cores it kept busy:
process CPU time over wall time). Per-episode outcomes may differ between layouts (the float
rounding of a batch; host_devices.py), so each layout's success is reported too.

    python benchmarks/eval_split.py --env=lift_mjx --episodes=150 --devices=1,2,4 --json=out.json
    taskset -c 0 python benchmarks/eval_split.py ...   # the same on one core
"""

from __future__ import annotations

import argparse
import json
import pathlib
import platform
import resource
import sys
import time

sys.path.insert(0, ".")  # run from the repository root

from dlsrl_jax import host_devices  # noqa: E402  (imports no backend)
from dlsrl_jax import io as io_lib  # noqa: E402


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="lift_mjx", help="task port (lift_mjx, can_mjx, square_mjx)")
    p.add_argument("--generator", default="diffusion", choices=("diffusion", "flow"), help="base policy")
    p.add_argument("--episodes", type=int, default=150, help="episodes per evaluation (1-4096)")
    p.add_argument("--devices", default="1,2", help="comma-separated CPU device counts, each 1-64")
    p.add_argument("--json", type=pathlib.Path, default=None, help="write the timings here")
    args = p.parse_args(argv)
    args.devices = [int(d) for d in args.devices.split(",")]
    if not 1 <= args.episodes <= 4096 or not all(1 <= d <= 64 for d in args.devices):
        p.error("--episodes must be in 1-4096 and every --devices count in 1-64")
    return args


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def time_layouts(env_name: str, generator_kind: str, n: int, counts: list[int]) -> list[dict]:
    import jax
    import numpy as np

    import envs
    from dlsrl_jax import episodes as episodes_lib
    from dlsrl_jax import generator
    from dlsrl_jax import loop as loop_lib
    from dlsrl_jax.algos.interface import base_policy_chunks

    env, policy = envs.make(env_name), generator.load(env_name, generator_kind)
    episodes = episodes_lib.family_episodes(0, "reporting", n)

    def evaluate_any(states, hp, gen_params, base, eps):  # the programs' signature, one agent
        out = loop_lib.rollout_episodes(
            env, lambda obs, keys: base_policy_chunks(policy, gen_params, obs, keys), eps, policy.horizon
        )
        return jax.tree.map(lambda x: x[None], out)

    rows = []
    for count in counts:
        devices = host_devices.evaluation_devices(count)
        if devices is None:
            fn, place, trim = jax.jit(evaluate_any), lambda tree: tree, lambda out, eps: jax.device_get(out)
        else:
            split, place, trim = host_devices.split_episodes(evaluate_any, devices)
            fn = jax.jit(split)
        args = place((np.zeros(()), np.zeros(()), policy.params, np.asarray(True), episodes))
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        first = time.perf_counter() - t
        cpu, t = _cpu_seconds(), time.perf_counter()
        out = trim(fn(*args), episodes)  # on the host, a split's padding episodes dropped
        run = time.perf_counter() - t
        row = dict(
            devices=count,
            first_s=round(first, 1),
            run_s=round(run, 1),
            cores_busy=round((_cpu_seconds() - cpu) / run, 2),
        )
        row.update(success=float(np.mean(out["success"])), mean_length=float(np.mean(out["length"])))
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def main(argv=None) -> dict:
    args = parse_args(argv)
    host_devices.request_cpu_devices(max(args.devices))
    rows = time_layouts(args.env, args.generator, args.episodes, args.devices)
    result = dict(
        env=args.env,
        generator=args.generator,
        episodes=args.episodes,
        cores=host_devices.cores(),
        machine=platform.processor() or platform.machine(),
        layouts=rows,
    )
    if args.json:
        io_lib.write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
