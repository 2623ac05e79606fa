"""What a run leaves on disk: config.json, metrics.jsonl, orbax checkpoints.

Layout of one run folder (a sweep has one per agent plus the sweep root):
  config.json            the resolved TrainConfig (+ this agent's seed/hparams)
  metrics.jsonl          one JSON row per evaluation; the first is the frozen
                         base policy at env_steps 0
  checkpoints/best/      agent parameters (actor, mapper, critics, alpha) of the
                         best evaluation so far (deployment needs actor + mapper)
  success.png            success vs env steps (report.py)
The root of a run (the run folder itself for a single run, the sweep folder
for a sweep) also holds
  checkpoints/latest/    the complete stacked training state of every agent
                         (params, optimiser states, replay buffers, env states,
                         keys, counters) plus host-side progress (JSON): what
                         `--resume` continues from, exactly.

`latest` is replaced atomically: the new checkpoint is written beside it and
renamed into place, so an interrupted save never leaves no checkpoint.
"""

from __future__ import annotations

import json
import pathlib
import shutil
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp


def to_jsonable(x: Any) -> Any:
    """Metadata and metrics as plain JSON types (numpy / jax scalars and arrays, paths)."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (np.ndarray, jax.Array)):
        return np.asarray(x).tolist()
    if isinstance(x, pathlib.Path):
        return str(x)
    return x


def write_json(path: str | pathlib.Path, obj: Any) -> None:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(to_jsonable(obj), indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def read_json(path: str | pathlib.Path) -> Any:
    return json.loads(pathlib.Path(path).read_text())


# ----------------------------------------------------------------------------
# metrics.jsonl
# ----------------------------------------------------------------------------


def append_metrics(path: str | pathlib.Path, row: dict) -> None:
    """Append one row (flushed at once, so an interrupted run keeps every row written)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        f.write(json.dumps(to_jsonable(row), sort_keys=True) + "\n")
        f.flush()


def read_metrics(path: str | pathlib.Path) -> list[dict]:
    path = pathlib.Path(path)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def truncate_metrics(path: str | pathlib.Path, max_env_steps: int) -> list[dict]:
    """Keep the rows with env_steps <= max_env_steps (rows written after the checkpoint go)."""
    rows = [r for r in read_metrics(path) if r["env_steps"] <= max_env_steps]
    path = pathlib.Path(path)
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    tmp.replace(path)
    return rows


# ----------------------------------------------------------------------------
# orbax checkpoints
# ----------------------------------------------------------------------------


def _pack(tree: Any) -> dict[str, Any]:
    """Leaves by flat index, without the zero-size ones (orbax cannot store those;
    mjx.Data has some, e.g. `act` of a model without actuator activations)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if np.size(x) > 0}


def _unpack(like: Any, packed: dict[str, Any]) -> Any:
    leaves, treedef = jax.tree.flatten(like)
    out = [packed[str(i)] if np.size(x) > 0 else jnp.zeros(np.shape(x), x.dtype) for i, x in enumerate(leaves)]
    return jax.tree.unflatten(treedef, out)


def _save_composite(path: pathlib.Path, tree: Any, meta: dict) -> None:
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        ckpt.save(
            path,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_pack(tree)), meta=ocp.args.JsonSave(to_jsonable(meta))
            ),
            force=True,
        )


def save_replacing(path: str | pathlib.Path, tree: Any, meta: dict) -> pathlib.Path:
    """Write `tree` + JSON `meta` to `path`, replacing an older checkpoint atomically."""
    path = pathlib.Path(path).resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    new = path.with_name(path.name + ".new")
    old = path.with_name(path.name + ".old")
    for p in (new, old):
        if p.exists():
            shutil.rmtree(p)
    _save_composite(new, tree, meta)
    if path.exists():
        path.rename(old)
    new.rename(path)
    if old.exists():
        shutil.rmtree(old)
    return path


def checkpoint_exists(path: str | pathlib.Path) -> bool:
    path = pathlib.Path(path)
    return path.is_dir() or path.with_name(path.name + ".old").is_dir()


def read_checkpoint_meta(path: str | pathlib.Path) -> dict:
    path = _existing(pathlib.Path(path).resolve())
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        return ckpt.restore(path, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]


def restore(path: str | pathlib.Path, like: Any) -> tuple[Any, dict]:
    """(tree, meta) from `path`; `like` is a pytree of arrays (or ShapeDtypeStructs) to match."""
    path = _existing(pathlib.Path(path).resolve())
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _pack(like))
    with ocp.Checkpointer(ocp.CompositeCheckpointHandler()) as ckpt:
        out = ckpt.restore(
            path, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore())
        )
    # Re-create the arrays as ordinary (uncommitted) device arrays, like the ones the
    # compiled programs return; committed arrays would make jit compile a second time.
    packed = {k: jnp.asarray(np.asarray(v)) for k, v in out["state"].items()}
    return _unpack(like, packed), out["meta"]


def _existing(path: pathlib.Path) -> pathlib.Path:
    """`path`, or its `.old` sibling when a save was interrupted between the two renames."""
    if path.is_dir():
        return path
    old = path.with_name(path.name + ".old")
    if old.is_dir():
        return old
    raise FileNotFoundError(f"no checkpoint at {path}")
