"""FrozenPolicy: the base policy G_phi(o, z, delta) of Eqs. 1 and 6 behind one sampling API.

A FrozenPolicy is an immutable description (static config + metadata) plus a
`params` pytree. Its `sample(params, obs, z, delta, inject_mask)` is pure: the
params are an argument (so the agent's optimiser never holds them) and are
wrapped in `jax.lax.stop_gradient` inside, so phi stays frozen even when the
caller differentiates through the sampler with respect to delta or z.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp

from configs.train import GENERATORS
from dlsrl_jax.generator import diffusion, flow, normalizer
from dlsrl_jax.generator.transformer import (
    NUM_CONTEXT_TOKENS,
    Params,
    TransformerConfig,
    init_transformer,
    transformer_hidden_states,
)

KINDS = GENERATORS  # the generator kinds, declared with the run's settings (configs/train.py)
DEFAULT_NUM_SAMPLE_STEPS = {"diffusion": 8, "flow": 10}
ALLOWED_NUM_TRAIN_STEPS = (20, 100)


@dataclasses.dataclass(frozen=True)
class GeneratorConfig:
    """Everything static about a base policy (hashable)."""

    kind: str
    net: TransformerConfig
    num_sample_steps: int  # K: DDIM steps (diffusion) or Euler steps (flow)
    num_train_steps: int = 20  # DDPM steps T (diffusion only; ignored by flow)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind={self.kind!r} is not one of {KINDS}.")
        if self.kind == "diffusion":
            if self.num_train_steps not in ALLOWED_NUM_TRAIN_STEPS:
                raise ValueError(f"num_train_steps={self.num_train_steps}; allowed: {ALLOWED_NUM_TRAIN_STEPS}.")
            if not 1 <= self.num_sample_steps <= self.num_train_steps:
                raise ValueError(
                    f"num_sample_steps={self.num_sample_steps} must be in "
                    f"[1, num_train_steps={self.num_train_steps}] for DDIM."
                )
        elif not 1 <= self.num_sample_steps <= 1000:
            raise ValueError(f"num_sample_steps={self.num_sample_steps} must be in [1, 1000].")

    def to_dict(self) -> dict[str, Any]:
        """What a checkpoint records: the architecture, without the compute precision.

        matmul_dtype is a run's choice (TrainConfig.matmul_dtype), not a property of
        the trained weights, so it is left out and a loaded policy computes in float32.
        """
        net = {k: v for k, v in dataclasses.asdict(self.net).items() if k != "matmul_dtype"}
        return {
            "kind": self.kind,
            "net": net,
            "num_sample_steps": self.num_sample_steps,
            "num_train_steps": self.num_train_steps,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GeneratorConfig:
        return cls(
            kind=d["kind"],
            net=TransformerConfig(**d["net"]),
            num_sample_steps=int(d["num_sample_steps"]),
            num_train_steps=int(d["num_train_steps"]),
        )


@dataclasses.dataclass(frozen=True, eq=False)
class FrozenPolicy:
    """A frozen generative base policy (diffusion or flow matching).

    Attributes: `params` {"net": transformer params, "normalizer": stats},
    `config` (GeneratorConfig), `metadata` (provenance, eval results).
    Compared and hashed by identity so it can be a jit static argument.
    """

    params: Params
    config: GeneratorConfig
    metadata: dict = dataclasses.field(default_factory=dict)

    # Shapes the users rely on (INTERFACES.md).
    @property
    def kind(self) -> str:
        return self.config.kind

    @property
    def horizon(self) -> int:
        return self.config.net.horizon

    @property
    def action_dim(self) -> int:
        return self.config.net.action_dim

    @property
    def num_action_tokens(self) -> int:
        return self.config.net.num_action_tokens

    @property
    def width(self) -> int:
        return self.config.net.width

    @property
    def num_blocks(self) -> int:
        return self.config.net.num_blocks

    @property
    def obs_dim(self) -> int:
        return self.config.net.obs_dim

    @property
    def num_sample_steps(self) -> int:
        return self.config.num_sample_steps

    def with_sample_steps(self, num_sample_steps: int) -> FrozenPolicy:
        """The same policy sampled with another K (DDIM or Euler steps)."""
        config = dataclasses.replace(self.config, num_sample_steps=int(num_sample_steps))
        return dataclasses.replace(self, config=config)

    @property
    def matmul_dtype(self) -> str:
        return self.config.net.matmul_dtype

    def with_matmul_dtype(self, matmul_dtype: str) -> FrozenPolicy:
        """The same policy (same params) whose Transformer matmuls compute at `matmul_dtype`.

        "float32" (default) or "bfloat16" (dlsrl_jax/precision.py); ValueError otherwise.
        """
        net = dataclasses.replace(self.config.net, matmul_dtype=matmul_dtype)
        return dataclasses.replace(self, config=dataclasses.replace(self.config, net=net))

    def sample_normalized(
        self,
        params: Params,
        obs: jax.Array,
        z: jax.Array,
        delta: jax.Array | None = None,
        inject_mask: jax.Array | None = None,
        *,
        inject: bool = True,
    ) -> jax.Array:
        """Generated chunk (B, H, d_a) in the normalised action space [-1, 1]."""
        params = jax.lax.stop_gradient(params)  # phi is frozen (never trained online)
        batch = obs.shape[0]
        chex.assert_shape(obs, (batch, self.obs_dim))
        chex.assert_shape(z, (batch, self.horizon, self.action_dim))
        if delta is not None:
            chex.assert_shape(delta, (batch, self.num_action_tokens, self.width))
        obs_n = normalizer.normalize_obs(params["normalizer"], obs.astype(jnp.float32))
        cfg = self.config
        if cfg.kind == "diffusion":
            return diffusion.ddim_sample(
                params["net"],
                cfg.net,
                cfg.num_train_steps,
                cfg.num_sample_steps,
                obs_n,
                z,
                delta,
                inject_mask,
                inject=inject,
            )
        return flow.flow_sample(
            params["net"], cfg.net, cfg.num_sample_steps, obs_n, z, delta, inject_mask, inject=inject
        )

    def sample(
        self,
        params: Params,
        obs: jax.Array,
        z: jax.Array,
        delta: jax.Array | None = None,
        inject_mask: jax.Array | None = None,
    ) -> jax.Array:
        """a = G_phi(o, z, delta) (Eq. 6): env actions (B, H, d_a) in [-1, 1].

        obs: raw env observations (B, obs_dim); z: initial noise (B, H, d_a);
        delta: (B, N_a, d_h) action-token modulation or None (no injection,
        bit-identical to delta = 0); inject_mask: (num_blocks,) bool/float or
        None (all blocks).
        """
        x0 = self.sample_normalized(params, obs, z, delta, inject_mask)
        stats = jax.lax.stop_gradient(params["normalizer"])
        actions = jnp.clip(normalizer.unnormalize_actions(stats, x0), -1.0, 1.0)
        chex.assert_shape(actions, (obs.shape[0], self.horizon, self.action_dim))
        return actions

    def action_token_rms(self, params: Params, obs: jax.Array, z: jax.Array) -> jax.Array:
        """(num_blocks,) RMS of the action-token hidden states after each block, no injection.

        At the sampler's first step (x = z at the first DDIM timestep, or flow time 0): the
        scale that an injected delta is added to (Eq. 8), in the generator's own units.
        """
        params = jax.lax.stop_gradient(params)
        obs_n = normalizer.normalize_obs(params["normalizer"], obs.astype(jnp.float32))
        cfg = self.config
        if cfg.kind == "diffusion":
            t0 = float(diffusion.ddim_timesteps(cfg.num_train_steps, cfg.num_sample_steps)[0])
        else:
            t0 = 0.0
        _, per_block = transformer_hidden_states(
            params["net"],
            cfg.net,
            obs_n,
            z.astype(jnp.float32),
            jnp.full((obs.shape[0],), t0),
            return_all=True,
            inject=False,
        )
        action = per_block[:, :, NUM_CONTEXT_TOKENS:, :]
        return jnp.sqrt(jnp.mean(jnp.square(action), axis=(1, 2, 3)))

    def loss(
        self, net_params: Params, obs_normalized: jax.Array, actions_normalized: jax.Array, key: chex.PRNGKey
    ) -> jax.Array:
        """Behaviour-cloning loss of the generator (pretraining only; NOT stop-gradiented)."""
        cfg = self.config
        if cfg.kind == "diffusion":
            return diffusion.diffusion_loss(
                net_params, cfg.net, cfg.num_train_steps, obs_normalized, actions_normalized, key
            )
        return flow.flow_loss(net_params, cfg.net, obs_normalized, actions_normalized, key)


def make_config(
    obs_dim: int,
    action_dim: int = 7,
    kind: str = "diffusion",
    *,
    horizon: int = 4,
    width: int = 128,
    num_blocks: int = 4,
    num_heads: int = 4,
    mlp_ratio: int = 4,
    time_embed_dim: int = 64,
    num_sample_steps: int | None = None,
    num_train_steps: int = 20,
    matmul_dtype: str = "float32",
) -> GeneratorConfig:
    """GeneratorConfig with the paper's defaults (4 blocks, width 128, 4 heads, H = 4)."""
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r} is not one of {KINDS}.")
    net = TransformerConfig(
        obs_dim=obs_dim,
        action_dim=action_dim,
        horizon=horizon,
        width=width,
        num_blocks=num_blocks,
        num_heads=num_heads,
        mlp_ratio=mlp_ratio,
        time_embed_dim=time_embed_dim,
        matmul_dtype=matmul_dtype,
    )
    if num_sample_steps is None:
        num_sample_steps = DEFAULT_NUM_SAMPLE_STEPS[kind]
    return GeneratorConfig(kind=kind, net=net, num_sample_steps=num_sample_steps, num_train_steps=num_train_steps)


def init_policy(
    key: chex.PRNGKey,
    obs_dim: int,
    action_dim: int = 7,
    kind: str = "diffusion",
    normalizer_stats: dict | None = None,
    **arch,
) -> FrozenPolicy:
    """An untrained FrozenPolicy (random net, identity normaliser unless given).

    `arch` keywords: horizon, width, num_blocks, num_heads, mlp_ratio,
    time_embed_dim, num_sample_steps, num_train_steps, matmul_dtype.
    """
    config = make_config(obs_dim, action_dim, kind, **arch)
    if normalizer_stats is None:
        normalizer_stats = normalizer.identity_normalizer(obs_dim, action_dim)
    stats = {k: jnp.asarray(v, jnp.float32) for k, v in normalizer_stats.items()}
    chex.assert_shape([stats["obs_mean"], stats["obs_std"]], (obs_dim,))
    chex.assert_shape([stats["action_center"], stats["action_half_range"]], (action_dim,))
    params = {"net": init_transformer(key, config.net), "normalizer": stats}
    return FrozenPolicy(params=params, config=config)
