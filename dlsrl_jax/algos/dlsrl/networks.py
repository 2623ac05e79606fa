"""What a DLSRL-family agent is (AgentSpec, AdapterSpec) and its networks: actor, mapper, critics.

AgentSpec (algorithm, shapes, widths) and AdapterSpec come from a run's config
(spec_from_config). Both are static (hashable, compiled in); every function of the family
takes the AgentSpec first. The published adapter's settings (AdapterSpec, `AgentSpec.adapter`)
keep the names of its formulas (injection.py); TrainConfig declares each of them once
(configs/train.py).

The networks, the actor pi_theta (theta), the mapper A_omega (omega) and the critic ensembles
Q_act (psi) and Q_lat (nu), are the MLPs of algos/common.py (LayerNorm + Tanh after every
hidden layer, DSRL's); a critic ensemble is E such MLPs with their params stacked on axis 0
and applied by vmap. `init_agent` makes one agent's params and Adam states.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from configs.train import CRITIC_INPUTS, INJECTING_ALGOS, SCHEDULE_ORIGINS, TrainConfig
from dlsrl_jax import obs_range as obs_range_lib
from dlsrl_jax import precision
from dlsrl_jax.algos.common import MLP, adam_init
from dlsrl_jax.algos.hparams import Hparams

# ----------------------------------------------------------------------------
# What an agent is: AgentSpec and AdapterSpec, from a run's config
# ----------------------------------------------------------------------------

GATE_DIM = 1  # the published adapter's gate code g
_DEFAULT = TrainConfig()  # the published adapter's defaults are declared once, as TrainConfig's settings


@dataclasses.dataclass(frozen=True)
class AdapterSpec:
    """Static settings of the published adapter (injection.py), named as its formulas name them.

    Each is a TrainConfig setting (configs/train.py declares it once, with its default):
    adapter_spec_from_config copies a run's values.
    """

    gate_max: float = _DEFAULT.gate_max
    gate_logit_scale: float = _DEFAULT.gate_logit_scale
    gate_logit_bias: float = _DEFAULT.gate_logit_bias
    feature_scale: float = _DEFAULT.feature_scale
    feature_init_std: float = _DEFAULT.feature_init_std
    control_log_std_init: float = _DEFAULT.control_log_std_init
    critic_effect_scale: float = _DEFAULT.critic_effect_scale
    l2: float = _DEFAULT.adapter_l2  # on tanh(feature_scale f)^2
    gate_l1: float = _DEFAULT.adapter_gate_l1  # on gate(g)
    control_l2: float = _DEFAULT.control_code_l2  # on u^2
    gate_code_l2: float = _DEFAULT.gate_code_l2  # on g^2
    gradient_scale: float = _DEFAULT.adapter_gradient_scale
    warmup: int = _DEFAULT.adapter_warmup  # chunk transitions of all training envs (schedule_transitions)
    ramp: int = _DEFAULT.adapter_ramp
    critic_input: str = _DEFAULT.latent_critic_input  # what Q_lat reads of the adapter (CRITIC_INPUTS)
    schedule_origin: str = _DEFAULT.adapter_schedule_origin  # where the schedule's count starts (SCHEDULE_ORIGINS)

    def __post_init__(self):
        for name, allowed in (("critic_input", CRITIC_INPUTS), ("schedule_origin", SCHEDULE_ORIGINS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"AdapterSpec {name}={getattr(self, name)!r} is not allowed; allowed: {list(allowed)}")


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
    per_token_features: bool = False
    mapper_bound: str = "none"  # "none" (paper): f = A_omega(u); "tanh": f = tanh(A_omega(u))
    critic_ensemble: int = 2
    batch_size: int = 64
    latent_regulariser: str = "entropy"  # "entropy" (paper) or "prior_kl" (KL to N(0, I))
    td_regulariser: str = "soft"  # "soft": the TD target subtracts alpha x the regulariser; "none": not
    matmul_dtype: str = "float32"  # compute precision of the MLPs' matmuls (configs.train.MATMUL_DTYPES)
    # The published adapter's settings; None: the plain adapter delta = lambda_inj f (Eq. 8)
    adapter: AdapterSpec | None = None
    # The injection schedule's clock (injection.scheduled_scale): the published schedule counts
    # chunk transitions of `num_envs` envs after the initial rollouts, the plain ramp updates after
    # the actor's delay
    num_envs: int = 1
    initial_rollout_iterations: int = 0
    actor_delay_updates: int = 0
    # The actor's and critics' observation normaliser (min-max to [-1, 1]); None: raw observations
    obs_low: tuple[float, ...] | None = None
    obs_high: tuple[float, ...] | None = None
    discount_per_chunk: bool = False  # DSRL: gamma once per chunk; False: gamma^k for k executed steps
    distill_paired: bool = False  # DSRL: Q_lat head i regresses on Q_act head i; False: on the min
    log_std_min: float = -5.0  # lower clamp of the actor's log std (DSRL: -20)
    # DSRL's schedule: this many distillation steps, each on a fresh minibatch, after each
    # iteration's critic and actor updates; 0: one per update, on its TD minibatch
    distill_steps_after: int = 0
    distill_batched: bool = False  # the distill_steps_after steps' decodes in one call (update.py)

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
        return GATE_DIM if self.published else 0

    @property
    def f_size(self) -> int:
        """Size of the compact adapter feature the mapper outputs."""
        tokens = self.num_action_tokens if self.per_token_features else 1
        return tokens * self.token_width


def spec_from_config(cfg: TrainConfig, policy) -> AgentSpec:
    """The AgentSpec of `cfg.algo` on the frozen `policy` (its shapes) with the run's settings."""
    return AgentSpec(
        algo=cfg.algo,
        obs_dim=policy.obs_dim,
        horizon=policy.horizon,
        action_dim=policy.action_dim,
        num_action_tokens=policy.num_action_tokens,
        token_width=policy.width,
        u_dim=cfg.u_dim,
        hidden_width=cfg.hidden_width,
        hidden_layers=cfg.hidden_layers,
        mapper_width=cfg.mapper_width,
        per_token_features=cfg.per_token_features,
        mapper_bound=cfg.mapper_bound,
        critic_ensemble=cfg.critic_ensemble,
        batch_size=cfg.batch_size,
        latent_regulariser=cfg.latent_regulariser,
        td_regulariser=cfg.td_regulariser,
        matmul_dtype=cfg.matmul_dtype,
        adapter=adapter_spec_from_config(cfg),
        num_envs=cfg.num_envs,
        initial_rollout_iterations=cfg.initial_rollout_iterations,
        actor_delay_updates=cfg.actor_delay_updates,
        **obs_bounds_from(cfg, policy),
        discount_per_chunk=cfg.discount_mode == "chunk",
        distill_paired=cfg.distill_pairing == "paired",
        log_std_min=float(cfg.log_std_min),
        distill_steps_after=cfg.distill_steps if cfg.distill_schedule == "after_updates" else 0,
        distill_batched=cfg.distill_decode == "batched",
    )


