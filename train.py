"""Online adaptation of a frozen generative base policy with DLSRL (or DSRL, ...).

    python train.py --env=lift_mjx
    python train.py --env=can_mjx --algo=dsrl --preset=gpu
    python train.py --env=can_mjx --sweep lambda_inj=0,0.03,0.06,0.09 --seeds=3
    python train.py --env=lift_mjx --algo=jsrl        # baselines: JSRL, DPPO
    python train.py --env=lift_mjx --algo=dppo

Every flag is validated (and the base policy loaded) before anything is
compiled; see docs/training.md for what a run writes and how it is built.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys

from configs import presets as presets_lib
from configs import tasks as tasks_lib
from configs import train as config_lib


def _preset_default(field: str) -> str:
    """'default from --preset (gpu: ..., cpu: ...)'; a preset without the field keeps TrainConfig's."""
    base = getattr(config_lib.TrainConfig(), field)
    vals = []
    for name, preset in presets_lib.PRESETS.items():
        v = preset.get(field, base)
        vals.append(f"{name}: {'per task' if v == 'task' else v}")
    return "default from --preset (" + ", ".join(vals) + ")"


def _algo_default(field: str) -> str:
    """'default: V' with the algorithm presets' values, e.g. 'default: 10; jsrl cpu: 5'."""
    text = f"default: {getattr(config_lib.TrainConfig(), field)}"
    for algo, by_preset in presets_lib.ALGO_PRESETS.items():
        for preset, values in by_preset.items():
            if field in values:
                text += f"; {algo} {preset}: {values[field]}"
    return text


