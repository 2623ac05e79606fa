"""Frozen generative base policies G_phi (diffusion and flow matching).

Public API (docs/INTERFACES.md):
  load(env_name, kind) -> FrozenPolicy      shipped checkpoints
  init_policy(key, obs_dim, action_dim=7, kind=..., **arch) -> FrozenPolicy
  FrozenPolicy.sample(params, obs, z, delta=None, inject_mask=None)
"""

from dlsrl_jax.generator.checkpoint import (
    CheckpointError,
    load,
    load_policy,
    policy_dir,
    read_metadata,
    save_policy,
)
from dlsrl_jax.generator.policy import (
    KINDS,
    FrozenPolicy,
    GeneratorConfig,
    init_policy,
    make_config,
)

__all__ = [
    "KINDS",
    "CheckpointError",
    "FrozenPolicy",
    "GeneratorConfig",
    "init_policy",
    "load",
    "load_policy",
    "make_config",
    "policy_dir",
    "read_metadata",
    "save_policy",
]
