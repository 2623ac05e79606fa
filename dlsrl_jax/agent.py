"""DLSRL agent: dual-latent actor, adapter feature mapper, critics, losses, update step.

Paper symbols (Section III; equation numbers as in the compiled paper, Eqs. 1-10):
  pi_theta(z, u | o)   dual-latent actor (Eq. 4); `actor_params` = theta
  A_omega(u) = f       adapter feature mapper (Eq. 5); `mapper_params` = omega
  G_phi(o, z, delta)   frozen generator (Eqs. 6-8); its params are an argument
                       of every function here and never reach an optimiser
  Q_act(o, a)          action-space critic, TD on replayed chunks; psi
  Q_lat(o, z, f)       latent critic, distilled from Q_act (Eq. 9); nu

The family of algorithms is one code path selected by `AgentSpec.algo`:
  dlsrl      z and u learned; Q_act by TD, Q_lat(o, z, f) distilled.
  dsrl       DSRL-NA: z learned, no u, no injection; Q_lat(o, z) distilled.
  dlsrl_rep  u learned, z ~ N(0, I) always; Q_lat(o, z, f) distilled.
  dsrl_sac   SAC whose action is z: Q_lat(o, z) trained by TD on the stored z
             (no Q_act, no distillation, no decode in the update).
  base       nothing learned (evaluation of the frozen policy only).

Choices where the paper is silent (documented in docs/training.md):
  * Both latents are tanh-squashed Gaussians: z in [-m, m]^(H x d_a) with m
    the noise magnitude (DSRL-NA bounds the noise to [-1, 1]), u in
    [-1, 1]^(d_u).
  * Entropy (Eq. 10) uses log pi^z only. dlsrl_rep has no learned z branch,
    so there the u branch carries the entropy term (the only learned one).
  * The mapper is an MLP u -> d_h whose output is one residual shared by the
    N_a action tokens (DLSRL's public config); its last layer starts with
    std 1e-3 so that f ~ 0 and the generator starts at the base policy.
    `mapper_shared_tokens=False` (`--per-token-features`) gives one residual
    per token, f in R^(N_a x d_h) as the paper writes it. `mapper_bound`
    "none" (the paper) leaves f = A_omega(u) unbounded, "tanh" bounds it to
    [-1, 1] (the CPU preset).
  * Q_lat is an ensemble of 2 heads like Q_act; each head regresses the same
    distillation target, min over Q_act's heads (conservative, as SAC's
    target). The actor maximises the min over Q_lat's heads.
  * Networks: MLPs with LayerNorm + Tanh after every hidden layer (DSRL).
    `matmul_dtype` "bfloat16" computes their Dense matmuls in bf16 (float32
    params, biases, LayerNorm, Tanh and outputs; dlsrl_jax/precision.py);
    "float32" (default) is the computation of before, bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from configs.train import FLOAT_HPARAMS, INJECTING_ALGOS, TrainConfig
from dlsrl_jax import adapter as adapter_lib
from dlsrl_jax import obs_range as obs_range_lib
from dlsrl_jax import precision

LOG_STD_MAX = 2.0  # the lower clamp is AgentSpec.log_std_min (DSRL: -20)
_LOG_2 = math.log(2.0)


# ----------------------------------------------------------------------------
# Static description and float hyperparameters
# ----------------------------------------------------------------------------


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
    return Hparams(**{k: jnp.asarray(values[k], jnp.float32) for k in FLOAT_HPARAMS})


def stack_hparams(rows: list[dict[str, float]]) -> Hparams:
    """Hparams with a leading agent axis from one dict per agent.

    The arrays are committed to the default device, like the training state and a
    loaded policy's params: jit keys its cache on committed-ness, so mixing
    committed and uncommitted arguments would compile the programs twice.
    """
    hp = Hparams(**{k: jnp.asarray([r[k] for r in rows], jnp.float32) for k in FLOAT_HPARAMS})
    return jax.device_put(hp, jax.local_devices()[0])


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """Everything static about an agent: algorithm, shapes, widths (hashable)."""

    algo: str
    obs_dim: int
    horizon: int  # H
    action_dim: int  # d_a
    num_action_tokens: int  # N_a
    token_width: int  # d_h
    u_dim: int = 16
    hidden_width: int = 256
    hidden_layers: int = 2
    mapper_width: int = 128
    mapper_shared_tokens: bool = True
    mapper_bound: str = "none"  # "none" (paper): f = A_omega(u); "tanh": f = tanh(A_omega(u))
    critic_ensemble: int = 2
    batch_size: int = 64
    latent_regulariser: str = "entropy"  # "entropy" (paper) or "prior_kl" (KL to N(0, I))
    td_regulariser: str = "soft"  # "soft": the TD target subtracts alpha x the regulariser; "none": not
    matmul_dtype: str = "float32"  # compute precision of the MLPs' matmuls (precision.MATMUL_DTYPES)
    # The published adapter's settings; None: the plain adapter delta = lambda_inj f (Eq. 8)
    adapter: adapter_lib.AdapterSpec | None = None
    # The actor's and critics' observation normaliser (min-max to [-1, 1]); None: raw observations
    obs_low: tuple[float, ...] | None = None
    obs_high: tuple[float, ...] | None = None
    discount_per_chunk: bool = False  # DSRL: gamma once per chunk; False: gamma^k for k executed steps
    distill_paired: bool = False  # DSRL: Q_lat head i regresses on Q_act head i; False: on the min
    log_std_min: float = -5.0  # lower clamp of the actor's log std (DSRL: -20)
    # DSRL's schedule: this many distillation steps, each on a fresh minibatch, after each
    # iteration's critic and actor updates; 0: one per update, on its TD minibatch
    distill_steps_after: int = 0

    def __post_init__(self):
        precision.check_matmul_dtype(self.matmul_dtype)

    @property
    def prior_kl(self) -> bool:
        """The z branch is regularised by KL(pi^z || N(0, I)) instead of its entropy."""
        return self.latent_regulariser == "prior_kl" and self.learns_z

    @property
    def published(self) -> bool:
        """The published adapter (gate code, gated tanh feature, codes in Q_lat) is in use."""
        return self.adapter is not None and self.learns_u

    @property
    def learns_z(self) -> bool:
        return self.algo in ("dlsrl", "dsrl", "dsrl_sac")

    @property
    def learns_u(self) -> bool:
        return self.algo in INJECTING_ALGOS

    @property
    def has_action_critic(self) -> bool:
        """Q_act trained by TD and distilled into Q_lat (all but dsrl_sac)."""
        return self.algo in ("dlsrl", "dsrl", "dlsrl_rep")

    @property
    def learns(self) -> bool:
        return self.algo != "base"

    @property
    def z_shape(self) -> tuple[int, int]:
        return (self.horizon, self.action_dim)

    @property
    def z_size(self) -> int:
        return self.horizon * self.action_dim

    @property
    def gate_size(self) -> int:
        """Width of the gate code the actor outputs (published adapter only)."""
        return adapter_lib.GATE_DIM if self.published else 0

    @property
    def f_size(self) -> int:
        """Size of the compact adapter feature the mapper outputs."""
        tokens = 1 if self.mapper_shared_tokens else self.num_action_tokens
        return tokens * self.token_width


def spec_from_config(cfg: TrainConfig, policy) -> AgentSpec:
    return AgentSpec(
        algo=cfg.algo, obs_dim=policy.obs_dim, horizon=policy.horizon,
        action_dim=policy.action_dim, num_action_tokens=policy.num_action_tokens,
        token_width=policy.width, u_dim=cfg.u_dim, hidden_width=cfg.hidden_width,
        hidden_layers=cfg.hidden_layers, mapper_width=cfg.mapper_width,
        mapper_shared_tokens=cfg.mapper_shared_tokens, mapper_bound=cfg.mapper_bound,
        critic_ensemble=cfg.critic_ensemble,
        batch_size=cfg.batch_size, latent_regulariser=cfg.latent_regulariser,
        td_regulariser=cfg.td_regulariser, matmul_dtype=cfg.matmul_dtype,
        adapter=adapter_spec_from_config(cfg), **obs_bounds_from(cfg, policy),
        discount_per_chunk=cfg.discount_mode == "chunk", distill_paired=cfg.distill_pairing == "paired",
        log_std_min=float(cfg.log_std_min),
        distill_steps_after=cfg.distill_steps if cfg.distill_schedule == "after_updates" else 0)


def adapter_spec_from_config(cfg: TrainConfig) -> adapter_lib.AdapterSpec | None:
    """The published adapter's static settings, or None for the plain adapter."""
    if cfg.adapter != "published":
        return None
    return adapter_lib.AdapterSpec(
        gate_max=cfg.gate_max, gate_logit_scale=cfg.gate_logit_scale, gate_logit_bias=cfg.gate_logit_bias,
        feature_scale=cfg.feature_scale, feature_init_std=cfg.feature_init_std,
        control_log_std_init=cfg.control_log_std_init, critic_effect_scale=cfg.critic_effect_scale,
        l2=cfg.adapter_l2, gate_l1=cfg.adapter_gate_l1, control_l2=cfg.control_code_l2,
        gate_code_l2=cfg.gate_code_l2, gradient_scale=cfg.adapter_gradient_scale,
        warmup=cfg.adapter_warmup, ramp=cfg.adapter_ramp, critic_input=cfg.latent_critic_input)