def build_parser() -> argparse.ArgumentParser:
    d = config_lib.TrainConfig()
    hp = config_lib.FLOAT_HPARAMS
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Per-task defaults (discount, UTD, initial random iterations, steps at gpu scale): "
               + "; ".join(f"{k}: gamma={t.discount}, utd={t.utd}, init={t.initial_random_iterations}, "
                           f"steps={t.steps}" for k, t in tasks_lib.TASKS.items())
               + ". --algo=jsrl and --algo=dppo replace some preset values: " + "; ".join(
                   f"{algo} {preset}: " + ", ".join(f"{k}={v}" for k, v in values.items())
                   for algo, by_preset in presets_lib.ALGO_PRESETS.items()
                   for preset, values in by_preset.items()))
    a = p.add_argument
    a("--env", default="lift_mjx", help=f"task, one of {sorted(tasks_lib.TASKS)} (default: %(default)s)")
    a("--algo", default="dlsrl", help=f"one of {list(config_lib.ALGOS)}: dlsrl (z and u), dsrl (DSRL-NA, "
      "z only), dlsrl_rep (u only, z ~ N(0,I)), dsrl_sac (SAC on z), base (evaluate the frozen "
      "policy), jsrl (the frozen policy guides the first h steps, SAC in the action space the rest), "
      "dppo (PPO on a copy of the diffusion policy's denoiser) (default: %(default)s)")
    a("--generator", default="diffusion", help=f"base policy kind, one of {list(config_lib.GENERATORS)} "
      "(default: %(default)s)")
    a("--preset", default="auto", help="scale preset: cpu, gpu or auto (gpu on an accelerator, "
      "else cpu) (default: %(default)s)")
    a("--seed", type=int, default=d.seed, help="first seed, >= 0 (default: %(default)s)")
    a("--seeds", type=int, default=d.seeds, help="number of seeds (consecutive from --seed), each "
      "a vmapped agent of the same program, in [1, 4096] (default: %(default)s)")
    a("--steps", type=int, help="env (control) steps per agent, initial random rollouts included; "
      "rounded up to whole evaluation intervals; " + _preset_default("steps"))
    a("--num-envs", type=int, help="training envs per agent; " + _preset_default("num_envs"))
    a("--utd", type=int, help="gradient updates per vectorised chunk step (>= 0); "
      + _preset_default("utd"))
    a("--batch-size", type=int, help="minibatch size; " + _preset_default("batch_size"))
    a("--buffer-size", type=int, help="replay capacity in chunk transitions; "
      + _preset_default("buffer_size"))
    a("--initial-random-iterations", type=int, help="vectorised chunk steps with z ~ N(0,I) and no "
      "injection before updates start; " + _preset_default("initial_random_iterations"))
    a("--hidden-width", type=int, help="width of actor and critic MLPs; " + _preset_default("hidden_width"))
    a("--hidden-layers", type=int, help="hidden layers of actor and critic MLPs; "
      + _preset_default("hidden_layers"))
    a("--actor-delay-updates", type=int, default=None, help="critic-only updates (after the initial "
      "random rollouts) before the actor, mapper and alpha start to move; >= 0; "
      + _preset_default("actor_delay_updates"))
    for name in ("lambda_inj", "init_alpha", "target_entropy", "noise_magnitude", "discount",
                 "actor_lr", "critic_lr", "alpha_lr", "tau", "reward_shift", "target_kl", "distill_actor_fraction",
                 "inj_ramp_updates"):
        (lo, hi), text = hp[name]
        if name == "discount":
            default = "default: per task"
        elif any(name in p for p in presets_lib.PRESETS.values()):
            default = _preset_default(name).replace("default from --preset", "default: from --preset")
        else:
            default = f"default: {getattr(d, name)}"
        a("--" + name.replace("_", "-"), type=float, help=f"{text}; in [{lo}, {hi}] ({default})")
    a("--sample-steps", type=int, default=d.sample_steps, help="generator sampling steps K (DDIM / "
      "Euler); 0 keeps the base policy's own (default: %(default)s)")
    a("--policy-path", default=None, help="load the base policy from this checkpoint directory "
      "instead of the shipped dlsrl_jax/policies/<env>_<generator>")
    a("--latent-regulariser", choices=config_lib.LATENT_REGULARISERS, default=None,
      help="what alpha weighs on the noise branch: 'entropy' (the paper's -alpha log pi, towards "
      "--target-entropy) or 'prior_kl' (alpha KL(pi^z || N(0, I)), towards --target-kl: keeps z "
      "where the base policy's noise lies); " + _preset_default("latent_regulariser"))
    a("--td-regulariser", choices=config_lib.TD_REGULARISERS, default=None,
      help="'soft': the TD target subtracts alpha times that term at the next observation (SAC's "
      "soft value, DSRL); 'none': it regularises the actor only and the critic learns the task's "
      "return; " + _preset_default("td_regulariser"))
    a("--matmul-dtype", choices=config_lib.MATMUL_DTYPES, default=None,
      help="compute precision of the matmuls of the generator's Transformer and the agents' MLPs: "
      "'float32', or 'bfloat16' (bf16 operands, float32 results; params, layer norms, softmax and "
      "outputs stay float32; DPPO's value MLP stays float32); " + _preset_default("matmul_dtype"))
    _add_adapter_flags(p, d)
    _add_published_flags(p)
    _add_evaluation_flags(p, d)
    _add_baseline_flags(p)
    a("--sweep", action="append", default=[], metavar="NAME=V1,V2,...",
      help="vmap a grid over float hyperparameters (repeatable): one of "
           f"{sorted(hp)}; e.g. --sweep lambda_inj=0,0.03,0.06,0.09")
    a("--out", default=None, help="run folder (default: runs/<env>-<algo>-<generator>-seed<seed>, "
      "with -2, -3, ... appended when it exists)")
    a("--resume", action="store_true", help="continue the run in --out (or the newest default "
      "folder) from its latest checkpoint")
    a("--no-checkpoints", action="store_true", help="write no orbax checkpoints")
    a("--no-progress", action="store_true", help="no progress bar and no phase lines")
    a("--compile-cache", default="auto", metavar="DIR", help="folder of XLA's persistent compilation "
      "cache, so that a second run of the same shapes skips compiling: 'auto' keeps one already set "
      "(JAX_COMPILATION_CACHE_DIR) or uses ~/.cache/dlsrl_jax/xla; 'none' sets no folder "
      "(default: %(default)s)")
    g = p.add_argument_group("devices and hosts (dlsrl_jax/distributed.py)")
    g.add_argument("--devices", type=int, default=0, help="devices to spread the run over, in "
                   "[1, number of devices]; 0 = all (a sweep uses the largest count that divides its "
                   "agents) (default: %(default)s)")
    g.add_argument("--shard", default="agents", help="what is split over the devices: 'agents' "
                   "(the vmapped agents of a sweep) or 'envs' (one large run: training envs and replay "
                   "split, networks replicated, gradients averaged) (default: %(default)s)")
    g.add_argument("--coordinator", default=None, help="multi-host: host:port of process 0 "
                   "(or env DLSRL_COORDINATOR_ADDRESS); omit on one host")
    g.add_argument("--num-processes", type=int, default=None, help="multi-host: number of "
                   "processes, >= 1 (or env DLSRL_NUM_PROCESSES)")
    g.add_argument("--process-id", type=int, default=None, help="multi-host: this process's "
                   "index in [0, num_processes) (or env DLSRL_PROCESS_ID)")
    return p


