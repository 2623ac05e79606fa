"""Per-task defaults of online adaptation (DSRL's robomimic settings, REFERENCE.md s.3).

Units: `initial_random_iterations` counts *vectorised chunk steps* (one chunk of
H actions in every training env), the unit DSRL's configs use (1501 for Lift
and Can, 2001 for Square). `utd` is gradient steps per vectorised chunk step
(30 Lift, 20 Can/Square in DSRL). The episode horizon comes from the env itself
(`max_episode_steps`: 300 / 300 / 400); it is repeated here only so that the CLI
can explain defaults without building an env.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class TaskDefaults:
    """What differs between the robomimic tasks at paper / DSRL scale."""

    max_episode_steps: int
    discount: float
    utd: int
    initial_random_iterations: int
    steps: int  # total env (control) steps of a default GPU run


TASKS: dict[str, TaskDefaults] = {
    "lift_mjx": TaskDefaults(max_episode_steps=300, discount=0.99, utd=30,
                             initial_random_iterations=1501, steps=1_000_000),
    "can_mjx": TaskDefaults(max_episode_steps=300, discount=0.99, utd=20,
                            initial_random_iterations=1501, steps=2_000_000),
    "square_mjx": TaskDefaults(max_episode_steps=400, discount=0.999, utd=20,
                               initial_random_iterations=2001, steps=3_000_000),
}


def task_defaults(env_name: str) -> TaskDefaults:
    """Defaults for `env_name`; ValueError listing the known tasks otherwise."""
    if env_name not in TASKS:
        raise ValueError(f"unknown env {env_name!r}; known envs: {sorted(TASKS)}")
    return TASKS[env_name]
