"""The actor's latent distribution: a tanh-squashed Gaussian scaled to a box [-m, m]^D.

x = m tanh(y), y ~ N(loc, diag(exp(log_std))^2), independent over the last axis (the
event). Both log-densities the losses need come with a draw: that of x itself, on
[-m, m]^D (the prior-KL regulariser compares it with N(x; 0, I)), and that of x / m,
the latent in [-1, 1]^D that DSRL's SAC acts in (the entropy term of Eq. 10, alpha's
loss and the soft TD target). The two differ by the constant D log m.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
from flax import struct

LOG_STD_MAX = 2.0  # the lower clamp is AgentSpec.log_std_min (DSRL: -20)
_LOG_2 = math.log(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


@struct.dataclass
class TanhDraw:
    """One draw x of a ScaledTanhNormal for a batch: value (B, D), log-densities (B,)."""

    value: jax.Array  # x in [-m, m]^D
    log_prob: jax.Array  # log p(x), the density of x itself
    unit_log_prob: jax.Array  # log p(x / m) = log p(x) + D log m, the density of the [-1, 1] latent


@struct.dataclass
class ScaledTanhNormal:
    """x = bound * tanh(loc + exp(log_std) * eps), eps ~ N(0, I); events on the last axis.

    loc and log_std (B, D) are of the pre-tanh Gaussian; bound (a scalar) is m.
    """

    loc: jax.Array
    log_std: jax.Array
    bound: jax.Array

    @classmethod
    def from_head(cls, mean: jax.Array, log_std: jax.Array, bound, log_std_min: float) -> ScaledTanhNormal:
        """The distribution a network head's (mean, log std) give, offset so that 0 means N(0, 1).

        The pre-tanh std is exp(log_std) / bound, clamped to [log_std_min, LOG_STD_MAX] in log:
        a zero head then gives x = m tanh(eps / m) ~ eps for |eps| < m, i.e. about N(0, 1), the
        base policy's own noise distribution (at m = 1 this is the usual SAC actor).
        """
        chex.assert_equal_shape([mean, log_std])
        return cls(loc=mean, log_std=jnp.clip(log_std - jnp.log(bound), log_std_min, LOG_STD_MAX), bound=bound)

    def sample(self, key) -> TanhDraw:
        """x ~ p, reparameterised (gradients reach loc and log_std)."""
        return self._at(jax.random.normal(key, self.loc.shape))

    def mode(self) -> TanhDraw:
        """The squashed mean bound * tanh(loc) (evaluation's deterministic latent)."""
        return self._at(jnp.zeros_like(self.loc))

    def draw(self, key, deterministic: bool) -> TanhDraw:
        """mode() if deterministic, else sample(key)."""
        return self.mode() if deterministic else self.sample(key)

    def _at(self, eps: jax.Array) -> TanhDraw:
        """x at the standard-normal noise eps and its log-densities, by the change of variables."""
        pre = self.loc + jnp.exp(self.log_std) * eps
        gauss_logp = -0.5 * jnp.square(eps) - self.log_std - _LOG_SQRT_2PI
        # log |d tanh(pre)/d pre| = log(1 - tanh^2) = 2 (log 2 - pre - softplus(-2 pre)), stable.
        log_det = 2.0 * (_LOG_2 - pre - jax.nn.softplus(-2.0 * pre))
        log_prob = jnp.sum(gauss_logp - log_det - jnp.log(self.bound), axis=-1)
        unit_shift = jnp.full(log_prob.shape, self.loc.shape[-1] * jnp.log(self.bound))
        return TanhDraw(value=self.bound * jnp.tanh(pre), log_prob=log_prob, unit_log_prob=log_prob + unit_shift)