def _add_adapter_flags(p: argparse.ArgumentParser, d: config_lib.TrainConfig) -> None:
    """The representation latent u, the mapper A_omega and where delta is injected."""
    g = p.add_argument_group("adapter (u -> f = A_omega(u) -> delta = lambda_inj f, Eqs. 5 and 8)")
    g.add_argument("--u-dim", type=int, default=d.u_dim, help="dimension d_u of the representation "
                   "latent, in [1, 4096] (default: %(default)s)")
    g.add_argument("--mapper-width", type=int, help="hidden width of the adapter feature mapper "
                   "A_omega, in [1, 32768]; " + _preset_default("mapper_width"))
    g.add_argument("--mapper-bound", choices=config_lib.MAPPER_BOUNDS, default=None,
                   help="'none': f = A_omega(u) as in the paper; 'tanh': f = tanh(A_omega(u)) in "
                   "[-1, 1], so |delta| <= lambda_inj; " + _preset_default("mapper_bound"))
    g.add_argument("--per-token-features", action="store_true", help="one adapter feature row per "
                   "action token, f of shape N_a x d_h as the paper writes it; without the flag one "
                   "row of d_h is shared by the N_a tokens (DLSRL's public config)")
    g.add_argument("--inject-blocks", default=d.inject_blocks, help="Transformer blocks after which "
                   "delta is added: 'all' or indices like '0,2' (default: %(default)s)")


def _task_default(field: str) -> str:
    """'default: per task (lift_mjx: V, ...)' for a published-adapter field a task sets, else TrainConfig's."""
    if field in config_lib.TASK_ADAPTER_FIELDS:
        text = ", ".join(f"{k}: {t.adapter[field]}" for k, t in tasks_lib.TASKS.items())
        scaled = " at the published initial rollouts, scaled by the run's" if field in (
            "adapter_warmup", "adapter_ramp") else ""
        return f"default: per task ({text}){scaled}"
    if any(field in p for p in presets_lib.PRESETS.values()):
        return _preset_default(field)
    return f"default: {getattr(config_lib.TrainConfig(), field)}"


def _add_published_flags(p: argparse.ArgumentParser) -> None:
    """The settings that follow DSRL-NA's and DLSRL's code (configs/train.py PUBLISHED_SETTINGS)."""
    g = p.add_argument_group("the authors' code (DSRL-NA, DLSRL's published adapter), each with the earlier "
                             "behaviour as an option; docs/training.md has the table")
    for name, (kind, allowed, text) in config_lib.PUBLISHED_SETTINGS.items():
        what = f"one of {list(allowed)}" if kind is str else f"in [{allowed[0]}, {allowed[1]}]"
        g.add_argument("--" + name.replace("_", "-"), type=kind, default=None,
                       help=f"{text}; {what} ({_task_default(name)})")


