"""Device-resident ring buffer of chunk transitions.

One row is one action chunk executed in one env: (o_t, a_t, r_t, o_{t+H}, k_t,
terminal_t) plus, where the algorithm needs it, the noise latent z_t (DSRL-SAC
trains its critic on (o, z)). Storage is a dict of arrays with a leading
capacity axis, so the buffer is an ordinary pytree: it lives on the device,
is carried through `lax.scan`, vmapped over agents and checkpointed with the
rest of the training state.

Rows are written a whole vectorised iteration (N envs) at a time with
`dynamic_update_slice`; the capacity is rounded up to a multiple of N so a
write never wraps in the middle.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ReplayBuffer:
    data: dict  # name -> (capacity, ...) array
    insert_pos: jax.Array  # int32 scalar, next row to write
    size: jax.Array  # int32 scalar, rows holding data

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def round_capacity(capacity: int, rows_per_write: int) -> int:
    """Smallest multiple of rows_per_write that is >= capacity."""
    return -(-capacity // rows_per_write) * rows_per_write


def init_buffer(capacity: int, example_row: dict) -> ReplayBuffer:
    """Empty buffer whose rows look like `example_row` (a dict of unbatched arrays)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example_row)
    return ReplayBuffer(data=data, insert_pos=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add_rows(buffer: ReplayBuffer, rows: dict) -> ReplayBuffer:
    """Write a batch of rows (leading axis N, N divides the capacity) at insert_pos."""
    capacity = buffer.capacity
    n = jax.tree.leaves(rows)[0].shape[0]
    if capacity % n:
        raise ValueError(f"buffer capacity {capacity} must be a multiple of the write size {n}")
    chex.assert_trees_all_equal_structs(rows, buffer.data)

    def write(store, new):
        chex.assert_shape(new, (n,) + store.shape[1:])
        start = (buffer.insert_pos,) + (0,) * (store.ndim - 1)
        return jax.lax.dynamic_update_slice(store, new.astype(store.dtype), start)

    data = jax.tree.map(write, buffer.data, rows)
    return ReplayBuffer(
        data=data, insert_pos=(buffer.insert_pos + n) % capacity, size=jnp.minimum(buffer.size + n, capacity)
    )


def sample_rows(buffer: ReplayBuffer, key: chex.PRNGKey, batch_size: int) -> dict:
    """Uniform minibatch (with replacement) from the filled rows. The buffer must be non-empty."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda x: x[idx], buffer.data)
