"""Vectorised MuJoCo MJX ports of robomimic Lift, PickPlaceCan and NutAssemblySquare.

`make(name, **overrides)` builds an environment; `expert(name, quality)` returns
the scripted demonstrator for it. Which class and expert a task name means is the
task registry's (configs/tasks.py); they are imported on first use, since the
envs pull in MuJoCo. See docs/envs.md.
"""

from __future__ import annotations

import importlib

from configs.tasks import ENV_NAMES, PHYSICS_ENGINES, task


def _named(path: str):
    """The object a registry path "module:attribute" names."""
    module, attribute = path.split(":")
    return getattr(importlib.import_module(module), attribute)


ENGINES = PHYSICS_ENGINES  # the physics engines of `make(..., engine=...)`

__all__ = ["ENGINES", "ENV_NAMES", "expert", "make"]


def make(name: str, **overrides):
    """Build the environment `name` (one of ENV_NAMES).

    Overrides: `reward` ("sparse" | "dense"), `physics` (an
    envs.scene.PhysicsOptions) or any PhysicsOptions field directly
    (`cone`, `impratio`, `iterations`, `ls_iterations`), `engine` ("mjx", the
    default, or "mujoco": MuJoCo's C engine on the host, for the CPU; see
    envs/mujoco_engine.py) and, with engine="mujoco", `threads` (host threads,
    default one per core).
    """
    import dataclasses

    from envs import scene

    cls = _named(task(name).env_class)
    phys_fields = {f.name for f in dataclasses.fields(scene.PhysicsOptions)}
    allowed = {"reward", "physics", "engine", "threads"} | phys_fields
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        raise ValueError(f"unknown override(s) {unknown} for {name}; allowed: {sorted(allowed)}")
    phys_over = {k: overrides.pop(k) for k in list(overrides) if k in phys_fields}
    if phys_over:
        base = overrides.pop("physics", None) or scene.PhysicsOptions()
        overrides["physics"] = dataclasses.replace(base, **phys_over)
    return cls(**overrides)


def expert(name: str, quality: str = "clean"):
    """Scripted policy `(state, rng) -> action` for env `name`.

    quality: "clean" (proficient operator) or "mh" (robomimic-MH-like mixture of
    proficient and sloppy operators; the operator is drawn per episode from the
    state's episode key).
    """
    from envs import experts

    return experts.make_expert(_named(task(name).expert), quality)
