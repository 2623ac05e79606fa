"""Action chunks per second of the frozen generator, with and without injection.

    python benchmarks/generator_throughput.py                 # batch 256, paper architecture
    python benchmarks/generator_throughput.py --batch=1024 --repeats=50
    python benchmarks/generator_throughput.py --matmul-dtype=float32,bfloat16   # before/after

Rows: DDIM (K = 8) and flow Euler (K = 10) on the paper's architecture (4
blocks, width 128, 4 heads, H = 4, obs_dim 23), each timed
  - plain:     the injection add compiled out (`inject=False`; the true
               no-injection baseline, used only here),
  - delta=None the public API without injection (the same program as delta=0),
  - injected:  a random delta (B, N_a, d_h) at every block and step.
The overhead column is (injected - plain) / plain decode time. Timing:
compile + 3 warm-up calls, then the median of `--repeats` calls, each ended
with block_until_ready. Untrained weights (the speed does not depend on them).
`--matmul-dtype` (one value or a comma list) repeats every row per compute
precision of the Transformer's matmuls (dlsrl_jax/precision.py).
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp

from dlsrl_jax.generator import init_policy
from dlsrl_jax.precision import MATMUL_DTYPES, check_matmul_dtype


def time_fn(fn, args, repeats: int) -> float:
    """Median seconds per call."""
    jax.block_until_ready(fn(*args))
    for _ in range(3):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def parse_dtypes(text: str) -> list[str]:
    """'float32,bfloat16' -> ['float32', 'bfloat16']; ValueError naming the allowed values."""
    return [check_matmul_dtype(name.strip()) for name in text.split(",")]


def time_samplers(args, matmul_dtype: str) -> list[tuple]:
    """(name, matmul_dtype, plain s, delta=None s, injected s) per sampler at `matmul_dtype`."""
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    rows = []
    for kind, steps in (("diffusion", 8), ("flow", 10)):
        policy = init_policy(keys[0], args.obs_dim, kind=kind, num_sample_steps=steps, matmul_dtype=matmul_dtype)
        obs = jax.random.normal(keys[1], (args.batch, policy.obs_dim))
        z = jax.random.normal(keys[2], (args.batch, policy.horizon, policy.action_dim))
        delta = 0.03 * jax.random.normal(keys[3], (args.batch, policy.num_action_tokens, policy.width))
        plain = jax.jit(lambda p, o, zz, policy=policy: policy.sample_normalized(p, o, zz, inject=False))
        api = jax.jit(lambda p, o, zz, policy=policy: policy.sample(p, o, zz))
        injected = jax.jit(lambda p, o, zz, d, policy=policy: policy.sample(p, o, zz, d))
        t_plain = time_fn(plain, (policy.params, obs, z), args.repeats)
        t_api = time_fn(api, (policy.params, obs, z), args.repeats)
        t_inj = time_fn(injected, (policy.params, obs, z, delta), args.repeats)
        name = f"{'DDIM' if kind == 'diffusion' else 'flow Euler'} K={steps}"
        rows.append((name, matmul_dtype, t_plain, t_api, t_inj))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=256, help="chunks per call (>= 1)")
    parser.add_argument("--repeats", type=int, default=20, help="timed calls per row (>= 1)")
    parser.add_argument("--obs-dim", type=int, default=23, help="observation size (>= 1)")
    parser.add_argument(
        "--train-steps", type=int, default=0, help="also time pretraining: gradient steps per jitted call (0: skip)"
    )
    parser.add_argument(
        "--matmul-dtype",
        default="float32",
        help=f"compute precision of the matmuls, one of {list(MATMUL_DTYPES)} or a "
        "comma list of them (each row timed per value) (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    if args.batch < 1 or args.repeats < 1 or args.obs_dim < 1 or args.train_steps < 0:
        parser.error("--batch, --repeats and --obs-dim must be >= 1, --train-steps >= 0")
    try:
        args.matmul_dtypes = parse_dtypes(args.matmul_dtype)
    except ValueError as err:
        parser.error(f"--matmul-dtype: {err}")

    device = jax.devices()[0]
    print(f"backend {jax.default_backend()} ({device.device_kind}), jax {jax.__version__}, batch {args.batch}")
    rows = [row for dt in args.matmul_dtypes for row in time_samplers(args, dt)]

    print(
        f"\n{'sampler':<16}{'matmul':>10}{'plain chunks/s':>16}{'delta=None':>14}{'injected':>14}"
        f"{'ms/call inj':>13}{'overhead':>10}"
    )
    for name, dt, t_plain, t_api, t_inj in rows:
        b = args.batch
        print(
            f"{name:<16}{dt:>10}{b / t_plain:>16,.0f}{b / t_api:>14,.0f}{b / t_inj:>14,.0f}"
            f"{1e3 * t_inj:>13.2f}{100 * (t_inj - t_plain) / t_plain:>9.1f}%"
        )
    if args.train_steps:
        time_pretraining(args)


def time_pretraining(args):
    """Pretraining gradient steps per second (AdamW + EMA) at --batch, both generators, per dtype."""
    from configs.pretrain import recipe_for
    from dlsrl_jax.pretrain import make_train_fns

    print(f"\n{'pretraining':<16}{'matmul':>10}{'steps/s':>10}{'ms/step':>10}   (batch {args.batch})")
    n = 4096
    obs = jax.random.normal(jax.random.PRNGKey(1), (n, args.obs_dim))
    chunks = jnp.tanh(jax.random.normal(jax.random.PRNGKey(2), (n, 4, 7)))
    for kind in ("diffusion", "flow"):
        for dt in args.matmul_dtypes:
            policy = init_policy(jax.random.PRNGKey(0), args.obs_dim, kind=kind, matmul_dtype=dt)
            recipe = recipe_for("lift_mjx", batch_size=args.batch, steps=10 * args.train_steps)
            init_state, train_many = make_train_fns(policy, recipe, args.train_steps)
            state = init_state(jax.random.PRNGKey(3))
            seconds = time_fn(lambda s, step=train_many: step(s, obs, chunks)[1], (state,), max(1, args.repeats // 4))
            print(f"{kind:<16}{dt:>10}{args.train_steps / seconds:>10,.1f}{1e3 * seconds / args.train_steps:>10.2f}")


if __name__ == "__main__":
    main()