def obs_bounds_from(cfg: TrainConfig, policy) -> dict:
    """{obs_low, obs_high} of the agents' normaliser, shipped with the base policy (dlsrl_jax/obs_range.py)."""
    if cfg.obs_normalization == "none":
        return {}
    found = getattr(policy, "metadata", {}).get("agent_obs_range")
    if found is None:
        raise ValueError("--obs-normalization=minmax needs the base policy's agent_obs_range.json (the "
                         "demonstrations' per-feature range; make it with python -m dlsrl_jax.obs_range), "
                         "and this policy has none; or pass --obs-normalization=none")
    if len(found["low"]) != policy.obs_dim or len(found["high"]) != policy.obs_dim:
        raise ValueError(f"agent_obs_range.json has {len(found['low'])} features, the policy reads "
                         f"{policy.obs_dim}")
    return dict(obs_low=tuple(float(v) for v in found["low"]), obs_high=tuple(float(v) for v in found["high"]))


def agent_obs(spec: AgentSpec, obs: jax.Array) -> jax.Array:
    """What the actor and critics read of an observation: min-max normalised, or raw."""
    if spec.obs_low is None:
        return obs
    low, high = jnp.asarray(spec.obs_low, jnp.float32), jnp.asarray(spec.obs_high, jnp.float32)
    return obs_range_lib.normalise(low, high, obs)


# ----------------------------------------------------------------------------
# Networks
# ----------------------------------------------------------------------------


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
            head = nn.Dense(self.out_dim, kernel_init=nn.initializers.normal(self.out_init_std),
                            bias_init=nn.initializers.zeros, **dense)
        return head(x)


def _actor_net(spec: AgentSpec) -> MLP:
    # Zero head: at initialisation every mean and log-std output is exactly 0, so the
    # actor starts at the base policy's noise (see _squashed_gaussian's offset). A head
    # of std 1e-2 already shifted each z dimension by ~0.3 state-dependently (KL ~2 nats
    # from N(0, I)), which cost the Lift base policy 16 of its 46 points before any update.
    out = 2 * (spec.z_size * spec.learns_z + spec.u_dim * spec.learns_u + spec.gate_size)
    return MLP(spec.hidden_width, spec.hidden_layers, out, out_init_std=0.0,
               matmul_dtype=spec.matmul_dtype)


