"""The pretraining command's flags and main (python -m dlsrl_jax.pretrain; the package docstring says what it does)."""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax

from configs.pretrain import SMOKE_OVERRIDES, recipe_for
from configs.tasks import ENV_NAMES
from dlsrl_jax.generator.checkpoint import POLICIES_DIR
from dlsrl_jax.generator.policy import KINDS
from dlsrl_jax.pretrain.demos import DEFAULT_DATA_DIR, REPO_ROOT, default_data_path
from dlsrl_jax.pretrain.run import pretrain_one


def _in_range(cast, lo, hi):
    """An argparse type: `cast` the text and require lo <= value <= hi."""

    def parse(s: str):
        v = cast(s)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is outside the allowed range [{lo}, {hi}]")
        return v

    return parse


def _positive_int(lo: int, hi: int):
    return _in_range(int, lo, hi)


def _float_in(lo: float, hi: float):
    return _in_range(float, lo, hi)


def _add_task_flags(p: argparse.ArgumentParser) -> None:
    """Which policies are pretrained, from which data, into which folder."""
    p.add_argument(
        "--env",
        default="lift_mjx",
        choices=list(ENV_NAMES) + ["all"],
        help="task to pretrain on, or 'all' for the three tasks",
    )
    p.add_argument(
        "--generator", default="diffusion", choices=list(KINDS) + ["all"], help="generator kind, or 'all' for both"
    )
    p.add_argument(
        "--out",
        default=None,
        help="root directory of the checkpoints (<out>/<env>_<generator>/); "
        "default: the shipped dlsrl_jax/policies (runs/pretrain_smoke with "
        "--smoke, so a smoke run never overwrites shipped policies)",
    )
    p.add_argument(
        "--data-dir",
        default=str(DEFAULT_DATA_DIR),
        help="where demonstration .npz files are read from / collected into",
    )
    p.add_argument(
        "--smoke",
        action="store_true",
        help="tiny CPU budget (8 episodes, 200 steps, 8 eval episodes) to check the "
        "pipeline end to end; the policies are useless",
    )


def _add_recipe_flags(p: argparse.ArgumentParser) -> None:
    """Overrides of the per-task recipe (configs/tasks.py, recipe_for): data, optimiser and the probes' band."""
    p.add_argument(
        "--episodes", type=_positive_int(1, 100_000), help="number of demonstrations (default: per-task recipe)"
    )
    p.add_argument("--quality", choices=["clean", "mh"], help="demonstration quality")
    p.add_argument("--steps", type=_positive_int(1, 10_000_000), help="gradient steps")
    p.add_argument("--batch-size", type=_positive_int(1, 65_536), help="minibatch size")
    p.add_argument("--lr", type=_float_in(1e-7, 1.0), help="peak learning rate")
    p.add_argument("--warmup-steps", type=_positive_int(0, 1_000_000), help="lr warm-up steps")
    p.add_argument("--ema-decay", type=_float_in(0.0, 0.99999), help="EMA decay")
    p.add_argument("--num-train-steps", type=int, choices=[20, 100], help="DDPM steps T (diffusion)")
    p.add_argument(
        "--successful-only",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="train on successful demonstrations only",
    )
    p.add_argument(
        "--probe-every",
        type=_positive_int(0, 10_000_000),
        help="evaluate every N steps and stop once success is inside the target band "
        "(0: off; default: per-task recipe)",
    )
    p.add_argument(
        "--probe-first",
        type=_positive_int(0, 10_000_000),
        help="first probe step, doubled up to --probe-every (0: regular probes only)",
    )
    p.add_argument(
        "--target-success",
        type=_float_in(0.0, 1.0),
        nargs=2,
        metavar=("LO", "HI"),
        help="target band of the base policy's success rate (default: per-task recipe)",
    )


