"""The float hyperparameters of every algorithm as one pytree (configs.train.FLOAT_HPARAMS).

They are a traced argument of the compiled programs, not static settings: a sweep
stacks one row per agent (a leading agent axis, vmapped with the training state),
so any of them can be swept inside one compiled program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from configs.train import FLOAT_HPARAMS


@struct.dataclass
class Hparams:
    """Float hyperparameters as a pytree (traced, vmappable over a sweep)."""

    lambda_inj: jax.Array
    actor_lr: jax.Array
    critic_lr: jax.Array
    alpha_lr: jax.Array
    tau: jax.Array
    discount: jax.Array
    init_alpha: jax.Array
    target_entropy: jax.Array
    noise_magnitude: jax.Array
    reward_shift: jax.Array
    distill_actor_fraction: jax.Array
    target_kl: jax.Array
    inj_ramp_updates: jax.Array


assert set(f.name for f in dataclasses.fields(Hparams)) == set(FLOAT_HPARAMS)


def hparams_from_dict(values: dict[str, float]) -> Hparams:
    """One agent's Hparams (float32 scalars) from a TrainConfig's float_hparams()."""
    return Hparams(**{k: jnp.asarray(values[k], jnp.float32) for k in FLOAT_HPARAMS})


def stack_hparams(rows: list[dict[str, float]]) -> Hparams:
    """Hparams with a leading agent axis from one dict per agent.

    The arrays are committed to the default device, like the training state and a
    loaded policy's params: jit keys its cache on committed-ness, so mixing
    committed and uncommitted arguments would compile the programs twice.
    """
    hp = Hparams(**{k: jnp.asarray([r[k] for r in rows], jnp.float32) for k in FLOAT_HPARAMS})
    return jax.device_put(hp, jax.local_devices()[0])