def _mapper_net(spec: AgentSpec) -> MLP:
    # Small init of the last layer: f starts at ~0 (std 1e-3, DLSRL config). The published
    # adapter's mapper has one hidden layer of `hidden_dim` (DLSRL's 128), the plain one two.
    if spec.published:
        return MLP(spec.mapper_width, 1, spec.f_size, out_init_std=spec.adapter.feature_init_std,
                   matmul_dtype=spec.matmul_dtype)
    return MLP(spec.mapper_width, 2, spec.f_size, out_init_std=1e-3, matmul_dtype=spec.matmul_dtype)


def _critic_net(spec: AgentSpec) -> MLP:
    return MLP(spec.hidden_width, spec.hidden_layers, 1, matmul_dtype=spec.matmul_dtype)


def _latent_critic_in_dim(spec: AgentSpec) -> int:
    return spec.obs_dim + spec.z_size + (latent_adapter_dim(spec) if spec.learns_u else 0)


def latent_adapter_dim(spec: AgentSpec) -> int:
    """Width of the adapter's part of Q_lat's input: f (plain), or the published adapter's."""
    if spec.published:
        return adapter_lib.critic_input_dim(spec.adapter, spec.u_dim, spec.f_size)
    return spec.f_size


def _action_critic_in_dim(spec: AgentSpec) -> int:
    return spec.obs_dim + spec.z_size  # a has the shape of z: (H, d_a)


def _ensemble_init(net: MLP, key, in_dim: int, n: int):
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k: net.init(k, jnp.zeros((1, in_dim))))(keys)


def _ensemble_apply(net: MLP, params, x: jax.Array) -> jax.Array:
    """(E, B) values of an ensemble whose params are stacked on axis 0."""
    return jax.vmap(lambda p: net.apply(p, x)[..., 0])(params)


