"""The family's networks: actor (theta), mapper (omega), critic ensembles Q_act (psi) and Q_lat (nu).

All are the MLPs of algos/common.py (LayerNorm + Tanh after every hidden layer, DSRL's);
a critic ensemble is E such MLPs with their params stacked on axis 0 and applied by vmap.
`init_agent` makes one agent's params and Adam states.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from dlsrl_jax.algos.common import MLP, adam_init
from dlsrl_jax.algos.dlsrl.spec import GATE_DIM, AgentSpec, agent_obs
from dlsrl_jax.algos.hparams import Hparams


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
