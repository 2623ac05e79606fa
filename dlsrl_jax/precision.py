"""Compute precision of the matmuls (`matmul_dtype`): float32 (default) or bfloat16.

"bfloat16" casts the two operands of a Dense matmul to bf16 and asks for a
float32 result (`preferred_element_type`), so on a GPU the matmul runs on the
bf16 tensor cores while everything around it stays float32: parameters, biases,
layer norms, softmax, the residual stream and the outputs. Where it applies:
the generator Transformer's block Dense layers (transformer.py says which stay
float32 and why) and every Dense of the agents' MLPs (algos/common.py MLP). "float32" is
today's computation, unchanged bit for bit (these helpers then do exactly what
the code did before the switch existed).

The name travels as static configuration (TransformerConfig.matmul_dtype,
AgentSpec.matmul_dtype, TrainConfig.matmul_dtype), never as global state; the
allowed names are configs.train.MATMUL_DTYPES.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from configs.train import MATMUL_DTYPES

_COMPUTE = {"float32": jnp.float32, "bfloat16": jnp.bfloat16}


def check_matmul_dtype(name) -> str:
    """`name` if it is one of MATMUL_DTYPES; ValueError naming the allowed values otherwise."""
    if not isinstance(name, str) or name not in MATMUL_DTYPES:
        raise ValueError(f"matmul_dtype={name!r} is not supported; allowed: {list(MATMUL_DTYPES)}")
    return name


def matmul(x: jax.Array, kernel: jax.Array, matmul_dtype: str) -> jax.Array:
    """x @ kernel; with bfloat16 the operands are bf16 and the result float32."""
    if check_matmul_dtype(matmul_dtype) == "float32":
        return x @ kernel
    c = _COMPUTE[matmul_dtype]
    return jnp.matmul(x.astype(c), kernel.astype(c), preferred_element_type=jnp.float32)


def _promote_operands_only(inputs, kernel, bias, *, dtype=None):
    """flax Dense hook: inputs and kernel to `dtype`, the bias stays float32 (added to a f32 result)."""
    return inputs.astype(dtype), kernel.astype(dtype), bias


def flax_dense_kwargs(matmul_dtype: str) -> dict:
    """Keyword arguments of flax.linen.Dense for `matmul_dtype`.

    float32: none (the plain Dense of before, bitwise). bfloat16: the kernel and
    input are cast to bf16 and the dot returns float32, the bias is added in
    float32; the parameters themselves stay float32 (param_dtype is untouched).
    """
    if check_matmul_dtype(matmul_dtype) == "float32":
        return {}
    return dict(
        dtype=_COMPUTE[matmul_dtype],
        promote_dtype=_promote_operands_only,
        dot_general=functools.partial(jax.lax.dot_general, preferred_element_type=jnp.float32),
    )
