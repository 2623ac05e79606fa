"""XLA's persistent compilation cache: where it is, and how often this process hit it.

Programs of the same shapes (an experiment's seeds, a second `train.py` run) compile
once and load from the cache after that. Hits and misses are counted from
jax.monitoring's events, so a run's phase lines can say which happened.
"""

from __future__ import annotations

import collections
import pathlib

import jax

DEFAULT_COMPILE_CACHE = pathlib.Path("~/.cache/dlsrl_jax/xla").expanduser()


def use_compile_cache(spec: str) -> pathlib.Path | None:
    """Point XLA's persistent compilation cache at `spec` ('auto', 'none' or a folder); the folder used.

    An experiment runs many programs of one shape (a method's seeds); from the second on, the
    cache saves the compilation (measured on the 2-core CPU: a Lift program's first evaluation
    took 266 s instead of 428 s). 'auto' leaves a folder already configured (the environment
    variable JAX_COMPILATION_CACHE_DIR, or the test run's) in place.
    """
    if spec == "none":
        return None
    if spec == "auto":
        current = jax.config.jax_compilation_cache_dir
        if current:
            return pathlib.Path(current)
        folder = DEFAULT_COMPILE_CACHE
    else:
        folder = pathlib.Path(spec).expanduser()
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"--compile-cache={spec}: not a folder; allowed: 'auto', 'none' or a folder")
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return folder


_CACHE_EVENTS = {"/jax/compilation_cache/cache_hits": "hits", "/jax/compilation_cache/cache_misses": "misses"}
_cache_counts: collections.Counter = collections.Counter()


def _count_cache_event(event: str, **_) -> None:
    if event in _CACHE_EVENTS:
        _cache_counts[_CACHE_EVENTS[event]] += 1


jax.monitoring.register_event_listener(_count_cache_event)


def compile_cache_use() -> tuple[int, int]:
    """(hits, misses) of the persistent compile cache in this process so far."""
    return _cache_counts["hits"], _cache_counts["misses"]


def describe_cache_since(before: tuple[int, int]) -> str:
    """'compile cache: 2 hits, 1 miss' since `before`, or that no cache is configured."""
    if not jax.config.jax_compilation_cache_dir:
        return "no compile cache"
    hits, misses = (now - then for now, then in zip(compile_cache_use(), before))
    return f"compile cache: {hits} hit{'s' * (hits != 1)}, {misses} miss{'es' * (misses != 1)}"
