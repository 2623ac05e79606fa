"""Orbax checkpoints of frozen base policies, and `load(env_name, kind)`.

A checkpoint directory holds two orbax items:
  params    {"net": transformer params in bfloat16 (EMA weights),
             "normalizer": statistics in float32}
  metadata  JSON: format version, the GeneratorConfig, and free-form
            provenance (data file + its metadata, training recipe, eval
            results).
bfloat16 storage keeps the six shipped policies small (about 1.6 MB each);
`load_policy` casts everything back to float32.
"""

from __future__ import annotations

import json
import pathlib

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp

from configs import tasks as tasks_lib
from dlsrl_jax import obs_range as obs_range_lib
from dlsrl_jax.generator.policy import KINDS, FrozenPolicy, GeneratorConfig
from dlsrl_jax.generator.transformer import init_transformer
from dlsrl_jax.io import to_jsonable

FORMAT_VERSION = 1
POLICIES_DIR = pathlib.Path(__file__).resolve().parent.parent / "policies"


class CheckpointError(RuntimeError):
    """A base-policy checkpoint is missing or unreadable."""


def policy_dir(env_name: str, kind: str, root: str | pathlib.Path | None = None) -> pathlib.Path:
    """Where the checkpoint of <env_name>_<kind> lives (shipped ones by default)."""
    root = POLICIES_DIR if root is None else pathlib.Path(root)
    return (root / f"{env_name}_{kind}").resolve()


def regenerate_command(env_name: str, kind: str) -> str:
    return f"python -m dlsrl_jax.pretrain --env={env_name} --generator={kind}"


def save_policy(policy: FrozenPolicy, path: str | pathlib.Path) -> pathlib.Path:
    """Write `policy` (net in bfloat16, normaliser in float32) to `path`, replacing it."""
    path = pathlib.Path(path).resolve()
    tree = {
        "net": jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.bfloat16), policy.params["net"]),
        "normalizer": jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), policy.params["normalizer"]),
    }
    meta = {
        "format_version": FORMAT_VERSION,
        "config": policy.config.to_dict(),
        "metadata": to_jsonable(policy.metadata),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as checkpointer:
        checkpointer.save(
            path,
            args=ocp.args.Composite(params=ocp.args.StandardSave(tree), metadata=ocp.args.JsonSave(meta)),
            force=True,
        )
    return path


def _abstract_params(config: GeneratorConfig):
    """Shapes/dtypes of the stored tree, placed on this process's default device."""
    sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    net_shapes = jax.eval_shape(lambda: init_transformer(jax.random.PRNGKey(0), config.net))
    net = jax.tree_util.tree_map(lambda s: jax.ShapeDtypeStruct(s.shape, jnp.bfloat16, sharding=sharding), net_shapes)
    obs_dim, action_dim = config.net.obs_dim, config.net.action_dim
    vec = lambda n: jax.ShapeDtypeStruct((n,), jnp.float32, sharding=sharding)  # noqa: E731
    stats = {
        "obs_mean": vec(obs_dim),
        "obs_std": vec(obs_dim),
        "action_center": vec(action_dim),
        "action_half_range": vec(action_dim),
    }
    return {"net": net, "normalizer": stats}


def load_policy(path: str | pathlib.Path, *, regenerate: str | None = None) -> FrozenPolicy:
    """Read a checkpoint written by `save_policy`; all params as float32.

    Raises CheckpointError naming the path (and `regenerate`, the command that
    rebuilds it) when the directory is missing or unreadable.
    """
    path = pathlib.Path(path).resolve()
    hint = f" Regenerate it with: {regenerate}" if regenerate else ""
    if not path.is_dir():
        raise CheckpointError(f"No base-policy checkpoint at {path}.{hint}")
    try:
        with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as checkpointer:
            meta = checkpointer.restore(path, args=ocp.args.Composite(metadata=ocp.args.JsonRestore()))["metadata"]
            if meta.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
            config = GeneratorConfig.from_dict(meta["config"])
            tree = checkpointer.restore(
                path, args=ocp.args.Composite(params=ocp.args.StandardRestore(_abstract_params(config)))
            )["params"]
    except CheckpointError:
        raise
    except Exception as err:  # orbax/tensorstore raise many types on corrupt data
        raise CheckpointError(
            f"The base-policy checkpoint at {path} is corrupted or unreadable ({type(err).__name__}: {err}).{hint}"
        ) from err
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), tree)
    leaves = jax.tree_util.tree_leaves(params)
    if not all(bool(jnp.all(jnp.isfinite(x))) for x in leaves):
        raise CheckpointError(f"The base-policy checkpoint at {path} holds NaN/inf values.{hint}")
    metadata = dict(meta.get("metadata", {}))
    obs_range = obs_range_lib.read(path)
    if obs_range is not None:  # the agents' observation normaliser (dlsrl_jax/obs_range.py)
        metadata["agent_obs_range"] = obs_range
    return FrozenPolicy(params=params, config=config, metadata=metadata)


def load(env_name: str, kind: str, root: str | pathlib.Path | None = None) -> FrozenPolicy:
    """The shipped frozen base policy for `env_name` ("lift_mjx", ...) and `kind`."""
    tasks_lib.task(env_name)  # a ValueError naming the known tasks
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r} is not one of {KINDS}.")
    return load_policy(policy_dir(env_name, kind, root), regenerate=regenerate_command(env_name, kind))


def read_metadata(path: str | pathlib.Path) -> dict:
    """The JSON metadata of a checkpoint, without loading its arrays."""
    path = pathlib.Path(path).resolve()
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as checkpointer:
        return json.loads(
            json.dumps(checkpointer.restore(path, args=ocp.args.Composite(metadata=ocp.args.JsonRestore()))["metadata"])
        )
