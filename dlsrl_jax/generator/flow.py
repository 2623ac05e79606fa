"""Flow-matching generator (pi0-style linear-path conditional flow matching).

Convention used here (documented, since pi0's code runs time the other way):
    x_t = (1 - t) z + t a,    t in [0, 1],  t = 0 noise z ~ N(0, I), t = 1 data a,
    target velocity v = a - z  (constant along the straight path).
pi0 writes x_t = t z + (1 - t) a and integrates from t = 1 down to 0 with
v = z - a; the two are the same model under t -> 1 - t.

Training draws t ~ U[0, 1); sampling integrates dx/dt = v(x, t) with K
explicit Euler steps (default 10) from x_0 = z to t = 1, then clips to the
normalised action range [-1, 1]. The network sees t scaled by
`FLOW_TIME_SCALE` so that its sinusoidal time features span a range like the
diffusion step index does.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from dlsrl_jax.generator.transformer import Params, TransformerConfig, transformer_apply

FLOW_TIME_SCALE = 100.0


def flow_loss(
    net_params: Params, cfg: TransformerConfig, obs: jax.Array, actions: jax.Array, key: chex.PRNGKey
) -> jax.Array:
    """Conditional flow-matching loss: || v_phi(x_t, t) - (a - z) ||^2, batch mean."""
    batch = obs.shape[0]
    k_t, k_z = jax.random.split(key)
    t = jax.random.uniform(k_t, (batch,), jnp.float32)
    z = jax.random.normal(k_z, actions.shape, jnp.float32)
    x_t = (1.0 - t[:, None, None]) * z + t[:, None, None] * actions
    v_pred = transformer_apply(net_params, cfg, obs, x_t, t * FLOW_TIME_SCALE)
    return jnp.mean(jnp.square(v_pred - (actions - z)))


def euler_integrate(
    net_params: Params,
    cfg: TransformerConfig,
    num_sample_steps: int,
    obs: jax.Array,
    z: jax.Array,
    delta: jax.Array | None = None,
    inject_mask: jax.Array | None = None,
    *,
    inject: bool = True,
) -> jax.Array:
    """x at t = 1 from x_0 = z by K Euler steps, unclipped (B, H, d_a).

    The same delta (and mask) is injected at every integration step k (Eq. 8).
    """
    if num_sample_steps < 1:
        raise ValueError(f"num_sample_steps={num_sample_steps} must be >= 1.")
    batch = obs.shape[0]
    dt = 1.0 / num_sample_steps
    times = jnp.arange(num_sample_steps, dtype=jnp.float32) * dt

    def euler_step(x, t):
        v = transformer_apply(
            net_params, cfg, obs, x, jnp.full((batch,), t * FLOW_TIME_SCALE), delta, inject_mask, inject=inject
        )
        return x + dt * v, None

    x1, _ = jax.lax.scan(euler_step, z.astype(jnp.float32), times)
    return x1


def flow_sample(
    net_params: Params,
    cfg: TransformerConfig,
    num_sample_steps: int,
    obs: jax.Array,
    z: jax.Array,
    delta: jax.Array | None = None,
    inject_mask: jax.Array | None = None,
    *,
    inject: bool = True,
) -> jax.Array:
    """Euler-integrated action chunk clipped to [-1, 1] (normalised space)."""
    x1 = euler_integrate(net_params, cfg, num_sample_steps, obs, z, delta, inject_mask, inject=inject)
    return jnp.clip(x1, -1.0, 1.0)
