"""How the representation latent u reaches the frozen generator: the adapter (Eqs. 5 and 8).

Two adapters, chosen by `--adapter`:

plain (the paper's text, Eq. 8): delta = lambda_inj * f with f = A_omega(u), the same
  delta after every selected block at every denoising step; Q_lat(o, z, f) reads f.

published (the default; the authors' code, xianchaoxiu/DLSRL `official_dp_adapter.py` and
  `cfg/robomimic/dlsrl_*_transformer.yaml`): the actor outputs a control code u (16-d) and a
  gate code g (1-d) beside the noise, and

      delta = s(t) * gate(g) * tanh(feature_scale * A_omega(u))
      gate(g) = gate_max * sigmoid(gate_logit_scale * g + gate_logit_bias)
      s(t) = lambda_inj * schedule(t)   (lambda_inj is the configs' `injection_scale`)

  schedule(t) is 0 for the first `warmup` chunk transitions, then rises linearly to 1 over
  `ramp` more; t is SB3's num_timesteps, the online chunk transitions of all training envs
  together counted from the first update (the authors' code writes the initial rollouts
  straight into the replay buffer and then starts `learn()` at num_timesteps 0;
  `schedule_transitions`). So |delta| <= lambda_inj * gate_max per feature: the paper's
  lambda_inj = 0.03 is a delta of at most 0.006, and about 5e-4 at a gate code of 0. The
  actor's loss adds four penalties (on the bounded feature, the gate and both codes) and
  scales the gradient of the adapter codes by `gradient_scale`; the latent critic reads the
  delta, or the codes, scaled (`critic_input`; docs/training.md says which and why).

What the public code leaves unread (its trainer ships only as a zip) is our reading, marked
"inferred" in docs/training.md: the gate formula, that feature_scale multiplies before the
tanh, what the penalties average over, and what critic_effect_scale multiplies.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from configs.train import CRITIC_INPUTS, SCHEDULE_ORIGINS, TrainConfig

GATE_DIM = 1
_DEFAULT = TrainConfig()  # the published adapter's defaults are declared once, as TrainConfig's settings


@dataclasses.dataclass(frozen=True)
class AdapterSpec:
    """Static settings of the published adapter: TrainConfig's settings of the same meaning (configs/train.py
    declares each once; spec_from_config copies a run's), under the names of the formulas below."""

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


def gate(spec: AdapterSpec, gate_code: jax.Array) -> jax.Array:
    """gate(g) = gate_max * sigmoid(gate_logit_scale * g + gate_logit_bias), in [0, gate_max].

    g = 0 gives 0.2 sigmoid(-2.5) = 0.015; g = -1 (the initial rollouts' code) about 1e-4.
    """
    return spec.gate_max * jax.nn.sigmoid(spec.gate_logit_scale * gate_code + spec.gate_logit_bias)


def bounded_feature(spec: AdapterSpec, f: jax.Array) -> jax.Array:
    """tanh(feature_scale * f), in (-1, 1)."""
    return jnp.tanh(spec.feature_scale * f)


def schedule(spec: AdapterSpec, transitions: jax.Array) -> jax.Array:
    """0 during the warm-up, then a linear ramp to 1 over `ramp` chunk transitions (1 if ramp is 0).

    `transitions` is the schedule's t (schedule_transitions).
    """
    t = jnp.asarray(transitions, jnp.float32) - spec.warmup
    if spec.ramp <= 0:
        return jnp.where(t >= 0, 1.0, 0.0)
    return jnp.clip(t / spec.ramp, 0.0, 1.0)


def schedule_transitions(
    spec: AdapterSpec, iteration: jax.Array, num_envs: int, initial_rollout_iterations: int
) -> jax.Array:
    """The schedule's t after `iteration` vectorised chunk steps of `num_envs` training envs.

    "first_update" (the authors' code): the online chunk transitions, max(iteration - initial
    rollout iterations, 0) x num_envs, as SB3's num_timesteps counts them once `learn()` starts
    after the initial rollouts. The loop reads the iteration counter before it increments it
    when acting (dlsrl_jax/loop.py `_collector`) and after when updating, so the first online
    iteration's chunk is chosen at t = 0 and its updates see t = num_envs, as SB3's first
    action and first update do. "start": every chunk transition since step 0, the initial
    rollouts included (iteration x num_envs).
    """
    if spec.schedule_origin == "start":
        return iteration * num_envs
    return jnp.maximum(iteration - initial_rollout_iterations, 0) * num_envs


def schedule_at(spec: AdapterSpec, iteration: jax.Array, num_envs: int, initial_rollout_iterations: int) -> jax.Array:
    """schedule(t) after `iteration` vectorised chunk steps (schedule_transitions)."""
    return schedule(spec, schedule_transitions(spec, iteration, num_envs, initial_rollout_iterations))


def delta(spec: AdapterSpec, f: jax.Array, gate_code: jax.Array, runtime_scale) -> jax.Array:
    """s(t) * gate(g) * tanh(feature_scale f): (B, d_h) from f (B, d_h) and g (B, 1)."""
    return runtime_scale * gate(spec, gate_code) * bounded_feature(spec, f)


def critic_input(spec: AdapterSpec, u: jax.Array, gate_code: jax.Array, f: jax.Array, runtime_scale) -> jax.Array:
    """The adapter's part of Q_lat's input (inferred: scaled to order 1 by critic_effect_scale).

    "codes": critic_effect_scale * s(t) * [u, g] (0.6 for Lift at s = 0.03, 3 for Can): the
    codes the actor chooses, weighted by how much they can move the generator now, so they
    read as zeros while the schedule holds the adapter off. "features": critic_effect_scale
    * delta (the paper's f, in the published adapter's units).
    """
    if spec.critic_input == "codes":
        return spec.critic_effect_scale * runtime_scale * jnp.concatenate([u, gate_code], axis=-1)
    return spec.critic_effect_scale * delta(spec, f, gate_code, runtime_scale)


def critic_input_dim(spec: AdapterSpec, u_dim: int, feature_dim: int) -> int:
    return u_dim + GATE_DIM if spec.critic_input == "codes" else feature_dim


def penalties(spec: AdapterSpec, f: jax.Array, u: jax.Array, gate_code: jax.Array) -> jax.Array:
    """The actor loss's adapter penalties (means over the batch and each term's dims; inferred).

    l2 * tanh(feature_scale f)^2 + gate_l1 * gate(g) + control_l2 * u^2 + gate_code_l2 * g^2:
    each pulls its quantity towards 0, i.e. towards the frozen policy.
    """
    return (
        spec.l2 * jnp.mean(jnp.square(bounded_feature(spec, f)))
        + spec.gate_l1 * jnp.mean(gate(spec, gate_code))
        + spec.control_l2 * jnp.mean(jnp.square(u))
        + spec.gate_code_l2 * jnp.mean(jnp.square(gate_code))
    )


def scale_gradient(x: jax.Array, scale: float) -> jax.Array:
    """x in the forward pass; its gradient multiplied by `scale` in the backward pass."""
    if scale == 1.0:
        return x
    return scale * x + (1.0 - scale) * jax.lax.stop_gradient(x)
