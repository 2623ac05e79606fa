"""Whether a run may start or continue in a folder, and what it continues from.

A run folder is only worth its numbers if its files agree with one another:
metrics.jsonl must hold the base policy's row and one row per evaluation up to
the step `checkpoints/latest` holds, or a resumed run would report a curve with
holes, a wrong base or a `checkpoints/best` that is not the best row. So before
anything is compiled, a resume reads config.json, the checkpoint's progress and
every agent's rows, and

- repairs what an interrupted run leaves: rows past the checkpoint (written by
  an interval the checkpoint does not hold) and a last line cut off mid-write go,
  and are written again when that interval runs again;
- refuses everything else (a row missing, the base row missing, a file deleted
  or damaged, a checkpoint that cannot be read) with one RunFolderError naming the
  file and saying what to do.

A run stopped before its first checkpoint (Ctrl-C while the first interval
compiles, say) continues from the start of training: every agent's base row is
kept, or the base policy is evaluated again when not every agent has one.
"""

from __future__ import annotations

import pathlib

from dlsrl_jax import io as io_lib

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"


class RunFolderError(ValueError):
    """A run folder that cannot be used as asked; the message names the file and what to do."""


class ResumeMismatchError(RunFolderError):
    """--resume of a run folder made with other settings."""


def start_again(out_dir: pathlib.Path) -> str:
    """What to do when a run folder's record is lost: the words every refusal ends with."""
    return f"restore the file from a copy, or start the run again (delete {out_dir} or choose another --out)"


def _holds(out_dir: pathlib.Path, metrics: list[pathlib.Path], latest: pathlib.Path) -> list[str]:
    """The run files a folder holds, by name (config.json, metrics.jsonl, checkpoints/latest)."""
    found = [CONFIG_FILE] if (out_dir / CONFIG_FILE).exists() else []
    found += [METRICS_FILE] if any(m.exists() for m in metrics) else []
    return found + (["checkpoints/latest"] if io_lib.checkpoint_exists(latest) else [])


def check_fresh(out_dir: pathlib.Path, metrics: list[pathlib.Path], latest: pathlib.Path) -> None:
    """A run that does not resume starts only in a folder without a run's files, so that it
    overwrites no one's config.json, metrics or checkpoints."""
    found = _holds(out_dir, metrics, latest)
    if found:
        raise FileExistsError(
            f"{out_dir} already holds a run ({', '.join(found)}); pass --resume to continue it or choose another --out"
        )


def saved_config(out_dir: pathlib.Path, metrics: list[pathlib.Path], latest: pathlib.Path) -> dict:
    """The config.json of the run to resume in `out_dir`; RunFolderError when there is none or it
    is not a run's."""
    path = out_dir / CONFIG_FILE
    if not path.exists():
        if _holds(out_dir, metrics, latest):
            raise RunFolderError(f"--resume: {path} is missing, so the run's settings are lost; {start_again(out_dir)}")
        where = "does not exist" if not out_dir.exists() else "holds no run (no config.json)"
        raise RunFolderError(f"--resume: {out_dir} {where}; to start a run there, leave out --resume")
    try:
        saved = io_lib.read_json(path)
    except io_lib.UnreadableFileError as err:
        raise RunFolderError(f"--resume: {err}; {start_again(out_dir)}") from None
    if not isinstance(saved, dict) or "identity" not in saved:
        raise RunFolderError(
            f"--resume: {path} is not the config of a train.py run (no 'identity'); choose another --out"
        )
    return saved


def checkpoint_meta(latest: pathlib.Path, out_dir: pathlib.Path) -> dict:
    """checkpoints/latest's progress (intervals_done, env_steps, best, wall_time)."""
    try:
        meta = io_lib.read_checkpoint_meta(latest)
        return {k: meta[k] for k in ("intervals_done", "env_steps", "best", "wall_time")}
    except Exception as err:  # orbax and tensorstore raise many kinds; each means the same here
        raise RunFolderError(_damaged_checkpoint(latest, out_dir, err)) from None