def _add_run_flags(p: argparse.ArgumentParser) -> None:
    """Evaluation, checkpoints, resuming and progress."""
    p.add_argument("--eval-episodes", type=_positive_int(1, 100_000), help="seeded evaluation episodes (default 200)")
    p.add_argument(
        "--eval-batch", type=_positive_int(1, 16_384), default=200, help="episodes evaluated in parallel (lower on CPU)"
    )
    p.add_argument("--seed", type=_positive_int(0, 2**31 - 1), help="training seed")
    p.add_argument(
        "--save-every",
        type=_positive_int(0, 10_000_000),
        default=5000,
        help="write an intermediate checkpoint every N steps (0: only at the end)",
    )
    p.add_argument(
        "--steps-per-call",
        type=_positive_int(1, 100_000),
        default=100,
        help="gradient steps fused into one jitted call",
    )
    p.add_argument(
        "--max-train-seconds",
        type=_float_in(0.0, 1e7),
        default=0.0,
        help="end training at the first probe after this wall time, keeping the probed "
        "policy nearest the band (0: no limit; for time-limited machines)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the complete training state saved every --save-every steps "
        "(in --resume-dir), with the same numbers as an uninterrupted run; the same "
        "recipe, data and --steps-per-call are required",
    )
    p.add_argument(
        "--resume-dir",
        default=None,
        help="where that state is kept (default: runs/pretrain_resume/<env>_<generator>; one (env, generator) only)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def parse_args(argv=None) -> argparse.Namespace:
    """The pretraining CLI's flags, with the errors argparse cannot see itself."""
    p = argparse.ArgumentParser(
        prog="python -m dlsrl_jax.pretrain", description="Behaviour-clone, evaluate and save the frozen base policies."
    )
    _add_task_flags(p)
    _add_recipe_flags(p)
    _add_run_flags(p)
    args = p.parse_args(argv)
    if args.resume_dir is not None and "all" in (args.env, args.generator):
        p.error("--resume-dir names one run's folder: give one --env and one --generator")
    return args


def main(argv=None) -> list[dict]:
    args = parse_args(argv)
    command = " ".join(["python -m dlsrl_jax.pretrain"] + list(sys.argv[1:] if argv is None else argv))
    envs_list = list(ENV_NAMES) if args.env == "all" else [args.env]
    kinds = list(KINDS) if args.generator == "all" else [args.generator]
    flag_to_field = {
        "episodes": "episodes",
        "quality": "quality",
        "steps": "steps",
        "batch_size": "batch_size",
        "lr": "lr",
        "warmup_steps": "warmup_steps",
        "ema_decay": "ema_decay",
        "num_train_steps": "num_train_steps",
        "successful_only": "successful_only",
        "eval_episodes": "eval_episodes",
        "probe_every": "probe_every",
        "probe_first": "probe_first",
        "target_success": "target_success",
        "seed": "seed",
    }
    overrides = dict(SMOKE_OVERRIDES) if args.smoke else {}
    overrides.update(
        {field: getattr(args, flag) for flag, field in flag_to_field.items() if getattr(args, flag) is not None}
    )
    if args.out is None:
        args.out = str(REPO_ROOT / "runs" / "pretrain_smoke") if args.smoke else str(POLICIES_DIR)
    print(f"JAX backend: {jax.default_backend()} ({jax.devices()[0].device_kind})", flush=True)
    results = []
    for env_name in envs_list:
        recipe = recipe_for(env_name, **overrides)
        data_path = default_data_path(env_name, recipe, pathlib.Path(args.data_dir))
        for kind in kinds:
            results.append(
                pretrain_one(
                    env_name,
                    kind,
                    recipe,
                    out_root=pathlib.Path(args.out),
                    data_path=data_path,
                    eval_batch=args.eval_batch,
                    save_every=args.save_every,
                    steps_per_call=args.steps_per_call,
                    progress=not args.no_progress,
                    command=command,
                    max_train_seconds=args.max_train_seconds,
                    resume_dir=args.resume_dir and pathlib.Path(args.resume_dir),
                    resume=args.resume,
                )
            )
    print("\nenv          generator   success  mean_len  loss_last")
    for m in results:
        print(
            f"{m['env']:<12} {m['generator']:<10} {m['eval']['success_rate']:>7.3f} "
            f"{m['eval']['mean_episode_length']:>9.1f} {m['train']['loss_last']:>10.4f}"
        )
    return results