def q_act_values(spec: AgentSpec, params, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """Q_act(o, a) for every ensemble member: (E, B)."""
    b = obs.shape[0]
    chex.assert_shape(actions, (b,) + spec.z_shape)
    x = jnp.concatenate([agent_obs(spec, obs), actions.reshape(b, -1)], axis=-1)
    return _ensemble_apply(_critic_net(spec), params, x)


def q_lat_values(spec: AgentSpec, params, obs: jax.Array, z: jax.Array,
                 adapter_in: jax.Array | None) -> jax.Array:
    """Q_lat(o, z, .) for every ensemble member: (E, B).

    adapter_in (latent_adapter_input): the mapper output f (plain adapter, Eq. 9's Q_lat(o, z, f)),
    or the published adapter's scaled codes (or delta).
    """
    b = obs.shape[0]
    chex.assert_shape(z, (b,) + spec.z_shape)
    parts = [agent_obs(spec, obs), z.reshape(b, -1)]
    if spec.learns_u:
        chex.assert_shape(adapter_in, (b, latent_adapter_dim(spec)))
        parts.append(adapter_in)
    return _ensemble_apply(_critic_net(spec), params, jnp.concatenate(parts, axis=-1))


# ----------------------------------------------------------------------------
# Dual-latent actor (Eq. 4) and mapper (Eq. 5)
# ----------------------------------------------------------------------------


def _squashed_gaussian(key, mean, log_std, scale, deterministic: bool, log_std_min: float):
    """x = scale * tanh(mean + std * eps); returns (x, log density of x) summed over dims.

    The pre-tanh std is exp(log_std) / scale: a zero network output then gives
    x = scale tanh(eps / scale) ~ eps for |eps| < scale, i.e. about N(0, 1), the
    base policy's own noise distribution (at scale 1 this is the usual SAC actor).
    """
    log_std = jnp.clip(log_std - jnp.log(scale), log_std_min, LOG_STD_MAX)
    eps = jnp.zeros_like(mean) if deterministic else jax.random.normal(key, mean.shape)
    pre = mean + jnp.exp(log_std) * eps
    gauss_logp = -0.5 * jnp.square(eps) - log_std - 0.5 * math.log(2 * math.pi)
    # log |d tanh(pre)/d pre| = log(1 - tanh^2) = 2 (log 2 - pre - softplus(-2 pre)), stable.
    log_det = 2.0 * (_LOG_2 - pre - jax.nn.softplus(-2.0 * pre))
    logp = jnp.sum(gauss_logp - log_det - jnp.log(scale), axis=-1)
    return scale * jnp.tanh(pre), logp


@struct.dataclass
class Latents:
    """One draw of the dual latent for a batch.

    z: (B, H, d_a) noise latent (learned or prior); u: (B, d_u) or None;
    logp_z / logp_u: (B,) log densities of the learned branches (0 when not learned);
    logp_z is the density of z itself, in [-m, m]^(H x d_a).
    z_log_scale: (B,) dim(z) log m for a learned z (0 otherwise): log pi(z / m) = logp_z + z_log_scale.
    g: (B, 1) the published adapter's gate code in [-1, 1], or None.
    """

    z: jax.Array
    u: jax.Array | None
    logp_z: jax.Array
    logp_u: jax.Array
    z_log_scale: jax.Array
    g: jax.Array | None = None

    def entropy_logp(self, spec: AgentSpec) -> jax.Array:
        """log pi of the branch carrying the entropy term (z; u for dlsrl_rep), in [-1, 1] units.

        z's density is taken of z / m, the latent DSRL's SAC acts in ([-1, 1]; its action
        magnitude rescales outside the policy). The density of z itself is lower by
        dim(z) log m (25.7 nats at m = 2.5, dim 28), a constant that leaves the actor's and
        alpha's gradients alone but, in the soft TD target, adds alpha dim(z) log m to every
        chunk's value: a living bonus that, with success ending the episode, pays the agent
        for not succeeding (the gpu-scale Can collapse, docs/RESULTS.md).
        """
        return self.logp_z + self.z_log_scale if spec.learns_z else self.logp_u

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


def actor_latents(spec: AgentSpec, actor_params, hp: Hparams, obs: jax.Array, key,
                  deterministic: bool = False) -> Latents:
    """(z, u) ~ pi_theta(. | o) (Eq. 4); z ~ N(0, I) where the algorithm does not learn z.

    deterministic=True gives the squashed means (evaluation); a prior z is then
    still drawn from `key` (DLSRL-Rep and the base policy sample their noise).
    """
    b = obs.shape[0]
    k_z, k_u, k_prior = jax.random.split(key, 3)
    zero = jnp.zeros((b,), jnp.float32)
    out = _actor_net(spec).apply(actor_params, agent_obs(spec, obs)) if (spec.learns_z or spec.learns_u) \
        else None
    pos = 0
    if spec.learns_z:
        mean, log_std = out[:, :spec.z_size], out[:, spec.z_size:2 * spec.z_size]
        pos = 2 * spec.z_size
        z, logp_z = _squashed_gaussian(k_z, mean, log_std, hp.noise_magnitude, deterministic, spec.log_std_min)
        z = z.reshape((b,) + spec.z_shape)
        z_log_scale = jnp.full((b,), spec.z_size * jnp.log(hp.noise_magnitude))
    else:
        z, logp_z = jax.random.normal(k_prior, (b,) + spec.z_shape), zero
        z_log_scale = zero
    u = g = None
    logp_u = zero
    if spec.learns_u:
        mean, log_std = out[:, pos:pos + spec.u_dim], out[:, pos + spec.u_dim:pos + 2 * spec.u_dim]
        if spec.published:  # the control code starts narrow (DLSRL: control_log_std_init -2)
            log_std = log_std + spec.adapter.control_log_std_init
        u, logp_u = _squashed_gaussian(k_u, mean, log_std, jnp.float32(1.0), deterministic, spec.log_std_min)
    if spec.published:
        g = _gate_code(spec, out[:, pos + 2 * spec.u_dim:], jax.random.fold_in(k_u, 1), deterministic)
    return Latents(z=z, u=u, logp_z=logp_z, logp_u=logp_u, z_log_scale=z_log_scale, g=g)


def _gate_code(spec: AgentSpec, out: jax.Array, key, deterministic: bool) -> jax.Array:
    """The published adapter's gate code g (B, 1) in [-1, 1], a squashed Gaussian like u (no entropy).

    Its log std starts at the control code's (inferred: the configs set one init for both codes).
    """
    chex.assert_shape(out, (None, 2 * adapter_lib.GATE_DIM))
    mean, log_std = out[:, :adapter_lib.GATE_DIM], out[:, adapter_lib.GATE_DIM:]
    g, _ = _squashed_gaussian(key, mean, log_std + spec.adapter.control_log_std_init, jnp.float32(1.0),
                              deterministic, spec.log_std_min)
    return g


def prior_latents(spec: AgentSpec, batch: int, key) -> Latents:
    """The base policy's latent: z ~ N(0, I), no u (initial random rollouts, base eval)."""
    zero = jnp.zeros((batch,), jnp.float32)
    return Latents(z=jax.random.normal(key, (batch,) + spec.z_shape), u=None, logp_z=zero, logp_u=zero,
                   z_log_scale=zero)


def adapter_features(spec: AgentSpec, mapper_params, u: jax.Array) -> jax.Array:
    """f = A_omega(u) in its compact form (B, f_size) (Eq. 5).

    f_size is d_h (one row shared by the N_a action tokens) or N_a * d_h (one row
    per token, `mapper_shared_tokens=False`). With `mapper_bound="tanh"` f is
    bounded to [-1, 1], so |delta| <= lambda_inj: Adam moves the small-init head by
    about lr per step whatever the gradient scale, so an unbounded f can grow fast
    while Q_lat's f-gradient is still extrapolation. "none" is the paper's f.
    """
    chex.assert_shape(u, (None, spec.u_dim))
    f = _mapper_net(spec).apply(mapper_params, u)
    if spec.published:  # bounded inside the delta: tanh(feature_scale f) (dlsrl_jax/adapter.py)
        return f
    return jnp.tanh(f) if spec.mapper_bound == "tanh" else f


def injection_scale(hp: Hparams, updates: jax.Array, actor_delay_updates: int) -> jax.Array:
    """lambda_inj after `updates` updates, under the injection ramp (Eq. 8's scale).

    With hp.inj_ramp_updates = R > 0 the scale rises linearly from 0 to lambda_inj
    over the R updates that follow the actor's first (after the critic-only warm-up
    of `actor_delay_updates`), as DLSRL's public Can runs schedule it; R = 0 is the
    constant lambda_inj of Eq. 8.
    """
    ramp = jnp.maximum(hp.inj_ramp_updates, 1.0)
    frac = jnp.clip((updates - actor_delay_updates) / ramp, 0.0, 1.0)
    return hp.lambda_inj * jnp.where(hp.inj_ramp_updates > 0, frac, 1.0)


def with_injection_scale(hp: Hparams, updates: jax.Array, actor_delay_updates: int) -> Hparams:
    """hp whose lambda_inj is the ramped scale at `updates` (every use of lambda_inj reads it)."""
    return hp.replace(lambda_inj=injection_scale(hp, updates, actor_delay_updates))


def injection_delta(spec: AgentSpec, f_compact: jax.Array, lambda_inj, gate_code=None) -> jax.Array:
    """delta broadcast to the action tokens: (B, N_a, d_h).

    plain: lambda_inj * f (Eq. 8); published: s * gate(g) * tanh(feature_scale f) with s =
    lambda_inj at its scheduled value (dlsrl_jax/adapter.py).
    """
    b = f_compact.shape[0]
    tokens = 1 if spec.mapper_shared_tokens else spec.num_action_tokens
    if spec.published:
        chex.assert_shape(gate_code, (b, adapter_lib.GATE_DIM))
        d = adapter_lib.delta(spec.adapter, f_compact, gate_code, lambda_inj).reshape(b, tokens, spec.token_width)
        return jnp.broadcast_to(d, (b, spec.num_action_tokens, spec.token_width))
    f = f_compact.reshape(b, tokens, spec.token_width)
    f = jnp.broadcast_to(f, (b, spec.num_action_tokens, spec.token_width))
    return lambda_inj * f


def latent_adapter_input(spec: AgentSpec, lat: "Latents", f_compact: jax.Array, lambda_inj) -> jax.Array:
    """The adapter's part of Q_lat's input: f (plain), or the published adapter's scaled codes / delta."""
    if spec.published:
        return adapter_lib.critic_input(spec.adapter, lat.u, lat.g, f_compact, lambda_inj)
    return f_compact


def generate_actions(spec: AgentSpec, policy, gen_params, mapper_params, hp: Hparams,
                     obs: jax.Array, latents: Latents, inject_mask) -> jax.Array:
    """a = G_phi(o, z, lambda_inj * A_omega(u)) (Eq. 6); no injection without u.

    The generator's params pass through stop_gradient: phi is frozen, gradients
    may reach delta (and so omega) but never phi.
    """
    frozen = jax.lax.stop_gradient(gen_params)
    delta = None
    if latents.u is not None:
        delta = injection_delta(spec, adapter_features(spec, mapper_params, latents.u), hp.lambda_inj, latents.g)
    actions = policy.sample(frozen, obs, latents.z, delta, inject_mask)
    chex.assert_shape(actions, (obs.shape[0],) + spec.z_shape)
    return actions


# ----------------------------------------------------------------------------
# Parameters, optimiser states
# ----------------------------------------------------------------------------


@struct.dataclass
class AgentParams:
    actor: Any  # theta (None for base)
    mapper: Any  # omega (None without u)
    q_act: Any  # psi, ensemble stacked on axis 0 (None for dsrl_sac/base)
    q_act_target: Any
    q_lat: Any  # nu, ensemble (TD-trained critic for dsrl_sac)
    q_lat_target: Any  # only dsrl_sac (None otherwise)
    log_alpha: jax.Array


@struct.dataclass
class AgentOptStates:
    actor: Any  # over (theta, omega) jointly
    q_act: Any
    q_lat: Any
    alpha: Any


_adam = optax.scale_by_adam()


def adam_init(params):
    """Adam moments for `params` (every network of the algorithms here uses this optimiser)."""
    return _adam.init(params)


def adam_step(params, grads, opt_state, lr):
    """One Adam step with a traced learning rate (so lr can be swept)."""
    updates, opt_state = _adam.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
    return params, opt_state


def init_agent(spec: AgentSpec, key, hp: Hparams) -> tuple[AgentParams, AgentOptStates]:
    """Fresh parameters and optimiser states for one agent."""
    k_actor, k_mapper, k_qa, k_ql = jax.random.split(key, 4)
    none = lambda p: None if p is None else _adam.init(p)  # noqa: E731
    log_alpha = jnp.log(hp.init_alpha).astype(jnp.float32)
    if not spec.learns:
        params = AgentParams(None, None, None, None, None, None, log_alpha)
        return params, AgentOptStates(None, None, None, None)
    actor = _actor_net(spec).init(k_actor, jnp.zeros((1, spec.obs_dim)))
    mapper = _mapper_net(spec).init(k_mapper, jnp.zeros((1, spec.u_dim))) if spec.learns_u else None
    e = spec.critic_ensemble
    q_act = _ensemble_init(_critic_net(spec), k_qa, _action_critic_in_dim(spec), e) \
        if spec.has_action_critic else None
    q_lat = _ensemble_init(_critic_net(spec), k_ql, _latent_critic_in_dim(spec), e)
    params = AgentParams(actor=actor, mapper=mapper, q_act=q_act, q_act_target=q_act,
                         q_lat=q_lat, q_lat_target=None if spec.has_action_critic else q_lat,
                         log_alpha=log_alpha)
    opt = AgentOptStates(actor=_adam.init((actor, mapper)), q_act=none(q_act), q_lat=_adam.init(q_lat),
                         alpha=_adam.init(log_alpha))
    return params, opt


# ----------------------------------------------------------------------------
# Losses (one minibatch each). `batch` is a replay minibatch dict:
#   obs (B, o), actions (B, H, d_a), reward (B,), next_obs (B, o),
#   discount_steps (B,) executed steps k, terminal (B,) 1 if the episode
#   terminated (success) inside the chunk, z (B, H, d_a) for dsrl_sac.
# ----------------------------------------------------------------------------


def td_target_from(spec: AgentSpec, params: AgentParams, hp: Hparams, batch, lat_next: Latents,
                   next_actions: jax.Array | None) -> jax.Array:
    """y = r + (1 - terminal) gamma^(1 or k) [min_i Q_targ_i(o', a') - alpha log pi(z' | o')] (sg).

    The alpha term (log pi, or log pi - log N(0, I) with the prior-KL regulariser)
    is the soft value of SAC and DSRL; with td_regulariser "none" it is left out
    and the regulariser acts through the actor's loss alone (Eq. 10).

    a' = G(o', z', lambda A(u')) with (z', u') = lat_next from the *current* actor
    (decoded by the caller, batched with the distillation decode). Truncation
    (time limit) is not terminal: it bootstraps. k = executed steps of the chunk.
    """
    next_obs = batch["next_obs"]
    if spec.has_action_critic:
        q_next = q_act_values(spec, params.q_act_target, next_obs, next_actions)
    else:  # dsrl_sac: the critic's action is the noise itself
        q_next = q_lat_values(spec, params.q_lat_target, next_obs, lat_next.z, None)
    v_next = jnp.min(q_next, axis=0)
    if spec.td_regulariser == "soft":
        v_next = v_next - jnp.exp(params.log_alpha) * lat_next.regulariser(spec)
    # DSRL's learner sees a chunk as one step (gamma per chunk); "step": gamma^k, k executed steps
    per_chunk = hp.discount if spec.discount_per_chunk else jnp.power(hp.discount, batch["discount_steps"])
    bootstrap = (1.0 - batch["terminal"]) * per_chunk
    return jax.lax.stop_gradient(batch["reward"] + bootstrap * v_next)


def td_target(spec: AgentSpec, policy, gen_params, params: AgentParams, hp: Hparams, batch, key,
              inject_mask) -> jax.Array:
    """td_target_from with its own decode of a' (the update batches this decode)."""
    lat = actor_latents(spec, params.actor, hp, batch["next_obs"], key)
    next_actions = None
    if spec.has_action_critic:
        next_actions = generate_actions(spec, policy, gen_params, params.mapper, hp, batch["next_obs"],
                                        lat, inject_mask)
    return td_target_from(spec, params, hp, batch, lat, next_actions)


def critic_loss(spec: AgentSpec, critic_params, batch, target: jax.Array) -> jax.Array:
    """TD regression of every ensemble member (sum over members, mean over batch)."""
    if spec.has_action_critic:
        q = q_act_values(spec, critic_params, batch["obs"], batch["actions"])
    else:
        q = q_lat_values(spec, critic_params, batch["obs"], batch["z"], None)
    return jnp.sum(jnp.mean(jnp.square(q - target[None]), axis=1))


def distillation_latents(spec: AgentSpec, params: AgentParams, hp: Hparams, obs: jax.Array,
                         key) -> tuple[Latents, jax.Array | None]:
    """Eq. 9's inputs: z^ ~ N(0, I), u^ (and the gate code g^) ~ pi(o), Q_lat's adapter input, all sg.

    Returns (latents, adapter input): f^ = A(u^) for the plain adapter (Q_lat(o, z, f)), the
    published adapter's scaled codes otherwise (latent_adapter_input).

    With `hp.distill_actor_fraction` = p > 0 the first round(p B) rows take z^ from
    the actor, z^ ~ pi^z(o), instead of the prior (the paper: p = 0). Q_lat is
    then also fitted where the actor's own noise lies, which N(0, I) covers poorly
    in dim(z) = 28 (a Gaussian's norm concentrates near sqrt(28)): without it the
    actor can move, e.g. shrink its noise, into a region Q_lat only extrapolates.
    """
    b = obs.shape[0]
    k_z, k_u = jax.random.split(key)
    z_hat = jax.random.normal(k_z, (b,) + spec.z_shape)
    u_hat = g_hat = f_hat = None
    if spec.learns_z or spec.learns_u:
        lat = jax.lax.stop_gradient(actor_latents(spec, params.actor, hp, obs, k_u))
        if spec.learns_z:
            from_actor = jnp.arange(b) < jnp.round(hp.distill_actor_fraction * b)
            z_hat = jnp.where(from_actor[:, None, None], lat.z, z_hat)
        if spec.learns_u:
            u_hat, g_hat = lat.u, lat.g
            f_hat = jax.lax.stop_gradient(adapter_features(spec, params.mapper, u_hat))
    zero = jnp.zeros((b,))
    lat_hat = Latents(z=z_hat, u=u_hat, logp_z=zero, logp_u=zero, z_log_scale=zero, g=g_hat)
    if spec.learns_u:
        f_hat = jax.lax.stop_gradient(latent_adapter_input(spec, lat_hat, f_hat, hp.lambda_inj))
    return lat_hat, f_hat


def distillation_loss_from(spec: AgentSpec, q_lat_params, q_act_params, obs: jax.Array, lat: Latents,
                           f_hat: jax.Array | None, a_hat: jax.Array):
    """(Q_lat(o, z^, f^) - sg[Q_act(o, a^)])^2, a^ = G(o, z^, delta^) decoded by the caller.

    The target of head i is Q_act's head i (DSRL, `distill_paired`) or the min over Q_act's
    heads. f_hat is Q_lat's adapter input (distillation_latents). Returns (loss summed over
    Q_lat heads, mean target).
    """
    if spec.distill_paired:
        q_act = jax.lax.stop_gradient(q_act_values(spec, q_act_params, obs, a_hat))
        q = q_lat_values(spec, q_lat_params, obs, lat.z, f_hat)
        chex.assert_equal_shape([q, q_act])
        return jnp.sum(jnp.mean(jnp.square(q - q_act), axis=1)), jnp.mean(q_act)
    target = jax.lax.stop_gradient(jnp.min(q_act_values(spec, q_act_params, obs, a_hat), axis=0))
    q = q_lat_values(spec, q_lat_params, obs, lat.z, f_hat)
    return jnp.sum(jnp.mean(jnp.square(q - target[None]), axis=1)), jnp.mean(target)


def distillation_loss(spec: AgentSpec, policy, gen_params, q_lat_params, params: AgentParams,
                      hp: Hparams, obs: jax.Array, key, inject_mask):
    """Eq. 9 end to end (own decode): gradients reach nu only."""
    lat, f_hat = distillation_latents(spec, params, hp, obs, key)
    a_hat = generate_actions(spec, policy, gen_params, jax.lax.stop_gradient(params.mapper), hp, obs,
                             lat, inject_mask)
    return distillation_loss_from(spec, q_lat_params, params.q_act, obs, lat, f_hat, a_hat)


def joint_decode(spec: AgentSpec, policy, gen_params, mapper_params, hp: Hparams, obs_a, lat_a: Latents,
                 obs_b, lat_b: Latents, inject_mask) -> tuple[jax.Array, jax.Array]:
    """Decode two batches in one generator call (the TD target's a' and distillation's a^).

    Both use the mapper of the current step; concatenating them halves the
    number of (small, on CPU overhead-bound) generator calls per update.
    """
    n = obs_a.shape[0]
    cat = lambda x, y: None if x is None else jnp.concatenate([x, y], axis=0)  # noqa: E731
    lat = Latents(z=cat(lat_a.z, lat_b.z), u=cat(lat_a.u, lat_b.u), logp_z=cat(lat_a.logp_z, lat_b.logp_z),
                  logp_u=cat(lat_a.logp_u, lat_b.logp_u),
                  z_log_scale=cat(lat_a.z_log_scale, lat_b.z_log_scale), g=cat(lat_a.g, lat_b.g))
    actions = generate_actions(spec, policy, gen_params, jax.lax.stop_gradient(mapper_params), hp,
                               jnp.concatenate([obs_a, obs_b], axis=0), lat, inject_mask)
    return actions[:n], actions[n:]


def actor_loss(spec: AgentSpec, actor_and_mapper, q_lat_params, log_alpha, hp: Hparams,
               obs: jax.Array, key):
    """Eq. 10: alpha log pi^z(z | o) - Q_lat(o, z, f), f = A(u); grads to theta and omega.

    With the published adapter Q_lat reads the scaled codes and the adapter penalties are added.

    Q_lat's params and alpha are constants here. Returns (loss, (regulariser term,
    entropy-branch log pi)); the regulariser is log pi (paper) or the prior KL estimate.
    """
    actor_params, mapper_params = actor_and_mapper
    lat = actor_latents(spec, actor_params, hp, obs, key)
    adapter_in, penalty = None, None
    if spec.published:  # the adapter codes' gradient is scaled (DLSRL's gradient_scale)
        lat = lat.replace(u=adapter_lib.scale_gradient(lat.u, spec.adapter.gradient_scale),
                          g=adapter_lib.scale_gradient(lat.g, spec.adapter.gradient_scale))
        f = adapter_features(spec, mapper_params, lat.u)
        adapter_in = latent_adapter_input(spec, lat, f, hp.lambda_inj)
        penalty = adapter_lib.penalties(spec.adapter, f, lat.u, lat.g)
    elif spec.learns_u:
        adapter_in = adapter_features(spec, mapper_params, lat.u)
    q = jnp.min(q_lat_values(spec, jax.lax.stop_gradient(q_lat_params), obs, lat.z, adapter_in), axis=0)
    reg = lat.regulariser(spec)
    alpha = jax.lax.stop_gradient(jnp.exp(log_alpha))
    loss = jnp.mean(alpha * reg - q)
    return (loss if penalty is None else loss + penalty), (reg, lat.entropy_logp(spec))


def regulariser_target(spec: AgentSpec, hp: Hparams) -> jax.Array:
    """What alpha steers the regulariser to, in alpha_loss's convention (logp + target).

    entropy: target_entropy (DSRL: 0), in the [-1, 1] units of entropy_logp; prior_kl:
    -target_kl (alpha rises while the KL estimate exceeds target_kl).
    """
    return -hp.target_kl if spec.prior_kl else hp.target_entropy


def alpha_loss(log_alpha, logp: jax.Array, target_entropy) -> jax.Array:
    """SAC temperature loss: alpha rises while entropy (-log pi) is below the target."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + target_entropy))


def _polyak(target, online, tau):
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


# ----------------------------------------------------------------------------
# One update (Algorithm 1, lines 8-14)
# ----------------------------------------------------------------------------

METRIC_NAMES = ("critic_loss", "distill_loss", "actor_loss", "alpha", "td_target_mean", "entropy",
                "latent_kl", "delta_abs")


def critic_steps(spec: AgentSpec, policy, inject_mask, params: AgentParams, opt: AgentOptStates,
                 hp: Hparams, gen_params, batch: dict, k_td, k_distill, distill: bool = True):
    """Steps 1-2 of an update: TD for the critic on stored chunks, then distillation into Q_lat.

    With an action critic (DLSRL), Q_act is trained by TD on (o, a) and Q_lat is distilled from
    the updated Q_act (Eq. 9) on the same minibatch, unless `distill` is False (DSRL's schedule
    distils after the iteration's updates instead: distill_step); without one (dsrl_sac),
    Q_lat(o, z) is trained by TD directly.
    Returns the new params and optimiser states and (critic loss, distillation loss, TD target).
    """
    obs = batch["obs"]
    # 1. TD for the critic acting on stored chunks (Q_act; Q_lat(o, z) for dsrl_sac).
    lat_next = actor_latents(spec, params.actor, hp, batch["next_obs"], k_td)
    if spec.has_action_critic and not distill:
        next_actions = generate_actions(spec, policy, gen_params, jax.lax.stop_gradient(params.mapper), hp,
                                        batch["next_obs"], lat_next, inject_mask)
        target = td_target_from(spec, params, hp, batch, lat_next, next_actions)
        c_loss, c_grads = jax.value_and_grad(lambda p: critic_loss(spec, p, batch, target))(params.q_act)
        q_act, q_act_opt = adam_step(params.q_act, c_grads, opt.q_act, hp.critic_lr)
        return (params.replace(q_act=q_act), opt.replace(q_act=q_act_opt),
                (c_loss, jnp.zeros(()), target))
    if spec.has_action_critic:
        lat_hat, f_hat = distillation_latents(spec, params, hp, obs, k_distill)
        # a' = G(o', z', lambda A(u')) and a^ = G(o, z^, lambda f^) in one generator call
        next_actions, a_hat = joint_decode(spec, policy, gen_params, params.mapper, hp, batch["next_obs"],
                                           lat_next, obs, lat_hat, inject_mask)
        target = td_target_from(spec, params, hp, batch, lat_next, next_actions)
        c_loss, c_grads = jax.value_and_grad(lambda p: critic_loss(spec, p, batch, target))(params.q_act)
        q_act, q_act_opt = adam_step(params.q_act, c_grads, opt.q_act, hp.critic_lr)
        params = params.replace(q_act=q_act)
        opt = opt.replace(q_act=q_act_opt)
        # 2. Distil the updated Q_act into Q_lat (Eq. 9), gradients to nu only.
        (d_loss, _), d_grads = jax.value_and_grad(
            lambda p: distillation_loss_from(spec, p, params.q_act, obs, lat_hat, f_hat, a_hat),
            has_aux=True)(params.q_lat)
        q_lat, q_lat_opt = adam_step(params.q_lat, d_grads, opt.q_lat, hp.critic_lr)
    else:
        target = td_target_from(spec, params, hp, batch, lat_next, None)
        c_loss, c_grads = jax.value_and_grad(lambda p: critic_loss(spec, p, batch, target))(params.q_lat)
        q_lat, q_lat_opt = adam_step(params.q_lat, c_grads, opt.q_lat, hp.critic_lr)
        d_loss = jnp.zeros(())
    params = params.replace(q_lat=q_lat)
    opt = opt.replace(q_lat=q_lat_opt)
    return params, opt, (c_loss, d_loss, target)


def distill_step(spec: AgentSpec, policy, inject_mask, params: AgentParams, opt: AgentOptStates,
                 hp: Hparams, gen_params, obs: jax.Array, key) -> tuple[AgentParams, AgentOptStates, jax.Array]:
    """One distillation step of Q_lat from Q_act (Eq. 9) on its own minibatch (DSRL's schedule).

    Returns the new params and optimiser states and the distillation loss.
    """
    lat_hat, adapter_in = distillation_latents(spec, params, hp, obs, key)
    a_hat = generate_actions(spec, policy, gen_params, jax.lax.stop_gradient(params.mapper), hp, obs,
                             lat_hat, inject_mask)
    (d_loss, _), d_grads = jax.value_and_grad(
        lambda p: distillation_loss_from(spec, p, params.q_act, obs, lat_hat, adapter_in, a_hat),
        has_aux=True)(params.q_lat)
    q_lat, q_lat_opt = adam_step(params.q_lat, d_grads, opt.q_lat, hp.critic_lr)
    return params.replace(q_lat=q_lat), opt.replace(q_lat=q_lat_opt), d_loss


def update_step(spec: AgentSpec, policy, inject_mask, params: AgentParams, opt: AgentOptStates,
                hp: Hparams, gen_params, batch: dict, key,
                actor_active=True, distill: bool = True) -> tuple[AgentParams, AgentOptStates, dict]:
    """Critic TD step, distillation step (not dsrl_sac), actor + mapper step, alpha step, targets.

    actor_active (a traced bool): False keeps the actor, mapper and alpha as they
    are (a critic warm-up: the first `actor_delay_updates` updates train the critics
    only, so the actor does not follow the gradients of a critic that has not yet
    seen a success propagate).

    Returns the new params and optimiser states, and scalar metrics.
    """
    k_td, k_distill, k_actor = jax.random.split(key, 3)
    obs = batch["obs"]

    params, opt, (c_loss, d_loss, target) = critic_steps(spec, policy, inject_mask, params, opt, hp,
                                                         gen_params, batch, k_td, k_distill, distill)

    # 3. Actor + mapper (Eq. 10), resampled latents.
    (a_loss, (reg, logp)), a_grads = jax.value_and_grad(
        lambda am: actor_loss(spec, am, params.q_lat, params.log_alpha, hp, obs, k_actor),
        has_aux=True)((params.actor, params.mapper))
    (actor, mapper), actor_opt = adam_step((params.actor, params.mapper), a_grads, opt.actor,
                                            hp.actor_lr)

    # 4. Temperature towards the target entropy.
    al_grad = jax.grad(alpha_loss)(params.log_alpha, reg, regulariser_target(spec, hp))
    log_alpha, alpha_opt = adam_step(params.log_alpha, al_grad, opt.alpha, hp.alpha_lr)

    # 5. Target networks.
    keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(actor_active, n, o), new, old)  # noqa: E731
    actor, mapper, log_alpha, actor_opt, alpha_opt = keep(
        (actor, mapper, log_alpha, actor_opt, alpha_opt),
        (params.actor, params.mapper, params.log_alpha, opt.actor, opt.alpha))
    params = params.replace(actor=actor, mapper=mapper, log_alpha=log_alpha)
    if spec.has_action_critic:
        params = params.replace(q_act_target=_polyak(params.q_act_target, params.q_act, hp.tau))
    else:
        params = params.replace(q_lat_target=_polyak(params.q_lat_target, params.q_lat, hp.tau))
    opt = opt.replace(actor=actor_opt, alpha=alpha_opt)

    delta_abs = jnp.zeros(())
    if spec.learns_u:
        lat = actor_latents(spec, params.actor, hp, obs, k_actor, deterministic=True)
        f = adapter_features(spec, params.mapper, lat.u)
        delta_abs = (jnp.mean(jnp.abs(injection_delta(spec, f, hp.lambda_inj, lat.g))) if spec.published
                     else jnp.mean(jnp.abs(hp.lambda_inj * f)))
    metrics = dict(critic_loss=c_loss, distill_loss=d_loss, actor_loss=a_loss,
                   alpha=jnp.exp(params.log_alpha), td_target_mean=jnp.mean(target),
                   entropy=-jnp.mean(logp), latent_kl=jnp.mean(reg) if spec.prior_kl else jnp.zeros(()),
                   delta_abs=delta_abs)
    return params, opt, metrics


def metrics_finite(metrics: dict) -> jax.Array:
    """True when every loss of an update is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in metrics.values()]))


UpdateFn = Callable[..., tuple[AgentParams, AgentOptStates, dict]]
