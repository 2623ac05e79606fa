"""Vectorised MuJoCo MJX ports of robomimic Lift, PickPlaceCan and NutAssemblySquare.

`make(name, **overrides)` builds an environment; `expert(name, quality)` returns
the scripted demonstrator for it.  See docs/envs.md.
"""

from __future__ import annotations

ENV_NAMES = ("lift_mjx", "can_mjx", "square_mjx")


def _env_class(name: str):
    if name == "lift_mjx":
        from envs.lift import Lift

        return Lift
    if name == "can_mjx":
        from envs.can import Can

        return Can
    if name == "square_mjx":
        from envs.square import Square

        return Square
    raise ValueError(f"unknown environment {name!r}; available: {', '.join(ENV_NAMES)}")


def make(name: str, **overrides):
    """Build the environment `name` (one of ENV_NAMES).

    Overrides: `reward` ("sparse" | "dense"), `physics` (an
    envs.scene.PhysicsOptions) or any PhysicsOptions field directly
    (`cone`, `impratio`, `iterations`, `ls_iterations`).
    """
    import dataclasses

    from envs import scene

    cls = _env_class(name)
    phys_fields = {f.name for f in dataclasses.fields(scene.PhysicsOptions)}
    allowed = {"reward", "physics"} | phys_fields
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

    return experts.make_expert(name, quality)
