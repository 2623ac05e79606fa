"""Pretraining recipes of the frozen base policies (behaviour cloning).

The base policies must leave room for online adaptation, as in the paper (its
Can base policy succeeds about 27%). Targets for the 200-episode evaluation
(z ~ N(0, I), no injection):
    Lift 40-70 %,  Can 15-40 %,  Square 10-35 %   (diffusion; flow similar).
The knobs, in the order to turn them: data quality ("mh": a mixture of
proficient and sloppy scripted operators, some failing, as robomimic MH),
the number of demonstrations, whether failed demonstrations are kept, and
the number of gradient steps. The values below are the starting recipe; the
success rates they gave are written into each checkpoint's metadata and into
docs/generator.md by `python -m dlsrl_jax.pretrain`.

Architecture (paper / DLSRL's configs): 4 pre-LN Transformer blocks, width
128, 4 heads, MLP ratio 4, H = N_a = 4; DDPM with 20 steps (Lift, Can) or 100
(Square, as DSRL), DDIM K = 8 at sampling; flow matching with Euler K = 10.
"""

from __future__ import annotations

import dataclasses
from typing import Any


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


# Per task: the starting recipe (same for both generators unless overridden).
RECIPES: dict[str, PretrainRecipe] = {
    # Lift is easy: on CPU, 50 MH demos (37 successful) and batch 128 entered the band after
    # 300 steps (probe: 46 % over 50 episodes).
    # On the rebuilt (slower, robosuite-like) hand the CPU probes went 2 % (300 steps),
    # 33.5 % (500), 97 % (1k), 99 % (2k): the band is crossed between 500 and 1k steps, so
    # probes come every 250 steps. Flow crosses its band between 300 (18 %) and 400 (77.5-88.5 %)
    # steps: the shipped lift_mjx_flow is the 350-step policy of this schedule (--probe-every=350
    # --steps-per-call=50; 45.0 % over 200 episodes).
    "lift_mjx": PretrainRecipe(
        episodes=50,
        steps=5_000,
        batch_size=128,
        num_train_steps=20,
        probe_first=0,
        probe_every=250,
        target_success=(0.40, 0.70),
    ),
    # Can: the GPU recipe of the shipped can_mjx_diffusion and can_mjx_flow (one NVIDIA H200,
    # four pretraining processes sharing it, MODE=pretrain of benchmarks/gpu/call_experiment.sh): 200 MH demos
    # (seed 0; 194 successful and kept), batch 256, up to 20k steps, warm-up 500, probes of 200
    # episodes at 250 (run at 300: training goes in calls of 100 steps), 500, 1k, then every 2k.
    # Diffusion entered the band at 4k steps (probes 0, 0, 0.5, 14, 37 %), flow at 2k (probes
    # 0, 0, 5.5, 21.5 %); on 200 episodes of eval_seed they got 29.5 % and 16.5 % (mean length
    # 231.3 and 262.5 / 300), about 2 min of training + probes each on the GPU. On a 2-core CPU
    # this budget takes hours (~250 ms per step at batch 256, minutes per 200-episode probe).
    # History: the earlier CPU budget (batch 64, <= 6k steps, warm-up 200, 50-episode probes)
    # gave 7.5 % / 13.0 %, below the band. On the rebuilt envs: can_mjx_diffusion (H100) kept
    # at 1k steps, 20.0 %; can_mjx_flow (2-core CPU, 2026-12-15, --probe-every=200
    # --probe-first=0 --steps-per-call=50) probed 0, 2, 10.5, 34 % at 200-800 steps and was
    # kept at 800, 35.0 % (docs/generator.md).
    "can_mjx": PretrainRecipe(
        episodes=200,
        quality="mh",
        successful_only=True,
        steps=20_000,
        batch_size=256,
        warmup_steps=500,
        num_train_steps=20,
        probe_first=250,
        probe_every=2_000,
        eval_episodes=200,
        target_success=(0.15, 0.40),
    ),
    # Square: this recipe unchanged gave the shipped square_mjx policies on the rebuilt envs
    # (one H100, 2026-12-15, two processes sharing it, --max-train-seconds=470): 300 MH demos
    # with failures kept, no NaN episode, T = 100. Flow entered the band at the 6k-step probe
    # (23 %), 23.5 % on eval_seed (mean length 351.4 / 400); diffusion was stopped by the time
    # limit at 16k steps (probe 7 %), 5.5 % on eval_seed (388.4 / 400), below the band.
    "square_mjx": PretrainRecipe(episodes=300, steps=30_000, num_train_steps=100, target_success=(0.10, 0.35)),
}

# A smoke-test budget for CPU: end to end in a few minutes, policies useless.
SMOKE_OVERRIDES: dict[str, Any] = dict(
    episodes=8, steps=200, batch_size=64, warmup_steps=20, eval_episodes=8, probe_every=100, probe_first=0
)


def recipe_for(env_name: str, **overrides) -> PretrainRecipe:
    """The recipe of `env_name` with `overrides` (ValueError on unknown env or field)."""
    if env_name not in RECIPES:
        raise ValueError(f"unknown env {env_name!r}; known envs: {sorted(RECIPES)}")
    fields = {f.name for f in dataclasses.fields(PretrainRecipe)}
    unknown = set(overrides) - fields
    if unknown:
        raise ValueError(f"unknown recipe fields {sorted(unknown)}; known: {sorted(fields)}")
    if "target_success" in overrides:
        overrides["target_success"] = tuple(overrides["target_success"])
    recipe = dataclasses.replace(RECIPES[env_name], **overrides)
    lo, hi = recipe.target_success
    if not 0.0 <= lo <= hi <= 1.0:
        raise ValueError(f"target_success={recipe.target_success} must satisfy 0 <= lo <= hi <= 1.")
    return recipe
