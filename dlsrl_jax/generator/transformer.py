"""The frozen base policy's denoiser network G_phi: a scanned Transformer.

Tokens (in this order along the sequence axis):
  0       the observation condition token e_t (normalised obs -> width),
  1       the time token (diffusion step k or flow time t: sinusoidal
          embedding -> 2-layer MLP),
  2..     N_a = H action tokens (the noisy action chunk x_k, one token per
          action, d_a -> width), each with a learned position embedding.

The two context tokens attend only to each other; action tokens attend to
every token (a block-causal "prefix" mask, as pi0 uses between its prefix
and its action suffix). This is what makes Eq. 8's injection touch the
action tokens only: context hidden states never see the action tokens, so
no delta can reach them, not even through attention.

The blocks are pre-LayerNorm Transformer blocks whose parameters are stacked
on a leading axis of size `num_blocks`; the forward pass is one
`jax.lax.scan` over that axis. The scan carries the hidden states and, after
each block l, applies Eq. 8 of the paper:

    H~^(l) = H^(l) + mask_l * delta     (action positions only)

with delta (B, N_a, d_h) the same at every selected block. The plain
network (no injection) is the same computation with delta = 0, so the two
agree bit for bit by construction.

`TransformerConfig.matmul_dtype` ("float32" default, or "bfloat16") is the
compute precision of the blocks' four Dense layers (qkv, attn_out, mlp_up,
mlp_down; about 99% of the FLOPs; dlsrl_jax/precision.py): with bf16 their
operands are cast to bf16 and their results are float32, while parameters,
biases, layer norms, softmax, the residual stream and the output stay float32.
The input embeddings, the two attention einsums (over 6 tokens) and the
output head always compute in float32: together under 2% of the FLOPs, but in
bf16 the embeddings alone (which round the noisy chunk x_t and the observation,
passed straight into the predicted epsilon) gave most of the error, and the
einsums a quarter of the rest (docs/generator.md, "Matmul precision"). It is
static configuration, not architecture: checkpoints do not record it
(GeneratorConfig.to_dict), and FrozenPolicy.with_matmul_dtype sets it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax import precision

Params = dict[str, Any]

# Number of context (non-action) tokens: observation condition + time.
NUM_CONTEXT_TOKENS = 2


@dataclasses.dataclass(frozen=True)
class TransformerConfig:
    """Static architecture of the denoiser (hashable, so it can be a jit static arg).

    matmul_dtype is not architecture but the matmuls' compute precision (module
    docstring); it is here because every forward function already takes the config.
    """

    obs_dim: int
    action_dim: int = 7
    horizon: int = 4  # H = N_a: one action token per action of the chunk
    width: int = 128  # d_h
    num_blocks: int = 4
    num_heads: int = 4
    mlp_ratio: int = 4
    time_embed_dim: int = 64  # sinusoidal features before the time MLP
    matmul_dtype: str = "float32"  # "float32" or "bfloat16" (configs.train.MATMUL_DTYPES)

    def __post_init__(self):
        precision.check_matmul_dtype(self.matmul_dtype)
        checks = {
            "obs_dim": self.obs_dim >= 1,
            "action_dim": self.action_dim >= 1,
            "horizon": self.horizon >= 1,
            "width": self.width >= 1,
            "num_blocks": self.num_blocks >= 1,
            "num_heads": self.num_heads >= 1 and self.width % self.num_heads == 0,
            "mlp_ratio": self.mlp_ratio >= 1,
            "time_embed_dim": self.time_embed_dim >= 2 and self.time_embed_dim % 2 == 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(
                    f"TransformerConfig.{name}={getattr(self, name)!r} is invalid "
                    "(all sizes must be positive, width divisible by num_heads, "
                    "time_embed_dim even)."
                )

    @property
    def num_action_tokens(self) -> int:
        return self.horizon

    @property
    def num_tokens(self) -> int:
        return NUM_CONTEXT_TOKENS + self.horizon


# ----------------------------------------------------------------------------
# Initialisation
# ----------------------------------------------------------------------------


def _dense_init(key, fan_in: int, fan_out: int, scale: float = 1.0) -> Params:
    """A dense layer with truncated-normal (std 0.02 * scale) kernel and zero bias."""
    kernel = 0.02 * scale * jax.random.truncated_normal(key, -2.0, 2.0, (fan_in, fan_out))
    return {"kernel": kernel.astype(jnp.float32), "bias": jnp.zeros((fan_out,), jnp.float32)}


def _layer_norm_init(width: int) -> Params:
    return {"scale": jnp.ones((width,), jnp.float32), "bias": jnp.zeros((width,), jnp.float32)}


def _block_init(key, cfg: TransformerConfig) -> Params:
    """One pre-LN block: LN -> multi-head self-attention -> LN -> MLP."""
    k_qkv, k_out, k_up, k_down = jax.random.split(key, 4)
    d, hidden = cfg.width, cfg.width * cfg.mlp_ratio
    # Output projections scaled down by depth (GPT-2 style) for a stable residual stream.
    depth_scale = 1.0 / math.sqrt(2.0 * cfg.num_blocks)
    return {
        "ln_attn": _layer_norm_init(d),
        "qkv": _dense_init(k_qkv, d, 3 * d),
        "attn_out": _dense_init(k_out, d, d, depth_scale),
        "ln_mlp": _layer_norm_init(d),
        "mlp_up": _dense_init(k_up, d, hidden),
        "mlp_down": _dense_init(k_down, hidden, d, depth_scale),
    }


def init_transformer(key: chex.PRNGKey, cfg: TransformerConfig) -> Params:
    """Random parameters of the denoiser; block params stacked on axis 0."""
    keys = jax.random.split(key, 6)
    block_keys = jax.random.split(keys[0], cfg.num_blocks)
    blocks = jax.vmap(lambda k: _block_init(k, cfg))(block_keys)
    d = cfg.width
    return {
        "obs_embed": _dense_init(keys[1], cfg.obs_dim, d, scale=10.0),
        "time_mlp_in": _dense_init(keys[2], cfg.time_embed_dim, d, scale=10.0),
        "time_mlp_out": _dense_init(keys[3], d, d, scale=10.0),
        "action_embed": _dense_init(keys[4], cfg.action_dim, d, scale=10.0),
        "position": 0.02 * jax.random.normal(keys[5], (cfg.num_tokens, d), jnp.float32),
        "blocks": blocks,
        "ln_out": _layer_norm_init(d),
        # Zero-initialised output head: an untrained net predicts 0.
        "head": {
            "kernel": jnp.zeros((d, cfg.action_dim), jnp.float32),
            "bias": jnp.zeros((cfg.action_dim,), jnp.float32),
        },
    }


# ----------------------------------------------------------------------------
# Layers
# ----------------------------------------------------------------------------


def _dense(p: Params, x: jax.Array, matmul_dtype: str) -> jax.Array:
    """x W + b, the matmul at `matmul_dtype` (float32 result), the bias added in float32."""
    return precision.matmul(x, p["kernel"], matmul_dtype) + p["bias"]


def _layer_norm(p: Params, x: jax.Array, eps: float = 1e-5) -> jax.Array:
    mean = jnp.mean(x, axis=-1, keepdims=True)
    var = jnp.mean(jnp.square(x - mean), axis=-1, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + eps) * p["scale"] + p["bias"]


def sinusoidal_embedding(time: jax.Array, dim: int, max_period: float = 10_000.0) -> jax.Array:
    """Transformer-style sinusoidal features of a scalar time per batch row: (B,) -> (B, dim)."""
    half = dim // 2
    freqs = jnp.exp(-math.log(max_period) * jnp.arange(half, dtype=jnp.float32) / half)
    angles = time.astype(jnp.float32)[:, None] * freqs[None, :]
    return jnp.concatenate([jnp.sin(angles), jnp.cos(angles)], axis=-1)


def attention_mask(cfg: TransformerConfig) -> jax.Array:
    """(T, T) bool, True where query i may attend key j.

    Context tokens see context tokens only; action tokens see everything.
    """
    is_action = jnp.arange(cfg.num_tokens) >= NUM_CONTEXT_TOKENS
    return is_action[:, None] | ~is_action[None, :]


def _self_attention(p: Params, x: jax.Array, mask: jax.Array, num_heads: int, matmul_dtype: str) -> jax.Array:
    """Masked multi-head self-attention: projections at `matmul_dtype`; scores, softmax and
    the weighted sum in float32 (T = 6 tokens: a negligible share of the FLOPs)."""
    b, t, d = x.shape
    head_dim = d // num_heads
    qkv = _dense(p["qkv"], x, matmul_dtype).reshape(b, t, 3, num_heads, head_dim)
    q, k, v = qkv[:, :, 0], qkv[:, :, 1], qkv[:, :, 2]  # (B, T, heads, hd)
    logits = jnp.einsum("bqhd,bkhd->bhqk", q, k) / math.sqrt(head_dim)
    logits = jnp.where(mask[None, None], logits, jnp.finfo(logits.dtype).min)
    weights = jax.nn.softmax(logits, axis=-1)
    out = jnp.einsum("bhqk,bkhd->bqhd", weights, v).reshape(b, t, d)
    return _dense(p["attn_out"], out, matmul_dtype)


def _block(p: Params, x: jax.Array, mask: jax.Array, num_heads: int, matmul_dtype: str) -> jax.Array:
    """T^(l) of Eq. 7: a frozen pre-LN Transformer block (residual stream in float32)."""
    x = x + _self_attention(p, _layer_norm(p["ln_attn"], x), mask, num_heads, matmul_dtype)
    hidden = jax.nn.gelu(_dense(p["mlp_up"], _layer_norm(p["ln_mlp"], x), matmul_dtype))
    return x + _dense(p["mlp_down"], hidden, matmul_dtype)


# ----------------------------------------------------------------------------
# Forward pass
# ----------------------------------------------------------------------------


def _embed(params: Params, cfg: TransformerConfig, obs: jax.Array, x_noisy: jax.Array, time: jax.Array) -> jax.Array:
    """Token sequence (B, T, d_h) before the first block; always float32 (module docstring)."""
    f32 = "float32"  # not cfg.matmul_dtype: the embeddings read x_t and obs, kept exact
    obs_token = _dense(params["obs_embed"], obs, f32)[:, None, :]
    time_features = sinusoidal_embedding(time, cfg.time_embed_dim)
    time_token = _dense(params["time_mlp_out"], jax.nn.gelu(_dense(params["time_mlp_in"], time_features, f32)), f32)[
        :, None, :
    ]
    action_tokens = _dense(params["action_embed"], x_noisy, f32)
    tokens = jnp.concatenate([obs_token, time_token, action_tokens], axis=1)
    return tokens + params["position"][None]


def _resolve_injection(cfg: TransformerConfig, batch: int, delta, inject_mask):
    """delta=None -> zeros; mask None -> all blocks; both as float32 arrays."""
    if delta is None:
        delta = jnp.zeros((batch, cfg.num_action_tokens, cfg.width), jnp.float32)
    chex.assert_shape(delta, (batch, cfg.num_action_tokens, cfg.width))
    if inject_mask is None:
        inject_mask = jnp.ones((cfg.num_blocks,), jnp.float32)
    inject_mask = jnp.asarray(inject_mask).astype(jnp.float32)
    chex.assert_shape(inject_mask, (cfg.num_blocks,))
    # Zeros at the context positions: Eq. 8 touches action tokens only.
    context_zeros = jnp.zeros((batch, NUM_CONTEXT_TOKENS, cfg.width), jnp.float32)
    delta_full = jnp.concatenate([context_zeros, delta.astype(jnp.float32)], axis=1)
    return delta_full, inject_mask


def transformer_hidden_states(
    params: Params,
    cfg: TransformerConfig,
    obs: jax.Array,
    x_noisy: jax.Array,
    time: jax.Array,
    delta: jax.Array | None = None,
    inject_mask: jax.Array | None = None,
    *,
    return_all: bool = False,
    inject: bool = True,
):
    """Run the scanned blocks; return the final hidden states (B, T, d_h).

    With `return_all=True` also return the stacked per-block outputs after
    injection, (num_blocks, B, T, d_h), H~^(l) of Eq. 8 (for tests and
    inspection). `inject=False` compiles the injection add out entirely; it
    exists only so benchmarks can measure what the add costs.
    """
    batch = obs.shape[0]
    chex.assert_shape(obs, (batch, cfg.obs_dim))
    chex.assert_shape(x_noisy, (batch, cfg.horizon, cfg.action_dim))
    chex.assert_shape(time, (batch,))
    delta_full, inject_mask = _resolve_injection(cfg, batch, delta, inject_mask)
    mask = attention_mask(cfg)
    hidden = _embed(params, cfg, obs, x_noisy, time)

    def scan_block(h, block_inputs):
        block_params, mask_l = block_inputs
        h = _block(block_params, h, mask, cfg.num_heads, cfg.matmul_dtype)  # Eq. 7
        if inject:
            h = h + mask_l * delta_full  # Eq. 8, zero at context positions
        return h, (h if return_all else None)

    hidden, per_block = jax.lax.scan(scan_block, hidden, (params["blocks"], inject_mask))
    if return_all:
        return hidden, per_block
    return hidden


def transformer_apply(
    params: Params,
    cfg: TransformerConfig,
    obs: jax.Array,
    x_noisy: jax.Array,
    time: jax.Array,
    delta: jax.Array | None = None,
    inject_mask: jax.Array | None = None,
    *,
    inject: bool = True,
) -> jax.Array:
    """Denoiser output (B, H, d_a): epsilon (diffusion) or velocity (flow).

    obs: normalised observations (B, obs_dim); x_noisy: (B, H, d_a) in the
    normalised action space; time: (B,) float diffusion step or flow time
    (already scaled by the caller); delta: (B, N_a, d_h) or None.
    """
    hidden = transformer_hidden_states(params, cfg, obs, x_noisy, time, delta, inject_mask, inject=inject)
    action_hidden = hidden[:, NUM_CONTEXT_TOKENS:]
    # The head (d_h -> d_a, a negligible share of the FLOPs) stays float32 like the embeddings.
    out = _dense(params["head"], _layer_norm(params["ln_out"], action_hidden), "float32")
    chex.assert_shape(out, (obs.shape[0], cfg.horizon, cfg.action_dim))
    return out
