"""Multi-device scaling of the fused training step (run by hand).

Measures env steps per second (all agents, training intervals only, the
compiling interval excluded) of
  * a sweep of `--agents` vmapped agents split over 1, 2, 4, ... devices on
    the agent axis, and
  * one large run (one agent, `--large-envs` training envs) split over the
    same device counts on the env axis,
and prints a table. On a CPU host, try it with forced devices:

    XLA_FLAGS=--xla_force_host_platform_device_count=4 \\
        python benchmarks/scaling.py --env=lift_mjx --devices=1,2,4 --preset=cpu

On a multi-GPU host: `python benchmarks/scaling.py --env=can_mjx --preset=gpu
--devices=1,2,4,8 --json=scaling.json`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import jax

sys.path.insert(0, ".")

from configs import train as config_lib  # noqa: E402


def _parse_counts(text: str) -> list[int]:
    counts = [int(x) for x in text.split(",") if x]
    if not counts or min(counts) < 1:
        raise SystemExit(f"--devices={text!r}: give a comma list of counts >= 1, e.g. 1,2,4")
    return counts


def time_layout(cfg, env, policy, placement, intervals: int) -> float:
    """Env steps/s of `intervals` timed training intervals (after one compiling interval)."""
    from dlsrl_jax import driver
    from dlsrl_jax import loop as loop_lib
    from dlsrl_jax.algos import hparams as hparams_lib

    agents = driver.enumerate_agents(cfg, pathlib.Path("/tmp"))
    hp = hparams_lib.stack_hparams([a.hparams for a in agents])
    programs = loop_lib.build_programs(cfg, env, policy)
    states = programs.init(loop_lib.agent_keys([a.seed for a in agents]), hp)
    states, hp, gen_params = driver.place_arguments(placement, states, hp, policy.params)
    states, _ = programs.train_interval(states, hp, gen_params)  # compile + warm-up
    jax.block_until_ready(states.env_steps)
    t0 = time.perf_counter()
    for _ in range(intervals):
        states, _ = programs.train_interval(states, hp, gen_params)
    jax.block_until_ready(states.env_steps)
    dt = time.perf_counter() - t0
    steps = intervals * programs.iterations_per_interval * programs.env_steps_per_iteration * len(agents)
    return steps / dt


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="lift_mjx", help="task (default: %(default)s)")
    p.add_argument("--preset", default="auto", help="cpu, gpu or auto (default: %(default)s)")
    p.add_argument("--devices", default="1,2,4", help="comma list of device counts (default: %(default)s)")
    p.add_argument("--agents", type=int, default=16, help="agents of the sweep, >= 1 (default: %(default)s)")
    p.add_argument("--num-envs", type=int, default=None, help="envs per sweep agent (default: preset)")
    p.add_argument(
        "--large-envs",
        type=int,
        default=None,
        help="envs of the one large run (default: 16 x the sweep's envs per agent)",
    )
    p.add_argument("--eval-every", type=int, default=None, help="env steps per timed interval per agent")
    p.add_argument("--intervals", type=int, default=2, help="timed intervals, >= 1 (default: %(default)s)")
    p.add_argument(
        "--random-policy",
        action="store_true",
        help="an untrained paper-size generator instead of the shipped base policy",
    )
    p.add_argument("--json", default=None, help="also write the results here")
    args = p.parse_args()
    counts = _parse_counts(args.devices)
    if max(counts) > len(jax.devices()):
        raise SystemExit(f"--devices={args.devices}: only {len(jax.devices())} device(s) here")
    if args.agents < 1 or args.intervals < 1:
        raise SystemExit("--agents and --intervals must be >= 1")

    import envs
    from dlsrl_jax import distributed, generator

    base = config_lib.resolve(
        args.env, args.preset, num_envs=args.num_envs, eval_every=args.eval_every, checkpoints=False
    )
    env = envs.make(args.env)
    if args.random_policy:
        policy = generator.init_policy(jax.random.PRNGKey(0), env.observation_size, kind=base.generator)
    else:
        policy = generator.load(args.env, base.generator)
    sweep_cfg = config_lib.validate(dataclasses.replace(base, seeds=args.agents))
    large_envs = args.large_envs or 16 * base.num_envs
    large_cfg = config_lib.validate(
        dataclasses.replace(base, num_envs=large_envs, eval_every=max(base.eval_every, large_envs * policy.horizon))
    )
    rows = []
    for n in counts:
        for label, cfg, layout, size in (
            ("sweep", sweep_cfg, "agents", args.agents),
            ("large run", large_cfg, "envs", 1),
        ):
            plan = distributed.plan_placement(size, cfg.num_envs, devices=n, layout=layout) if n > 1 else None
            sps = time_layout(cfg, env, policy, plan, args.intervals)
            rows.append(dict(layout=label, devices=n, agents=size, envs_per_agent=cfg.num_envs, env_steps_per_s=sps))
            print(
                f"{label:9s} devices={n}  agents={size:3d}  envs/agent={cfg.num_envs:5d}  {sps:12,.0f} env steps/s",
                flush=True,
            )
    for label in ("sweep", "large run"):
        one = next((r["env_steps_per_s"] for r in rows if r["layout"] == label and r["devices"] == 1), None)
        for r in rows:
            if r["layout"] == label and one:
                r["speedup"] = r["env_steps_per_s"] / one
    print("\n| layout | devices | env steps/s | speed-up |\n| --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['layout']} | {r['devices']} | {r['env_steps_per_s']:,.0f} | {r.get('speedup', float('nan')):.2f}x |"
        )
    meta = dict(
        backend=jax.default_backend(),
        device_kind=jax.devices()[0].device_kind,
        jax=jax.__version__,
        env=args.env,
        preset=base.preset,
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(meta=meta, rows=rows), fh, indent=2)


if __name__ == "__main__":
    main()
