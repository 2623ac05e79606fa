"""Where the time of one DLSRL update goes (run by hand, not a test).

Times, on random replay rows and a shipped (or untrained) generator, each as its
own jitted program, median of `--repeats` calls after compilation:

  update       algos/dlsrl/update.py update_step end to end (TD + distillation + actor + alpha)
  decode       the joint generator decode of one update (a' and a^: 2 x batch)
  td_step      Q_act's TD loss, gradient and Adam step (target given)
  distill      Q_lat's distillation loss, gradient and Adam step (a^ given)
  actor        the actor + mapper loss, gradient and Adam step
  critic_fwd   one forward pass of Q_act's ensemble

The parts do not add up exactly to `update` (XLA fuses across them inside one
program); they say which part bounds it.

    python benchmarks/update_breakdown.py --preset=cpu --batch-size=32
    python benchmarks/update_breakdown.py --preset=gpu --env=can_mjx --json=out.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, ".")

from configs import train as config_lib  # noqa: E402


def median_seconds(fn, args, repeats: int) -> float:
    """Median wall time of fn(*args) after compilation and 2 warm-up calls."""
    for _ in range(3):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def random_batch(spec, key, batch_size: int) -> dict:
    k = jax.random.split(key, 3)
    return dict(
        obs=jax.random.normal(k[0], (batch_size, spec.obs_dim)),
        actions=jnp.clip(jax.random.normal(k[1], (batch_size,) + spec.z_shape), -1, 1),
        reward=-jnp.ones((batch_size,)),
        next_obs=jax.random.normal(k[2], (batch_size, spec.obs_dim)),
        discount_steps=jnp.full((batch_size,), float(spec.horizon)),
        terminal=jnp.zeros((batch_size,)),
    )


def part_programs(spec, policy, hp, params, opt, gen_params, batch, key):
    """name -> (jitted fn, args) of each timed part."""
    from dlsrl_jax.algos import common
    from dlsrl_jax.algos.dlsrl import injection as injection_lib
    from dlsrl_jax.algos.dlsrl import latents as latents_lib
    from dlsrl_jax.algos.dlsrl import networks as networks_lib
    from dlsrl_jax.algos.dlsrl import update as update_lib

    lat_next = latents_lib.actor_latents(spec, params.actor, hp, batch["next_obs"], key)
    scale = hp.lambda_inj  # the configured injection scale (the parts are timed, not scheduled)
    lat_hat, f_hat = update_lib.distillation_latents(spec, params, hp, scale, batch["obs"], key)
    a_hat = injection_lib.generate_actions(spec, policy, gen_params, params.mapper, scale, batch["obs"], lat_hat, None)
    target = jnp.zeros((batch["obs"].shape[0],))

    def update(params, opt, batch, key):
        return update_lib.update_step(spec, policy, None, params, opt, hp, scale, gen_params, batch, key)[2]

    def decode(params, batch):
        return injection_lib.joint_decode(
            spec, policy, gen_params, params.mapper, scale, batch["next_obs"], lat_next, batch["obs"], lat_hat, None
        )

    def td_step(params, opt, batch):
        loss, g = jax.value_and_grad(lambda p: update_lib.critic_loss(spec, p, batch, target))(params.q_act)
        return common.adam_step(params.q_act, g, opt.q_act, hp.critic_lr), loss

    def distill(params, opt, batch):
        (loss, _), g = jax.value_and_grad(
            lambda p: update_lib.distillation_loss_from(spec, p, params.q_act, batch["obs"], lat_hat, f_hat, a_hat),
            has_aux=True,
        )(params.q_lat)
        return common.adam_step(params.q_lat, g, opt.q_lat, hp.critic_lr), loss

    def actor(params, opt, batch, key):
        (loss, _), g = jax.value_and_grad(
            lambda am: update_lib.actor_loss(spec, am, params.q_lat, params.log_alpha, hp, scale, batch["obs"], key),
            has_aux=True,
        )((params.actor, params.mapper))
        return common.adam_step((params.actor, params.mapper), g, opt.actor, hp.actor_lr), loss

    def critic_fwd(params, batch):
        return networks_lib.q_act_values(spec, params.q_act, batch["obs"], batch["actions"])

    return {
        "update": (jax.jit(update), (params, opt, batch, key)),
        "decode": (jax.jit(decode), (params, batch)),
        "td_step": (jax.jit(td_step), (params, opt, batch)),
        "distill": (jax.jit(distill), (params, opt, batch)),
        "actor": (jax.jit(actor), (params, opt, batch, key)),
        "critic_fwd": (jax.jit(critic_fwd), (params, batch)),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="can_mjx", help="task whose shipped policy is decoded")
    p.add_argument("--algo", default="dlsrl", choices=("dlsrl", "dsrl", "dlsrl_rep"), help="agent measured")
    p.add_argument("--preset", default="auto", help="cpu, gpu or auto")
    p.add_argument("--batch-size", type=int, help="replay minibatch (preset's by default)")
    p.add_argument("--hidden-width", type=int, help="MLP width (preset's by default)")
    p.add_argument("--random-policy", action="store_true", help="untrained paper-size generator")
    p.add_argument("--repeats", type=int, default=20, help="timed calls per part (median)")
    p.add_argument("--json", default=None, help="also write the results here")
    args = p.parse_args()

    from dlsrl_jax import generator
    from dlsrl_jax.algos import hparams as hparams_lib
    from dlsrl_jax.algos.dlsrl import networks as networks_lib

    cfg = config_lib.resolve(
        args.env, args.preset, algo=args.algo, batch_size=args.batch_size, hidden_width=args.hidden_width
    )
    obs_dim = {"lift_mjx": 19}.get(cfg.env, 23)
    policy = (
        generator.init_policy(jax.random.PRNGKey(0), obs_dim, 7, cfg.generator)
        if args.random_policy
        else generator.load(cfg.env, cfg.generator)
    )
    spec = networks_lib.spec_from_config(cfg, policy)
    hp = hparams_lib.hparams_from_dict(cfg.float_hparams())
    key = jax.random.PRNGKey(1)
    params, opt = networks_lib.init_agent(spec, key, hp)
    batch = random_batch(spec, key, cfg.batch_size)
    rows = {}
    for name, (fn, fargs) in part_programs(spec, policy, hp, params, opt, policy.params, batch, key).items():
        rows[name] = round(1e3 * median_seconds(fn, fargs, args.repeats), 3)
    out = dict(
        device=str(jax.devices()[0]),
        jax=jax.__version__,
        env=cfg.env,
        algo=cfg.algo,
        preset=cfg.preset,
        batch_size=cfg.batch_size,
        hidden_width=cfg.hidden_width,
        hidden_layers=cfg.hidden_layers,
        sample_steps=policy.num_sample_steps,
        ms=rows,
    )
    print(json.dumps(out), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
