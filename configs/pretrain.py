"""Pretraining recipes of the frozen base policies (behaviour cloning).

The base policies must leave room for online adaptation, as in the paper (its
Can base policy succeeds about 27%). Targets for the 200-episode evaluation
(z ~ N(0, I), no injection):
    Lift 40-70 %,  Can 15-40 %,  Square 10-35 %   (diffusion; flow similar).
The knobs, in the order to turn them: data quality ("mh": a mixture of
proficient and sloppy scripted operators, some failing, as robomimic MH),
the number of demonstrations, whether failed demonstrations are kept, and
the number of gradient steps. Each task's recipe is its entry in the task
registry (configs/tasks.py, `recipe_for`); the success rates they gave are
written into each checkpoint's metadata and into docs/generator.md by
`python -m dlsrl_jax.pretrain`.

Architecture (paper / DLSRL's configs): 4 pre-LN Transformer blocks, width
128, 4 heads, MLP ratio 4, H = N_a = 4; DDPM with 20 steps (Lift, Can) or 100
(Square, as DSRL), DDIM K = 8 at sampling; flow matching with Euler K = 10.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from configs import tasks as tasks_lib


@dataclasses.dataclass(frozen=True)
class PretrainRecipe:
    """Everything that decides one base policy; every field is a CLI flag too."""

    # Data (dlsrl_jax.data.load_or_collect)
    episodes: int = 200
    quality: str = "mh"
    data_seed: int = 0
    successful_only: bool = False  # keep failed demos (robomimic MH keeps them)
    # Optimisation (AdamW, linear warm-up then cosine decay to lr * final_lr_ratio)
    steps: int = 20_000
    batch_size: int = 256
    lr: float = 3e-4
    final_lr_ratio: float = 0.1
    warmup_steps: int = 500
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    # Generator
    num_train_steps: int = 20  # DDPM T (diffusion only)
    # Training length by target: after probe_first, 2 probe_first, 4 probe_first, ... steps
    # (up to probe_every) and then every `probe_every` steps the EMA policy is evaluated on
    # `eval_episodes` episodes (seed eval_seed + 1); training stops once the success rate is
    # inside `target_success`, and the probed policy nearest the band is kept. 0 disables.
    probe_every: int = 2_000
    probe_first: int = 250
    target_success: tuple[float, float] = (0.40, 0.70)
    # Evaluation of the frozen policy (z ~ N(0, I), no injection)
    eval_episodes: int = 200
    eval_seed: int = 12345
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# A smoke-test budget for CPU: end to end in a few minutes, policies useless.
SMOKE_OVERRIDES: dict[str, Any] = dict(
    episodes=8, steps=200, batch_size=64, warmup_steps=20, eval_episodes=8, probe_every=100, probe_first=0
)


def recipe_for(env_name: str, **overrides) -> PretrainRecipe:
    """The recipe of `env_name` (its task's, configs/tasks.py) with `overrides` (ValueError on unknown env or field)."""
    recipe = tasks_lib.task(env_name).recipe
    fields = {f.name for f in dataclasses.fields(PretrainRecipe)}
    unknown = set(overrides) - fields
    if unknown:
        raise ValueError(f"unknown recipe fields {sorted(unknown)}; known: {sorted(fields)}")
    if "target_success" in overrides:
        overrides["target_success"] = tuple(overrides["target_success"])
    recipe = PretrainRecipe(**{**recipe, **overrides})
    lo, hi = recipe.target_success
    if not 0.0 <= lo <= hi <= 1.0:
        raise ValueError(f"target_success={recipe.target_success} must satisfy 0 <= lo <= hi <= 1.")
    return recipe
