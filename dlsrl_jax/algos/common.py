"""What every algorithm here shares: the MLP, the Adam optimiser and one gradient update.

Every network of the algorithms (the DLSRL family's actor, mapper and critics, JSRL's SAC
agent, DPPO's value and fine-tuned denoiser) is trained by the same optimiser: Adam's
moment scaling with a traced learning rate, so that a learning rate is a float
hyperparameter that can be swept inside one compiled program.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from dlsrl_jax import precision


class MLP(nn.Module):
    """Dense -> LayerNorm -> Tanh, `depth` times, then a linear head (DSRL's MLP).

    matmul_dtype "bfloat16": each Dense multiplies in bf16 with a float32 result
    (precision.flax_dense_kwargs); params, bias add, LayerNorm and Tanh stay float32.
    """

    width: int
    depth: int
    out_dim: int
    out_init_std: float | None = None  # None: lecun normal
    matmul_dtype: str = "float32"

    @nn.compact
    def __call__(self, x):
        dense = precision.flax_dense_kwargs(self.matmul_dtype)
        for _ in range(self.depth):
            x = nn.Dense(self.width, **dense)(x)
            x = nn.LayerNorm()(x)
            x = jnp.tanh(x)
        if self.out_init_std is None:
            head = nn.Dense(self.out_dim, **dense)
        else:
            head = nn.Dense(
                self.out_dim,
                kernel_init=nn.initializers.normal(self.out_init_std),
                bias_init=nn.initializers.zeros,
                **dense,
            )
        return head(x)


_adam = optax.scale_by_adam()


def adam_init(params):
    """Adam moments for `params` (every network of the algorithms here uses this optimiser)."""
    return _adam.init(params)


def adam_step(params, grads, opt_state, lr):
    """One Adam step with a traced learning rate (so lr can be swept): p - lr * adam(g)."""
    updates, opt_state = _adam.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
    return params, opt_state


def gradient_update(loss_fn: Callable[[Any], Any], params, opt_state, lr, has_aux: bool = False):
    """One optimiser step of `params` on `loss_fn(params)`: value_and_grad, then adam_step.

    Everything `loss_fn` closes over is a constant of the step (its gradient is not taken).
    Returns (new params, new optimiser state, loss), where loss is (loss, aux) with has_aux.
    """
    out, grads = jax.value_and_grad(loss_fn, has_aux=has_aux)(params)
    params, opt_state = adam_step(params, grads, opt_state, lr)
    return params, opt_state, out