def restore_checkpoint(latest: pathlib.Path, like, out_dir: pathlib.Path):
    """(state, meta) of checkpoints/latest; RunFolderError when a file of it is missing or damaged."""
    try:
        return io_lib.restore(latest, like)
    except Exception as err:  # orbax and tensorstore raise many kinds; each means the same here
        raise RunFolderError(_damaged_checkpoint(latest, out_dir, err)) from None


def _damaged_checkpoint(latest: pathlib.Path, out_dir: pathlib.Path, err: Exception) -> str:
    first = (str(err).strip().splitlines() or [type(err).__name__])[0]
    first = first.split(" [tensorstore_spec")[0].split(" See full TensorStore details")[0]
    return (
        f"--resume: {latest} cannot be read, a file of it is missing or damaged ({first[:200]}); "
        f"start the run again (delete {out_dir} or choose another --out)"
    )


def _rows(path: pathlib.Path, out_dir: pathlib.Path) -> tuple[list[dict], bool]:
    """An agent's rows and whether its last line was cut off; RunFolderError for any other damage."""
    try:
        return io_lib.read_rows_and_cut_tail(path)
    except io_lib.UnreadableFileError as err:
        raise RunFolderError(f"--resume: {err}; {start_again(out_dir)}") from None


def rows_at_checkpoint(path: pathlib.Path, meta: dict, out_dir: pathlib.Path) -> list[dict]:
    """An agent's metrics rows that the checkpoint's state has made: the base row, then one per
    interval it holds. Rows past the checkpoint (and a cut-off last line) are left out; a missing
    file, a missing base row, a missing or repeated row is a RunFolderError."""
    if not path.exists():
        raise RunFolderError(
            f"--resume: {path} is missing, so the run's earlier evaluations are lost; {start_again(out_dir)}"
        )
    done, intervals = int(meta["env_steps"]), int(meta["intervals_done"])
    rows, cut = _rows(path, out_dir)
    rows = [r for r in rows if r["env_steps"] <= done]
    if not rows or rows[0].get("policy") != "base" or rows[0]["env_steps"] != 0:
        raise RunFolderError(
            f"--resume: {path} lacks its first row, the base policy's evaluation at 0 env steps; {start_again(out_dir)}"
        )
    expected = [done * (k + 1) // intervals for k in range(intervals)]
    found = [r["env_steps"] for r in rows[1:]]
    if found != expected:
        raise RunFolderError(
            f"--resume: {path} does not match checkpoints/latest, which holds {intervals} evaluations up to "
            f"{done:,} env steps: {_row_differences(expected, found)}{' (its last line is cut off)' if cut else ''}; "
            f"{start_again(out_dir)}"
        )
    return rows


def _row_differences(expected: list[int], found: list[int]) -> str:
    """What the rows after the base row lack or repeat, in env steps."""
    missing = [s for s in expected if s not in found]
    repeated = sorted({s for s in found if found.count(s) > 1})
    parts = [f"no row at env steps {missing}"] if missing else []
    parts += [f"rows repeated at env steps {repeated}"] if repeated else []
    return "; ".join(parts) or f"rows at env steps {found} instead of {expected}"


def rows_before_first_checkpoint(path: pathlib.Path, out_dir: pathlib.Path) -> list[dict]:
    """An agent's rows in a folder without checkpoints/latest: its base row, or none (cut off or
    not yet written). Later rows cannot be continued from: RunFolderError."""
    rows, _ = _rows(path, out_dir)
    if len(rows) > 1 or (rows and rows[0].get("policy") != "base"):
        raise RunFolderError(
            f"--resume: {path} holds evaluations after the base policy's, but there is no checkpoints/latest "
            "to continue from (a run with --no-checkpoints cannot be resumed); start the run again "
            f"(delete {out_dir} or choose another --out)"
        )
    return rows


def timings_up_to(path: pathlib.Path, env_steps: int) -> list[dict]:
    """timings.jsonl's rows of the intervals up to `env_steps`, leaving out any line that is not a
    row: it is informational, so damage to it stops no run."""
    if not path.exists():
        return []
    rows = [io_lib.parse_row(line) for line in path.read_text().splitlines() if line.strip()]
    return [r for r in rows if r is not None and r["env_steps"] <= env_steps]
