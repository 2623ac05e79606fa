"""The dual latent (z, u) ~ pi_theta(. | o) (Eq. 4), the base policy's prior latent, the gate code.

z is the generator's initial noise, u the adapter latent the mapper turns into the
injected feature (injection.py); both are draws of ScaledTanhNormal from the actor's head
(z in [-m, m]^(H x d_a), m the noise magnitude; u in [-1, 1]^(d_u)). Where an algorithm
does not learn z, z ~ N(0, I), the base policy's own noise.

ScaledTanhNormal is a tanh-squashed Gaussian scaled to a box [-m, m]^D: x = m tanh(y),
y ~ N(loc, diag(exp(log_std))^2), independent over the last axis (the event). Both
log-densities the losses need come with a draw: that of x itself, on [-m, m]^D (the
prior-KL regulariser compares it with N(x; 0, I)), and that of x / m, the latent in
[-1, 1]^D that DSRL's SAC acts in (the entropy term of Eq. 10, alpha's loss and the soft
TD target). The two differ by the constant D log m.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
from flax import struct

from dlsrl_jax.algos.dlsrl.networks import GATE_DIM, AgentSpec, actor_apply
from dlsrl_jax.algos.hparams import Hparams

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


@struct.dataclass
class Latents:
    """One draw of the dual latent for a batch.

    z: (B, H, d_a) noise latent (learned or prior); u: (B, d_u) or None;
    logp_z / logp_u: (B,) log densities of the learned branches (0 when not learned);
    logp_z is the density of z itself, in [-m, m]^(H x d_a).
    logp_z_unit: (B,) the density of z / m in [-1, 1]^(H x d_a) for a learned z (0 otherwise).
    g: (B, 1) the published adapter's gate code in [-1, 1], or None.
    """

    z: jax.Array
    u: jax.Array | None
    logp_z: jax.Array
    logp_u: jax.Array
    logp_z_unit: jax.Array
    g: jax.Array | None = None

    def entropy_logp(self, spec: AgentSpec) -> jax.Array:
        """log pi of the branch carrying the entropy term (z; u for dlsrl_rep), in [-1, 1] units.

        z's density is taken of z / m, the latent DSRL's SAC acts in ([-1, 1]; its action
        magnitude rescales outside the policy). The density of z itself is lower by
        dim(z) log m (25.7 nats at m = 2.5, dim 28), a constant that leaves the actor's and
        alpha's gradients alone but, in the soft TD target, adds alpha dim(z) log m to every
        chunk's value: a living bonus that, with success ending the episode (episode_end
        "success"), pays the agent for not succeeding (the gpu-scale Can collapse,
        docs/RESULTS.md).
        """
        return self.logp_z_unit if spec.learns_z else self.logp_u

    def regulariser(self, spec: AgentSpec) -> jax.Array:
        """The per-sample term alpha multiplies (SAC's log pi; Eq. 10 and the TD target).

        "entropy" (paper): log pi of the entropy branch. "prior_kl": the one-sample
        estimate log pi^z(z | o) - log N(z; 0, I) of KL(pi^z || N(0, I)): the actor is
        pulled towards the base policy's own noise distribution instead of towards
        any distribution of a given entropy.
        """
        if not spec.prior_kl:
            return self.entropy_logp(spec)
        flat = self.z.reshape(self.z.shape[0], -1)
        log_prior = -0.5 * jnp.sum(jnp.square(flat), axis=-1) - 0.5 * flat.shape[-1] * math.log(2 * math.pi)
        return self.logp_z - log_prior


def fixed_latents(z: jax.Array, u: jax.Array | None = None, g: jax.Array | None = None) -> Latents:
    """Latents of given values whose log densities are 0 (the prior's, distillation's)."""
    zero = jnp.zeros((z.shape[0],), jnp.float32)
    return Latents(z=z, u=u, logp_z=zero, logp_u=zero, logp_z_unit=zero, g=g)


def concat_latents(a: Latents, b: Latents) -> Latents:
    """Two batches of latents as one (batch axis 0), e.g. for one generator call."""
    cat = lambda x, y: None if x is None else jnp.concatenate([x, y], axis=0)  # noqa: E731
    return jax.tree.map(cat, a, b, is_leaf=lambda x: x is None)


def actor_latents(
    spec: AgentSpec, actor_params, hp: Hparams, obs: jax.Array, key, deterministic: bool = False
) -> Latents:
    """(z, u) ~ pi_theta(. | o) (Eq. 4); z ~ N(0, I) where the algorithm does not learn z.

    deterministic=True gives the squashed means (evaluation); a prior z is then
    still drawn from `key` (DLSRL-Rep and the base policy sample their noise).
    """
    chex.assert_shape(obs, (None, spec.obs_dim))
    b = obs.shape[0]
    k_z, k_u, k_prior = jax.random.split(key, 3)
    zero = jnp.zeros((b,), jnp.float32)
    out = actor_apply(spec, actor_params, obs) if (spec.learns_z or spec.learns_u) else None
    pos = 0
    if spec.learns_z:
        pos = 2 * spec.z_size
        dist = ScaledTanhNormal.from_head(
            out[:, : spec.z_size], out[:, spec.z_size : pos], hp.noise_magnitude, spec.log_std_min
        )
        draw = dist.draw(k_z, deterministic)
        z, logp_z, logp_z_unit = draw.value.reshape((b,) + spec.z_shape), draw.log_prob, draw.unit_log_prob
    else:
        z, logp_z, logp_z_unit = jax.random.normal(k_prior, (b,) + spec.z_shape), zero, zero
    u = g = None
    logp_u = zero
    if spec.learns_u:
        mean, log_std = out[:, pos : pos + spec.u_dim], out[:, pos + spec.u_dim : pos + 2 * spec.u_dim]
        if spec.published:  # the control code starts narrow (DLSRL: control_log_std_init -2)
            log_std = log_std + spec.adapter.control_log_std_init
        draw = ScaledTanhNormal.from_head(mean, log_std, jnp.float32(1.0), spec.log_std_min).draw(k_u, deterministic)
        u, logp_u = draw.value, draw.log_prob
    if spec.published:
        g = _gate_code(spec, out[:, pos + 2 * spec.u_dim :], jax.random.fold_in(k_u, 1), deterministic)
    return Latents(z=z, u=u, logp_z=logp_z, logp_u=logp_u, logp_z_unit=logp_z_unit, g=g)


def _gate_code(spec: AgentSpec, out: jax.Array, key, deterministic: bool) -> jax.Array:
    """The published adapter's gate code g (B, 1) in [-1, 1], a squashed Gaussian like u (no entropy).

    Its log std starts at the control code's (inferred: the configs set one init for both codes).
    """
    chex.assert_shape(out, (None, 2 * GATE_DIM))
    mean, log_std = out[:, :GATE_DIM], out[:, GATE_DIM:]
    dist = ScaledTanhNormal.from_head(
        mean, log_std + spec.adapter.control_log_std_init, jnp.float32(1.0), spec.log_std_min
    )
    return dist.draw(key, deterministic).value


def prior_latents(spec: AgentSpec, batch: int, key) -> Latents:
    """The base policy's latent: z ~ N(0, I), no u (initial random rollouts, base eval)."""
    return fixed_latents(jax.random.normal(key, (batch,) + spec.z_shape))
