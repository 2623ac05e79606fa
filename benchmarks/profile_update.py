"""Where one training iteration's time goes, at a preset's scale (run by hand or by a GPU call; not a test).

Each part is its own jitted program, timed as the median of `--repeats` calls after compilation,
on random replay rows and the shipped generator:

  iteration     one iteration's learning: UTD updates (TD, actor, alpha, targets), then the
                distillation steps (DSRL's schedule), i.e. what `algos.dlsrl.update.replay_updates` runs
  update        one update_step without distillation (TD + actor + alpha + Polyak)
  distill       one distillation step (its decode, Q_act, Q_lat's loss, gradient and Adam step)
  distillation  an iteration's --distill-steps distillation steps one after another (DSRL's schedule,
                distill_decode=per_step, the default)
  distillation_batched  the same steps with their draws, decodes and Q_act targets in one batch
                (distill_decode=batched)
  decode        one generator decode of a minibatch (K DDIM steps of the Transformer)
  critic        Q_act's TD loss, gradient and Adam step (target given)
  latent_critic Q_lat's distillation loss, gradient and Adam step (decoded actions given)
  actor         the actor + mapper loss, gradient and Adam step
  collection    one iteration's acting and env steps: the actor, the decode and H MJX steps of
                every training env

It also counts the kernels XLA emits for `iteration`, `update` and the distillation parts (fusions, custom calls such
as cuBLAS matmuls, copies: on a GPU each is about one launch) and, with --trace DIR, writes a
jax.profiler trace of 3 `iteration` calls; `--read-trace DIR` prints the device ops of such a trace
by time (from its trace.json.gz: kernels per iteration, busy and idle time, the top ops).

    python benchmarks/profile_update.py --preset=gpu --env=can_mjx --json=profile.json --trace=/tmp/trace
    python benchmarks/profile_update.py --preset=cpu --env=lift_mjx
    python benchmarks/profile_update.py --read-trace=/tmp/trace --calls=3 --steps-per-call=20
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, ".")

from configs import train as config_lib  # noqa: E402


def median_ms(fn, args, repeats: int) -> float:
    from update_breakdown import median_seconds  # benchmarks/ is the script's folder

    return round(1e3 * median_seconds(fn, args, repeats), 3)


def kernel_counts(jitted, args) -> dict:
    """Kernels in the optimised HLO: fusions, custom calls (cuBLAS / cuDNN), copies, loops."""
    text = jitted.lower(*args).compile().as_text()
    ops = re.findall(r"=\s*\S+\s+(fusion|custom-call|copy|while|all-reduce|convolution|dot)\(", text)
    counts = {k: ops.count(k) for k in ("fusion", "custom-call", "copy", "while", "dot")}
    counts["total"] = sum(counts.values())
    return counts


def trace_table(trace_dir: str, calls: int, steps_per_call: int, top: int = 15) -> str:
    """The device ops of a jax.profiler trace by total time (the device's rows of its trace.json.gz)."""
    import collections
    import gzip
    import pathlib

    path = next(pathlib.Path(trace_dir).rglob("*.trace.json.gz"))
    events = json.load(gzip.open(path))["traceEvents"]
    devices = {
        e["pid"]
        for e in events
        if e.get("ph") == "M" and e.get("name") == "process_name" and "/device:" in e["args"]["name"]
    }
    ops = sorted((e for e in events if e.get("ph") == "X" and e.get("pid") in devices), key=lambda e: e["ts"])
    busy, span = sum(e["dur"] for e in ops), ops[-1]["ts"] + ops[-1]["dur"] - ops[0]["ts"]
    lines = [
        f"device kernels: {len(ops)} ({len(ops) / calls:.0f} per call, {len(ops) / (calls * steps_per_call):.0f} "
        f"per gradient step)",
        f"device busy {busy / calls / 1e3:.1f} ms per call; span {span / calls / 1e3:.1f} ms; idle between kernels "
        f"{100 * (span - busy) / span:.1f} %; mean kernel {busy / len(ops):.2f} us",
        "",
        "ms/call  kernels/call  share  op",
    ]
    time_of, count = collections.Counter(), collections.Counter()
    for e in ops:
        name = re.sub(r"[._]\d+$", "", e["name"])
        time_of[name] += e["dur"]
        count[name] += 1
    for name, t in time_of.most_common(top):
        lines.append(f"{t / calls / 1e3:8.3f}  {count[name] / calls:8.0f}  {100 * t / busy:5.1f}%  {name[:100]}")
    return "\n".join(lines)


def setup(cfg, policy):
    """The DLSRL family's algorithm, one agent's fresh state with a filled replay, and its hparams."""
    import envs
    from dlsrl_jax import loop as loop_lib
    from dlsrl_jax.algos import hparams as hparams_lib

    env = envs.make(cfg.env)
    programs = loop_lib.build_programs(cfg, env, policy)
    hp = hparams_lib.stack_hparams([cfg.float_hparams()])
    states = programs.init(loop_lib.agent_keys([0]), hp)
    state = loop_lib.slice_agent(states, 0)
    buf = state.buffer
    key = jax.random.PRNGKey(7)
    data = {
        k: jax.random.normal(jax.random.fold_in(key, i), v.shape).clip(-1, 1)
        for i, (k, v) in enumerate(buf.data.items())
    }
    data["terminal"] = jnp.zeros_like(data["terminal"])
    data["discount_steps"] = jnp.full_like(data["discount_steps"], float(policy.horizon))
    state = state.replace(buffer=buf.replace(data=data, size=jnp.asarray(buf.capacity, jnp.int32)))
    return env, programs, loop_lib.slice_agent(hp, 0), state


def part_programs(cfg, policy, env, programs, hp, state):
    from dlsrl_jax import replay as replay_lib
    from dlsrl_jax.algos import common
    from dlsrl_jax.algos.dlsrl import injection as injection_lib
    from dlsrl_jax.algos.dlsrl import latents as latents_lib
    from dlsrl_jax.algos.dlsrl import networks as networks_lib
    from dlsrl_jax.algos.dlsrl import update as update_lib

    algo = programs.algorithm
    spec = networks_lib.spec_from_config(cfg, policy)
    gen = policy.params
    key = jax.random.PRNGKey(3)
    batch = replay_lib.sample_rows(state.buffer, key, cfg.batch_size)
    params, opt = state.params, state.opt
    lat = latents_lib.actor_latents(spec, params.actor, hp, batch["obs"], key)
    scale = hp.lambda_inj  # the configured injection scale (the parts are timed, not scheduled)
    lat_hat, adapter_in = update_lib.distillation_latents(spec, params, hp, scale, batch["obs"], key)
    a_hat = injection_lib.generate_actions(spec, policy, gen, params.mapper, scale, batch["obs"], lat_hat, None)
    target = jnp.zeros((cfg.batch_size,))
    inject = injection_lib.inject_mask_from(cfg, policy)

    def iteration(state):
        return algo.update(state, hp, gen, key)[0].params

    def update(params, opt):
        return update_lib.update_step(spec, policy, inject, params, opt, hp, scale, gen, batch, key, distill=False)[0]

    def distill(params, opt):
        return update_lib.distill_step(spec, policy, inject, params, opt, hp, scale, gen, batch["obs"], key)[0]

    def distillation(batched):  # an iteration's distill_steps steps (DSRL's schedule), one by one or batched
        steps_spec = dataclasses.replace(spec, distill_steps_after=cfg.distill_steps, distill_batched=batched)
        return lambda params, opt: update_lib.distillation_steps(
            steps_spec, policy, inject, state.buffer, params, opt, hp, scale, gen, key
        )[0]

    def decode(params):
        return injection_lib.generate_actions(spec, policy, gen, params.mapper, scale, batch["obs"], lat, inject)

    def critic(params, opt):
        loss, g = jax.value_and_grad(lambda p: update_lib.critic_loss(spec, p, batch, target))(params.q_act)
        return common.adam_step(params.q_act, g, opt.q_act, hp.critic_lr)

    def latent_critic(params, opt):
        (loss, _), g = jax.value_and_grad(
            lambda p: update_lib.distillation_loss_from(
                spec, p, params.q_act, batch["obs"], lat_hat, adapter_in, a_hat
            ),
            has_aux=True,
        )(params.q_lat)
        return common.adam_step(params.q_lat, g, opt.q_lat, hp.critic_lr)

    def actor(params, opt):
        (loss, _), g = jax.value_and_grad(
            lambda am: update_lib.actor_loss(spec, am, params.q_lat, params.log_alpha, hp, scale, batch["obs"], key),
            has_aux=True,
        )((params.actor, params.mapper))
        return common.adam_step((params.actor, params.mapper), g, opt.actor, hp.actor_lr)

    from dlsrl_jax import loop as loop_lib

    def collection(state):
        actions, _ = algo.act(state, hp, gen, state.env_state.obs, tuple(jax.random.split(key)), jnp.asarray(False))
        return loop_lib.execute_chunk(env, state.env_state, actions, 1.0 - state.env_state.done, -1.0)[1]

    return {
        "iteration": (jax.jit(iteration), (state,)),
        "update": (jax.jit(update), (params, opt)),
        "distill": (jax.jit(distill), (params, opt)),
        "distillation": (jax.jit(distillation(False)), (params, opt)),
        "distillation_batched": (jax.jit(distillation(True)), (params, opt)),
        "decode": (jax.jit(decode), (params,)),
        "critic": (jax.jit(critic), (params, opt)),
        "latent_critic": (jax.jit(latent_critic), (params, opt)),
        "actor": (jax.jit(actor), (params, opt)),
        "collection": (jax.jit(collection), (state,)),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="can_mjx", help="task (its shipped diffusion policy is decoded)")
    p.add_argument("--algo", default="dlsrl", choices=("dlsrl", "dsrl", "dlsrl_rep"), help="agent profiled")
    p.add_argument("--preset", default="auto", help="cpu, gpu or auto")
    p.add_argument("--matmul-dtype", default=None, help="float32 or bfloat16 (the preset's by default)")
    p.add_argument("--buffer-size", type=int, default=20_000, help="replay rows (random) to sample from")
    p.add_argument("--repeats", type=int, default=10, help="timed calls per part (median)")
    p.add_argument("--json", default=None, help="also write the results here")
    p.add_argument("--trace", default=None, help="write a jax.profiler trace of 3 iteration calls here")
    p.add_argument("--read-trace", default=None, help="print the device ops of a trace written by --trace, and stop")
    p.add_argument("--calls", type=int, default=3, help="--read-trace: calls in the trace")
    p.add_argument(
        "--steps-per-call",
        type=int,
        default=20,
        help="--read-trace: gradient steps per call (updates + distillation steps of one iteration)",
    )
    args = p.parse_args()
    if args.read_trace:
        print(trace_table(args.read_trace, args.calls, args.steps_per_call))
        return 0

    from dlsrl_jax import driver

    cfg = config_lib.resolve(
        args.env,
        args.preset,
        algo=args.algo,
        buffer_size=args.buffer_size,
        matmul_dtype=args.matmul_dtype,
        checkpoints=False,
    )
    policy = driver.load_base_policy(cfg)
    env, programs, hp, state = setup(cfg, policy)
    parts = part_programs(cfg, policy, env, programs, hp, state)
    ms = {name: median_ms(fn, fargs, args.repeats) for name, (fn, fargs) in parts.items()}
    kernels = {
        name: kernel_counts(*parts[name])
        for name in ("iteration", "update", "distill", "distillation", "distillation_batched")
    }
    per_iteration = cfg.utd + cfg.distill_steps
    out = dict(
        device=str(jax.devices()[0]),
        jax=jax.__version__,
        env=cfg.env,
        algo=cfg.algo,
        preset=cfg.preset,
        batch_size=cfg.batch_size,
        hidden_width=cfg.hidden_width,
        hidden_layers=cfg.hidden_layers,
        num_envs=cfg.num_envs,
        utd=cfg.utd,
        distill_steps=cfg.distill_steps,
        matmul_dtype=cfg.matmul_dtype,
        sample_steps=policy.num_sample_steps,
        ms=ms,
        kernels=kernels,
        iteration_ms_per_gradient_step=round(ms["iteration"] / per_iteration, 3),
        env_steps_per_s_bound=round(cfg.num_envs * policy.horizon / (1e-3 * (ms["iteration"] + ms["collection"]))),
    )
    if args.trace:
        fn, fargs = parts["iteration"]
        with jax.profiler.trace(args.trace):
            for _ in range(3):
                jax.block_until_ready(fn(*fargs))
    print(json.dumps(out), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
