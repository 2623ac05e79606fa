"""What a DLSRL-family agent is: AgentSpec (algorithm, shapes, widths) and AdapterSpec, from a run's config.

Both are static (hashable, compiled in); every function of the family takes the AgentSpec
first. The published adapter's settings (AdapterSpec, `AgentSpec.adapter`) keep the names of
its formulas (injection.py); TrainConfig declares each of them once (configs/train.py).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from configs.train import CRITIC_INPUTS, INJECTING_ALGOS, SCHEDULE_ORIGINS, TrainConfig
from dlsrl_jax import obs_range as obs_range_lib
from dlsrl_jax import precision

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
