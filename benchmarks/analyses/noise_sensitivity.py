"""Success of a shipped base policy when its initial noise is scaled: z = s N(0, I).

--noise replaces N(0, I) by the noise a DSRL-style actor with noise bound m draws:
`tanh:M` is z = M tanh(eps / M), eps ~ N(0, I), the untrained actor head (the
ScaledTanhNormal of dlsrl_jax/algos/dlsrl/latents.py with a zero output); `uniform:M` is z ~ U[-M, M], the most entropy the
bound allows, where an entropy bonus drives an actor it outweighs.

A frozen policy that only succeeds near s = 1 leaves a noise-steering agent
(DSRL's z branch) little room before it leaves the region the policy was
trained on; docs/generator.md reports one row per shipped policy. Run by hand:

    python benchmarks/analyses/noise_sensitivity.py --env=lift_mjx --generator=diffusion
    python benchmarks/analyses/noise_sensitivity.py --env=lift_mjx --generator=flow --episodes=100
    python benchmarks/analyses/noise_sensitivity.py --env=can_mjx --generator=diffusion --scales=1 \
        --noise=tanh:2.5,tanh:1,uniform:1,uniform:2.5

Episodes are the policy's own evaluation episodes (its metadata's eval seed),
so the s = 1 column reproduces the shipped success rate.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))  # the repository root


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", required=True, help="task of the shipped policy, e.g. lift_mjx")
    p.add_argument("--generator", required=True, choices=("diffusion", "flow"), help="base policy's kind")
    p.add_argument("--scales", default="0,0.6,0.8,1.0,1.2", help="comma-separated noise scales s, each in [0, 10]")
    p.add_argument("--episodes", type=int, default=200, help="episodes per scale (1..5000)")
    p.add_argument("--seed", type=int, default=None, help="episode seed (default: the policy's eval seed)")
    p.add_argument(
        "--noise",
        default="normal",
        help="comma-separated noise distributions, each normal, tanh:M or uniform:M "
        "(M in (0, 10]); every scale is run with each",
    )
    p.add_argument("--json", default=None, help="also write the rows here")
    a = p.parse_args(argv)
    try:
        a.noise = [parse_noise(n) for n in a.noise.split(",") if n]
    except ValueError as e:
        p.error(f"--noise={a.noise!r}: {e}")
    try:
        a.scales = [float(s) for s in a.scales.split(",") if s]
    except ValueError:
        p.error(f"--scales={a.scales!r}: comma-separated numbers expected")
    if not a.scales or any(not 0.0 <= s <= 10.0 for s in a.scales):
        p.error("--scales: each scale must be in [0, 10]")
    if not 1 <= a.episodes <= 5000:
        p.error(f"--episodes={a.episodes}: must be in 1..5000")
    return a


def parse_noise(text: str) -> tuple[str, float | None]:
    """'normal' | 'tanh:M' | 'uniform:M' -> (kind, M); ValueError naming what is allowed."""
    kind, _, m = text.partition(":")
    if kind == "normal" and not m:
        return kind, None
    if kind in ("tanh", "uniform"):
        try:
            bound = float(m)
        except ValueError:
            bound = -1.0
        if 0.0 < bound <= 10.0:
            return kind, bound
    raise ValueError(f"{text!r}: each must be normal, tanh:M or uniform:M with M in (0, 10]")


def noise_sampler(kind: str, bound: float | None):
    """fn(key, shape) -> z for pretrain.make_evaluator (None: its N(0, I)).

    tanh:M draws through the actor's own squashed Gaussian with a zero head output, so it is the
    untrained actor's noise by construction, not a copy of its formula.
    """
    import jax
    import jax.numpy as jnp

    from dlsrl_jax.algos.dlsrl.latents import ScaledTanhNormal

    if kind == "tanh":

        def untrained_actor(key, shape):
            zero = jnp.zeros(shape)
            return ScaledTanhNormal.from_head(zero, zero, jnp.float32(bound), -5.0).sample(key).value

        return untrained_actor
    if kind == "uniform":
        return lambda key, shape: jax.random.uniform(key, shape, minval=-bound, maxval=bound)
    return None


def main(argv=None) -> list[dict]:
    a = parse_args(argv)
    from dlsrl_jax import generator
    from dlsrl_jax.pretrain import episode_evaluator

    policy = generator.load(a.env, a.generator)
    seed = a.seed if a.seed is not None else int(policy.metadata["eval"]["seed"])
    rows = []
    for kind, bound in a.noise:
        run = episode_evaluator(
            policy, a.env, a.episodes, batch_size=min(200, a.episodes), noise=noise_sampler(kind, bound)
        )
        name = kind if bound is None else f"{kind}:{bound:g}"
        for s in a.scales:
            r = run(policy.params, seed, s)
            rows.append(dict(env=a.env, generator=a.generator, noise=name, noise_scale=s, **r))
            print(
                f"{a.env} {a.generator} noise {name} s={s:<4} success {r['success_rate']:.3f} "
                f"mean length {r['mean_episode_length']:.1f} ({r['eval_seconds']} s)",
                flush=True,
            )
            if a.json:  # after every row: an interrupted run keeps what it measured
                pathlib.Path(a.json).write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