def _add_evaluation_flags(p: argparse.ArgumentParser, d: config_lib.TrainConfig) -> None:
    """When and on which episodes a run is evaluated (dlsrl_jax/episodes.py, docs/RESULTS.md)."""
    g = p.add_argument_group("evaluation (reporting and selection episodes of --eval-seed)")
    g.add_argument("--eval-every", type=int, help="env steps between evaluations, in [1, 1e10] "
                   "(rounded up to whole iterations); " + _preset_default("eval_every"))
    g.add_argument("--eval-episodes", type=int, help="reporting episodes per evaluation (the "
                   "reported success_rate), in [1, 100000]; " + _preset_default("eval_episodes"))
    g.add_argument("--selection-episodes", type=int, help="selection episodes per evaluation, "
                   "which alone choose checkpoints/best, in [0, 100000] (0: no best checkpoint); "
                   + _preset_default("selection_episodes"))
    g.add_argument("--eval-seed", type=int, default=d.eval_seed, help="seed of the evaluation "
                   "episodes, in [0, 2^31 - 1]; the same for every algorithm and training seed, so "
                   "methods meet the same initial states (default: %(default)s)")
    g.add_argument("--eval-mode", default=None, help="agent latents at evaluation: 'sample' "
                   "(drawn from pi_theta, as the base policy draws z ~ N(0,I)) or 'mean' (the "
                   "squashed means); jsrl: the agent's sampled or mean action; dppo: the training sampler or "
                   "DPPO's evaluation sampler (default: sample; jsrl and dppo: mean, as their papers evaluate)")


def _add_baseline_flags(p: argparse.ArgumentParser) -> None:
    """The settings of JSRL's curriculum and DPPO's update (configs/train.py ALGO_SETTINGS)."""
    g = p.add_argument_group("baselines (--algo=jsrl, --algo=dppo; ignored by the other algorithms)")
    for name, (kind, (lo, hi), text) in config_lib.ALGO_SETTINGS.items():
        g.add_argument("--" + name.replace("_", "-"), type=kind, default=None,
                       help=f"{text}; in [{lo}, {hi}] ({_algo_default(name)})")


def cluster_from_args(args: argparse.Namespace):
    """Flags override the DLSRL_* environment variables."""
    from dlsrl_jax import distributed

    env = distributed.ClusterConfig.from_env()
    cluster = distributed.ClusterConfig(
        coordinator_address=args.coordinator or env.coordinator_address,
        num_processes=args.num_processes if args.num_processes is not None else env.num_processes,
        process_id=args.process_id if args.process_id is not None else env.process_id)
    cluster.validate()
    return cluster


def config_from_args(args: argparse.Namespace) -> config_lib.TrainConfig:
    overrides = dict(
        algo=args.algo, generator=args.generator, seed=args.seed, seeds=args.seeds, steps=args.steps,
        num_envs=args.num_envs, utd=args.utd, batch_size=args.batch_size, buffer_size=args.buffer_size,
        initial_random_iterations=args.initial_random_iterations, hidden_width=args.hidden_width,
        hidden_layers=args.hidden_layers, mapper_width=args.mapper_width, u_dim=args.u_dim, inject_blocks=args.inject_blocks,
        sample_steps=args.sample_steps, policy_path=args.policy_path, eval_every=args.eval_every,
        eval_episodes=args.eval_episodes, eval_mode=args.eval_mode, latent_regulariser=args.latent_regulariser,
        td_regulariser=args.td_regulariser,
        actor_delay_updates=args.actor_delay_updates, resume=args.resume, checkpoints=not args.no_checkpoints,
        selection_episodes=args.selection_episodes, eval_seed=args.eval_seed, mapper_bound=args.mapper_bound,
        mapper_shared_tokens=False if args.per_token_features else None, matmul_dtype=args.matmul_dtype,
        sweep=config_lib.parse_sweep(args.sweep))
    for name in (*config_lib.FLOAT_HPARAMS, *config_lib.ALGO_SETTINGS, *config_lib.PUBLISHED_SETTINGS):
        overrides[name] = getattr(args, name, None)
    return config_lib.resolve(args.env, args.preset, **overrides)


