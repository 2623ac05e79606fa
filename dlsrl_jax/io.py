"""What a run leaves on disk: config.json, metrics.jsonl, orbax checkpoints.

Layout of one run folder (a sweep has one per agent plus the sweep root):
  config.json            the resolved TrainConfig (+ this agent's seed/hparams)
  metrics.jsonl          one JSON row per evaluation; the first is the frozen
                         base policy at env_steps 0
  checkpoints/best/      agent parameters (actor, mapper, critics, alpha) of the
                         best evaluation so far (deployment needs actor + mapper)
  success.png            success vs env steps, the best evaluation marked (report.py)
  summary.json, .md      base, final and best with their env steps, the closing
                         line, the software and machine (run_summary.py)
The root of a run (the run folder itself for a single run, the sweep folder
for a sweep) also holds
  checkpoints/latest/    the complete stacked training state of every agent
                         (params, optimiser states, replay buffers, env states,
                         keys, counters) plus host-side progress (JSON): what
                         `--resume` continues from, exactly.
  timings.jsonl          seconds of each interval's training and evaluation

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


class UnreadableFileError(ValueError):
    """A run file that exists but cannot be read as what it should be; the message names it."""


def read_json(path: str | pathlib.Path) -> Any:
    """A JSON file; UnreadableFileError (naming the file) when it is not JSON, e.g. cut off."""
    path = pathlib.Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise UnreadableFileError(
            f"{path} is not JSON ({err.msg} at line {err.lineno}): it was cut off or edited"
        ) from None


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


def parse_row(line: str) -> dict | None:
    """One JSONL line as a row (a JSON object with an integer env_steps); None when it is not one."""
    try:
        row = json.loads(line)
    except json.JSONDecodeError:
        return None
    return row if isinstance(row, dict) and isinstance(row.get("env_steps"), int) else None


def read_rows_and_cut_tail(path: str | pathlib.Path) -> tuple[list[dict], bool]:
    """(rows, whether the last line was cut off) of a JSONL file of rows; ([], False) when it is absent.

    A process stopped while appending leaves its last line cut off: that line is left out and
    reported. Any other line that is not a row is an UnreadableFileError naming the file and line.
    """
    path = pathlib.Path(path)
    if not path.exists():
        return [], False
    lines = [(i + 1, line) for i, line in enumerate(path.read_text().splitlines()) if line.strip()]
    rows = []
    for k, (number, line) in enumerate(lines):
        row = parse_row(line)
        if row is None and k == len(lines) - 1:
            return rows, True
        if row is None:
            raise UnreadableFileError(
                f"{path}, line {number}: not a row (a JSON object with env_steps); the file was cut or edited"
            )
        rows.append(row)
    return rows, False


def read_metrics(path: str | pathlib.Path) -> list[dict]:
    """Every row of a metrics.jsonl (or timings.jsonl); UnreadableFileError naming the file and
    line for one that is not a row, the last line included."""
    rows, cut = read_rows_and_cut_tail(path)
    if cut:
        raise UnreadableFileError(f"{path}: its last line is cut off (a process stopped while writing it)")
    return rows


def write_metrics(path: str | pathlib.Path, rows: list[dict]) -> None:
    """Replace a metrics.jsonl (or timings.jsonl) with `rows`, atomically."""
    path = pathlib.Path(path)
    tmp = path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(json.dumps(to_jsonable(r), sort_keys=True) + "\n" for r in rows))
    tmp.replace(path)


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