def adapter_spec_from_config(cfg: TrainConfig) -> AdapterSpec | None:
    """The published adapter's static settings, or None for the plain adapter."""
    if cfg.adapter != "published":
        return None
    return AdapterSpec(
        gate_max=cfg.gate_max,
        gate_logit_scale=cfg.gate_logit_scale,
        gate_logit_bias=cfg.gate_logit_bias,
        feature_scale=cfg.feature_scale,
        feature_init_std=cfg.feature_init_std,
        control_log_std_init=cfg.control_log_std_init,
        critic_effect_scale=cfg.critic_effect_scale,
        l2=cfg.adapter_l2,
        gate_l1=cfg.adapter_gate_l1,
        control_l2=cfg.control_code_l2,
        gate_code_l2=cfg.gate_code_l2,
        gradient_scale=cfg.adapter_gradient_scale,
        warmup=cfg.adapter_warmup,
        ramp=cfg.adapter_ramp,
        critic_input=cfg.latent_critic_input,
        schedule_origin=cfg.adapter_schedule_origin,
    )


def obs_bounds_from(cfg: TrainConfig, policy) -> dict:
    """{obs_low, obs_high} of the agents' normaliser, shipped with the base policy (dlsrl_jax/obs_range.py)."""
    if cfg.obs_normalization == "none":
        return {}
    found = getattr(policy, "metadata", {}).get("agent_obs_range")
    if found is None:
        raise ValueError(
            "--obs-normalization=minmax needs the base policy's agent_obs_range.json (the "
            "demonstrations' per-feature range; make it with python -m dlsrl_jax.pretrain.agent_obs_range), "
            "and this policy has none; or pass --obs-normalization=none"
        )
    if len(found["low"]) != policy.obs_dim or len(found["high"]) != policy.obs_dim:
        raise ValueError(f"agent_obs_range.json has {len(found['low'])} features, the policy reads {policy.obs_dim}")
    return dict(obs_low=tuple(float(v) for v in found["low"]), obs_high=tuple(float(v) for v in found["high"]))


