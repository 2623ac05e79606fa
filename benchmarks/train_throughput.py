"""Throughput of the whole fused training interval (collection + replay + K updates).

Measures, for the chosen env / algo / preset (+ overrides):
  * compile time of the interval program and of the evaluation program,
  * env steps per second of training intervals (per agent and all agents),
    excluding compilation, with and without updates (UTD 0 isolates the
    collection: actor + generator decode + MJX steps + replay writes),
  * one evaluation's time (eval_episodes reporting + selection_episodes selection episodes).

    python benchmarks/train_throughput.py --env=lift_mjx --preset=cpu
    python benchmarks/train_throughput.py --env=can_mjx --preset=gpu --agents=1,4,12
    python benchmarks/train_throughput.py --random-policy   # untrained paper-size generator
    python benchmarks/train_throughput.py --preset=gpu --matmul-dtype=float32,bfloat16  # before/after

With --random-policy the generator is an untrained paper-size Transformer
(same cost as a trained one), so the benchmark runs before base policies ship.
`--matmul-dtype` (one value or a comma list) measures every row per compute
precision of the generator's and the agents' matmuls (TrainConfig.matmul_dtype).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import jax

sys.path.insert(0, ".")

from configs import train as config_lib  # noqa: E402
from configs.tasks import TASKS  # noqa: E402


def measure(c, env, policy, n_agents: int, args, with_eval: bool) -> dict:
    """One row of config `c`: init, first (compiling) and timed intervals, and (with_eval) evaluation."""
    from dlsrl_jax import episodes as episodes_lib
    from dlsrl_jax import loop as loop_lib
    from dlsrl_jax.algos import hparams as hparams_lib

    programs = loop_lib.build_programs(c, env, policy)
    hp = hparams_lib.stack_hparams([c.float_hparams()] * n_agents)
    keys = loop_lib.agent_keys(list(range(n_agents)))
    t = time.time()
    states = programs.init(keys, hp)
    states, hp, gen_params = loop_lib.commit_to_device((states, hp, policy.params))
    jax.block_until_ready(states)
    t_init = time.time() - t
    t = time.time()
    states, m = programs.train_interval(states, hp, gen_params)
    jax.block_until_ready(m)
    t_first = time.time() - t
    t = time.time()
    for _ in range(args.intervals):
        states, m = programs.train_interval(states, hp, gen_params)
    jax.block_until_ready(m)
    dt = (time.time() - t) / args.intervals
    steps = programs.iterations_per_interval * programs.env_steps_per_iteration
    row = dict(
        device=str(jax.devices()[0]),
        env=c.env,
        algo=c.algo,
        preset=c.preset,
        matmul_dtype=c.matmul_dtype,
        agents=n_agents,
        num_envs=c.num_envs,
        utd=c.utd,
        batch_size=c.batch_size,
        hidden_width=c.hidden_width,
        sample_steps=policy.num_sample_steps,
        iterations_per_interval=programs.iterations_per_interval,
        init_s=round(t_init, 2),
        first_interval_s=round(t_first, 2),
        interval_s=round(dt, 3),
        env_steps_per_s_per_agent=round(steps / dt, 1),
        env_steps_per_s_total=round(n_agents * steps / dt, 1),
        updates_per_s_per_agent=round(programs.iterations_per_interval * c.utd / dt, 2),
    )
    if with_eval:
        episodes = loop_lib.commit_to_device(
            episodes_lib.evaluation_episodes(c.eval_seed, c.eval_episodes, c.selection_episodes)
        )
        for field in ("eval_first_s", "eval_s"):
            t = time.time()
            jax.block_until_ready(programs.evaluate(states, hp, gen_params, episodes))
            row[field] = round(time.time() - t, 2)
        row["eval_episodes"] = c.eval_episodes + c.selection_episodes
    return row


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="lift_mjx", choices=sorted(TASKS), help="task")
    p.add_argument("--algo", default="dlsrl", choices=config_lib.ALGOS, help="algorithm on the loop")
    p.add_argument("--generator", default="diffusion", choices=("diffusion", "flow"), help="base policy's kind")
    p.add_argument("--preset", default="auto", choices=("auto", "cpu", "gpu"), help="train.py preset")
    p.add_argument("--agents", default="1", help="comma list of vmapped agent counts to measure")
    p.add_argument("--intervals", type=int, default=2, help="timed intervals after the compiling one")
    p.add_argument("--num-envs", type=int, help="training envs per agent (the preset's by default)")
    p.add_argument("--utd", type=int, help="updates per chunk transition (the preset's by default)")
    p.add_argument("--batch-size", type=int, help="replay minibatch (the preset's by default)")
    p.add_argument("--hidden-width", type=int, help="MLP width (the preset's by default)")
    p.add_argument("--eval-every", type=int, help="env steps per timed interval")
    p.add_argument("--eval-episodes", type=int, help="reporting episodes per evaluation (the preset's by default)")
    p.add_argument("--sample-steps", type=int, default=0, help="denoising steps K (0: the policy's own)")
    p.add_argument("--random-policy", action="store_true", help="an untrained generator instead of the shipped one")
    p.add_argument("--skip-eval", action="store_true", help="time the training intervals only")
    p.add_argument(
        "--matmul-dtype",
        default="float32",
        help=f"compute precision of the matmuls, one of {list(config_lib.MATMUL_DTYPES)} "
        "or a comma list of them (every row measured per value) (default: %(default)s)",
    )
    p.add_argument("--json", default=None, help="also write the results here")
    args = p.parse_args()
    dtypes = [name.strip() for name in args.matmul_dtype.split(",")]
    if any(name not in config_lib.MATMUL_DTYPES for name in dtypes):
        p.error(
            f"--matmul-dtype={args.matmul_dtype!r}: allowed: {list(config_lib.MATMUL_DTYPES)} or a comma list of them"
        )

    import envs
    from dlsrl_jax import generator

    cfg = config_lib.resolve(
        args.env,
        args.preset,
        algo=args.algo,
        generator=args.generator,
        num_envs=args.num_envs,
        utd=args.utd,
        batch_size=args.batch_size,
        hidden_width=args.hidden_width,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        initial_rollout_iterations=0,
        sample_steps=args.sample_steps,
    )
    env = envs.make(cfg.env)
    if args.random_policy:
        policy = generator.init_policy(jax.random.PRNGKey(0), env.observation_size, env.action_size, cfg.generator)
    else:
        policy = generator.load(cfg.env, cfg.generator)
    if cfg.sample_steps:
        policy = policy.with_sample_steps(cfg.sample_steps)
    results = []
    for matmul_dtype in dtypes:
        for n_agents in [int(x) for x in args.agents.split(",")]:
            for utd in sorted({cfg.utd, 0}, reverse=True):
                c = dataclasses.replace(cfg, utd=utd, matmul_dtype=matmul_dtype)
                row = measure(c, env, policy, n_agents, args, not args.skip_eval and utd == cfg.utd)
                print(json.dumps(row), flush=True)
                results.append(row)
                if args.json:  # after every row, so a timed-out run keeps what it measured
                    with open(args.json, "w") as f:
                        json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