def default_out(cfg: config_lib.TrainConfig) -> pathlib.Path:
    base = f"runs/{cfg.env}-{cfg.algo}-{cfg.generator}-seed{cfg.seed}"
    if cfg.sweep or cfg.seeds > 1:
        base += "-sweep"
    candidates = [pathlib.Path(base)] + [pathlib.Path(f"{base}-{i}") for i in range(2, 1000)]
    existing = [c for c in candidates if c.exists()]
    if cfg.resume:
        if not existing:
            raise ValueError(f"--resume: no run folder {base} to resume; pass --out")
        return existing[-1]
    return next(c for c in candidates if not c.exists())


def load_base_policy(cfg: config_lib.TrainConfig):
    """The frozen generator of `cfg` (dlsrl_jax.sweep.load_base_policy; tests replace this name)."""
    from dlsrl_jax import sweep

    return sweep.load_base_policy(cfg)


def best_row(rows: list[dict]) -> dict | None:
    """The evaluation `checkpoints/best` holds: the first with the highest selection success (sweep._save_if_best)."""
    best = None
    for row in rows[1:]:
        score = row.get("selection_success_rate")
        if score is not None and (best is None or score > best["selection_success_rate"]):
            best = row
    return best


def closing_line(cfg: config_lib.TrainConfig, agent, rows: list[dict], wall_time: float) -> str:
    """One agent's result: the base policy, the final policy and checkpoints/best, each on the reporting episodes."""
    base, final = rows[0]["success_rate"], rows[-1]["success_rate"]
    text = (f"{agent.name}: base {100 * base:.0f}% -> final {100 * final:.0f}% on {cfg.eval_episodes} reporting "
            f"episodes (eval seed {cfg.eval_seed}), {rows[-1]['env_steps']} env steps")
    best = best_row(rows)
    if best is not None:
        text += (f"; checkpoints/best (chosen on {cfg.selection_episodes} selection episodes: "
                 f"{100 * best['selection_success_rate']:.0f}% at {best['env_steps']} env steps) "
                 f"{100 * best['success_rate']:.0f}% on the reporting ones")
    return text + f", {wall_time:.0f} s -> {agent.directory}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
        out = pathlib.Path(args.out) if args.out else default_out(cfg)
        cfg = dataclasses.replace(cfg, out=str(out))
        cluster = cluster_from_args(args)
        if args.devices < 0:
            raise ValueError(f"--devices={args.devices}: must be >= 0 (0 = all devices)")
        from dlsrl_jax import distributed
        if args.shard not in distributed.LAYOUTS:
            raise ValueError(f"--shard={args.shard!r}: choose one of {distributed.LAYOUTS}")
    except ValueError as err:
        parser.error(str(err))
    distributed.initialize(cluster)

    from dlsrl_jax import compile_cache, generator

    say = (lambda text: None) if args.no_progress else (lambda text: print(text, file=sys.stderr, flush=True))
    try:
        cache = compile_cache.use_compile_cache(args.compile_cache)
        say(f"{cfg.algo} on {cfg.env}, {cfg.steps:,} env steps, {cfg.seeds} seed(s); run folder {out}; "
            f"compile cache {cache or 'off'}")
        say(f"loading the frozen {cfg.generator} base policy and building the {cfg.env} model ...")
        policy = load_base_policy(cfg)
        config_lib.parse_inject_blocks(cfg.inject_blocks, policy.num_blocks)
    except (generator.CheckpointError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    import envs

    try:
        env = envs.make(cfg.env)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    from dlsrl_jax import sweep

    try:
        num_agents = len(sweep.enumerate_agents(cfg, pathlib.Path(out)))
        placement = distributed.plan_placement(num_agents, cfg.num_envs, devices=args.devices or None,
                                               layout=args.shard)
        result = sweep.run_training(cfg, env, policy, out, progress=not args.no_progress,
                                    placement=placement)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (FileExistsError, sweep.ResumeMismatchError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for a in result.agents:
        print(closing_line(cfg, a, result.rows[a.name], result.wall_time))
    print(f"throughput: {result.env_steps_per_second:.0f} env steps/s (all agents, incl. evaluation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