def agent_obs(spec: AgentSpec, obs: jax.Array) -> jax.Array:
    """What the actor and critics read of an observation: min-max normalised, or raw."""
    if spec.obs_low is None:
        return obs
    low, high = jnp.asarray(spec.obs_low, jnp.float32), jnp.asarray(spec.obs_high, jnp.float32)
    return obs_range_lib.normalise(low, high, obs)


# ----------------------------------------------------------------------------
# The networks: actor, mapper, critic ensembles; the agent's params and Adam states
# ----------------------------------------------------------------------------


def actor_net(spec: AgentSpec) -> MLP:
    """pi_theta's MLP (Eq. 4): mean and log std of every learned latent branch, (z, u, gate code).

    Zero head: at initialisation every mean and log-std output is exactly 0, so the actor
    starts at the base policy's noise (ScaledTanhNormal.from_head's offset). A head of std
    1e-2 already shifted each z dimension by ~0.3 state-dependently (KL ~2 nats from
    N(0, I)), which cost the Lift base policy 16 of its 46 points before any update.
    """
    out = 2 * (spec.z_size * spec.learns_z + spec.u_dim * spec.learns_u + spec.gate_size)
    return MLP(spec.hidden_width, spec.hidden_layers, out, out_init_std=0.0, matmul_dtype=spec.matmul_dtype)


def actor_apply(spec: AgentSpec, actor_params, obs: jax.Array) -> jax.Array:
    """The actor's raw head (B, actor_net's out_dim) on the observations it reads (agent_obs)."""
    return actor_net(spec).apply(actor_params, agent_obs(spec, obs))


def mapper_net(spec: AgentSpec) -> MLP:
    """A_omega (Eq. 5): u -> f (f_size), its last layer small so that f ~ 0 at initialisation.

    Std 1e-3 (DLSRL's config). The published adapter's mapper has one hidden layer of
    `hidden_dim` (DLSRL's 128) and its own init std, the plain one two hidden layers.
    """
    if spec.published:
        return MLP(
            spec.mapper_width,
            1,
            spec.f_size,
            out_init_std=spec.adapter.feature_init_std,
            matmul_dtype=spec.matmul_dtype,
        )
    return MLP(spec.mapper_width, 2, spec.f_size, out_init_std=1e-3, matmul_dtype=spec.matmul_dtype)


def critic_net(spec: AgentSpec) -> MLP:
    """One critic head: (o, a) or (o, z, adapter input) -> scalar."""
    return MLP(spec.hidden_width, spec.hidden_layers, 1, matmul_dtype=spec.matmul_dtype)


