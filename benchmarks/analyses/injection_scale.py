"""How large lambda_inj * f is beside the hidden states it is added to, and what it does to actions.

DLSRL adds delta = lambda_inj * f to the action-token hidden states of every
selected block at every denoising step (Eq. 8). Whether a given lambda_inj is a
nudge or a push depends on the frozen network's hidden-state scale, which is
its own for pi0, for DLSRL's public Can Transformer and for the shipped
policies here. For a shipped policy on reset observations of its task this
measures, open loop (no episode is run):

- per block, the RMS over d_h of the action tokens' hidden states with no
  injection, over the sampler's denoising steps (x_t drawn from the forward
  process of the policy's own chunk, as the sampler meets them);
- per lambda_inj, the RMS change of the env action chunk when f sits at the
  tanh bound's corners (random signs, a saturated mapper) or f ~ U[-1, 1],
  one f per observation shared by the action tokens (the public config's
  shared row), beside the base policy's own spread between two noise draws.

Run by hand (CPU, about a minute):

    python benchmarks/analyses/injection_scale.py --env=lift_mjx --generator=diffusion
    python benchmarks/analyses/injection_scale.py --env=can_mjx --generator=diffusion --json=out.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root

DEFAULT_LAMBDAS = "0.005,0.01,0.03,0.06,0.09"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", required=True, help="task of the shipped policy, e.g. lift_mjx")
    p.add_argument("--generator", default="diffusion", choices=("diffusion", "flow"), help="base policy's kind")
    p.add_argument(
        "--lambdas",
        default=DEFAULT_LAMBDAS,
        help=f"comma-separated lambda_inj values, each in (0, 10] (default {DEFAULT_LAMBDAS})",
    )
    p.add_argument("--observations", type=int, default=256, help="reset observations (1..4096)")
    p.add_argument("--seed", type=int, default=0, help="seed of the resets and draws (>= 0)")
    p.add_argument("--json", default=None, help="also write the result here")
    a = p.parse_args(argv)
    try:
        a.lambdas = [float(x) for x in a.lambdas.split(",") if x]
    except ValueError:
        p.error(f"--lambdas={a.lambdas!r}: comma-separated numbers expected")
    if not a.lambdas or any(not 0.0 < x <= 10.0 for x in a.lambdas):
        p.error("--lambdas: each lambda_inj must be in (0, 10]")
    if not 1 <= a.observations <= 4096:
        p.error(f"--observations={a.observations}: must be in 1..4096")
    if a.seed < 0:
        p.error(f"--seed={a.seed}: must be >= 0")
    return a


def noisy_inputs(policy, chunk, key):
    """[(x_t, time)] at each of the sampler's steps: the forward process of `chunk` (B, H, d_a),
    normalised, with each generator's own time convention."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from dlsrl_jax.generator import diffusion, flow

    cfg = policy.config
    eps = jax.random.normal(key, chunk.shape)
    batch = chunk.shape[0]
    if cfg.kind == "diffusion":
        abar = diffusion.cosine_alphas_cumprod(cfg.num_train_steps)
        steps = diffusion.ddim_timesteps(cfg.num_train_steps, cfg.num_sample_steps)
        return [(np.sqrt(abar[t]) * chunk + np.sqrt(1.0 - abar[t]) * eps, jnp.full((batch,), float(t))) for t in steps]
    times = np.arange(cfg.num_sample_steps) / cfg.num_sample_steps
    return [((1.0 - t) * eps + t * chunk, jnp.full((batch,), t * flow.FLOW_TIME_SCALE)) for t in times]


def hidden_state_rms(policy, obs, z, key) -> list[float]:
    """Per block: RMS over d_h of the action tokens' hidden states, mean over tokens, obs, steps."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from dlsrl_jax.generator import normalizer, transformer

    params, cfg = policy.params, policy.config.net
    obs_n = normalizer.normalize_obs(params["normalizer"], obs)

    @jax.jit  # one compile for every step: x_t and time keep their shapes
    def block_rms(x_t, time):
        _, blocks = transformer.transformer_hidden_states(params["net"], cfg, obs_n, x_t, time, return_all=True)
        action = blocks[:, :, transformer.NUM_CONTEXT_TOKENS :]  # (L, B, N_a, d_h)
        return jnp.sqrt(jnp.mean(jnp.square(action), axis=-1)).mean(axis=(1, 2))

    chunk = jax.jit(policy.sample_normalized)(params, obs, z)
    per_step = [block_rms(x_t, time) for x_t, time in noisy_inputs(policy, chunk, key)]
    return np.asarray(jnp.stack(per_step).mean(axis=0)).tolist()


def rms(x) -> float:
    """Root mean square of an array, as a float."""
    import jax.numpy as jnp

    return float(jnp.sqrt(jnp.mean(jnp.square(x))))


def main(argv=None) -> dict:
    a = parse_args(argv)
    import jax
    import jax.numpy as jnp

    import envs
    from dlsrl_jax import generator

    policy = generator.load(a.env, a.generator)
    env = envs.make(a.env)
    k_reset, k_z, k_z2, k_x, k_sign, k_unif = jax.random.split(jax.random.PRNGKey(a.seed), 6)
    n, shape = a.observations, (a.observations, policy.horizon, policy.action_dim)
    obs = jax.jit(jax.vmap(env.reset))(jax.random.split(k_reset, n)).obs
    z, z2 = jax.random.normal(k_z, shape), jax.random.normal(k_z2, shape)
    token_shape = (n, 1, policy.width)
    corners = jnp.sign(jax.random.normal(k_sign, token_shape))  # |f_i| = 1: a saturated tanh
    uniform = jax.random.uniform(k_unif, token_shape, minval=-1.0, maxval=1.0)
    broadcast = lambda f: jnp.broadcast_to(f, (n, policy.num_action_tokens, policy.width))
    sample = jax.jit(lambda noise, delta: policy.sample(policy.params, obs, noise, delta))
    base = sample(z, None)
    hidden = hidden_state_rms(policy, obs, z, k_x)
    result = dict(
        env=a.env,
        generator=a.generator,
        observations=n,
        hidden_state_rms_per_block=hidden,
        base_spread=rms(sample(z2, None) - base),
        rows=[],
    )
    print(
        f"{a.env} {a.generator}: action-token hidden-state RMS per block "
        f"{' / '.join(f'{r:.2f}' for r in hidden)}; base policy's spread between two noise draws "
        f"{result['base_spread']:.4f} (RMS action change)"
    )
    for lam in a.lambdas:
        row = dict(
            lambda_inj=lam,
            delta_rms_over_hidden_rms=lam / min(hidden),
            action_change_corners=rms(sample(z, broadcast(lam * corners)) - base),
            action_change_uniform=rms(sample(z, broadcast(lam * uniform)) - base),
        )
        result["rows"].append(row)
        print(
            f"lambda_inj {lam:<6g} |delta| / |h| <= {row['delta_rms_over_hidden_rms']:.3f}  action change: "
            f"f at the corners {row['action_change_corners']:.4f}, f ~ U[-1, 1] "
            f"{row['action_change_uniform']:.4f}",
            flush=True,
        )
        if a.json:  # after every row: an interrupted run keeps what it measured
            pathlib.Path(a.json).write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