def latent_adapter_dim(spec: AgentSpec) -> int:
    """Width of the adapter's part of Q_lat's input (injection.latent_adapter_input): f or the published
    adapter's delta (f_size), or its codes [u, g]."""
    if spec.published and spec.adapter.critic_input == "codes":
        return spec.u_dim + GATE_DIM
    return spec.f_size


def latent_critic_in_dim(spec: AgentSpec) -> int:
    return spec.obs_dim + spec.z_size + (latent_adapter_dim(spec) if spec.learns_u else 0)


def action_critic_in_dim(spec: AgentSpec) -> int:
    return spec.obs_dim + spec.z_size  # a has the shape of z: (H, d_a)


def ensemble_init(net: MLP, key, in_dim: int, n: int):
    """Params of n independent heads, stacked on axis 0 (one key each, split from `key`)."""
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k: net.init(k, jnp.zeros((1, in_dim))))(keys)


def ensemble_apply(net: MLP, params, x: jax.Array) -> jax.Array:
    """(E, B) values of an ensemble whose params are stacked on axis 0."""
    return jax.vmap(lambda p: net.apply(p, x)[..., 0])(params)


def q_act_values(spec: AgentSpec, params, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """Q_act(o, a) for every ensemble member: (E, B)."""
    b = obs.shape[0]
    chex.assert_shape(actions, (b,) + spec.z_shape)
    x = jnp.concatenate([agent_obs(spec, obs), actions.reshape(b, -1)], axis=-1)
    return ensemble_apply(critic_net(spec), params, x)


def q_lat_values(spec: AgentSpec, params, obs: jax.Array, z: jax.Array, adapter_in: jax.Array | None) -> jax.Array:
    """Q_lat(o, z, .) for every ensemble member: (E, B).

    adapter_in (injection.latent_adapter_input): the mapper output f (plain adapter, Eq. 9's
    Q_lat(o, z, f)), or the published adapter's scaled codes (or delta); None without u.
    """
    b = obs.shape[0]
    chex.assert_shape(z, (b,) + spec.z_shape)
    parts = [agent_obs(spec, obs), z.reshape(b, -1)]
    if spec.learns_u:
        chex.assert_shape(adapter_in, (b, latent_adapter_dim(spec)))
        parts.append(adapter_in)
    return ensemble_apply(critic_net(spec), params, jnp.concatenate(parts, axis=-1))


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


def init_agent(spec: AgentSpec, key, hp: Hparams) -> tuple[AgentParams, AgentOptStates]:
    """Fresh parameters and Adam states for one agent; targets start as copies of their critics."""
    k_actor, k_mapper, k_qa, k_ql = jax.random.split(key, 4)
    log_alpha = jnp.log(hp.init_alpha).astype(jnp.float32)
    if not spec.learns:
        params = AgentParams(None, None, None, None, None, None, log_alpha)
        return params, AgentOptStates(None, None, None, None)
    actor = actor_net(spec).init(k_actor, jnp.zeros((1, spec.obs_dim)))
    mapper = mapper_net(spec).init(k_mapper, jnp.zeros((1, spec.u_dim))) if spec.learns_u else None
    e = spec.critic_ensemble
    q_act = ensemble_init(critic_net(spec), k_qa, action_critic_in_dim(spec), e) if spec.has_action_critic else None
    q_lat = ensemble_init(critic_net(spec), k_ql, latent_critic_in_dim(spec), e)
    params = AgentParams(
        actor=actor,
        mapper=mapper,
        q_act=q_act,
        q_act_target=q_act,
        q_lat=q_lat,
        q_lat_target=None if spec.has_action_critic else q_lat,
        log_alpha=log_alpha,
    )
    opt = AgentOptStates(
        actor=adam_init((actor, mapper)),
        q_act=None if q_act is None else adam_init(q_act),
        q_lat=adam_init(q_lat),
        alpha=adam_init(log_alpha),
    )
    return params, opt
