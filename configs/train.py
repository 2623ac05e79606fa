"""TrainConfig: every setting of an online-adaptation run, resolved and validated.

Resolution order for each field: the command line, else the algorithm's preset
(jsrl, dppo: presets.ALGO_PRESETS), else the preset (cpu/gpu, configs/presets.py),
else the task (configs/tasks.py), else the default below (DSRL's / DLSRL's / the
baseline paper's published value where one exists).

Float hyperparameters listed in FLOAT_HPARAMS are not baked into the compiled
program: they travel as a pytree argument (dlsrl_jax.agent.Hparams), so a sweep
vmaps over them (`--sweep lambda_inj=0,0.03,0.06,0.09`).

`matmul_dtype` is static (compiled in): the compute precision of the generator's
and the agents' matmuls, "float32" (default, both presets) or "bfloat16"
(dlsrl_jax/precision.py, docs/generator.md "Matmul precision").
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from configs import presets as presets_lib
from configs import tasks as tasks_lib
from dlsrl_jax.adapter import ADAPTERS, CRITIC_INPUTS, AdapterSpec
from dlsrl_jax.precision import MATMUL_DTYPES

ALGOS = ("dlsrl", "dsrl", "dlsrl_rep", "dsrl_sac", "base", "jsrl", "dppo")
# The algorithms with a u branch (representation latent, mapper, injection; Eqs. 5 and 8).
INJECTING_ALGOS = ("dlsrl", "dlsrl_rep")
GENERATORS = ("diffusion", "flow")
EVAL_MODES = ("sample", "mean")
LATENT_REGULARISERS = ("entropy", "prior_kl")
TD_REGULARISERS = ("soft", "none")
MAPPER_BOUNDS = ("none", "tanh")

# name -> (allowed closed range, help). These are the sweepable floats.
FLOAT_HPARAMS: dict[str, tuple[tuple[float, float], str]] = {
    "lambda_inj": ((0.0, 1.0), "injection scale: the published adapter's injection_scale (delta = s(t) * "
                   "gate * tanh(feature_scale f), s(t) = lambda_inj * schedule; DLSRL's configs: 0.03), or "
                   "the plain adapter's delta = lambda_inj * f (Eq. 8; the paper's best 0.06)"),
    "actor_lr": ((1e-7, 1.0), "Adam learning rate of actor + mapper"),
    "critic_lr": ((1e-7, 1.0), "Adam learning rate of Q_act and Q_lat"),
    "alpha_lr": ((0.0, 1.0), "Adam learning rate of log alpha (0 keeps alpha fixed at init_alpha)"),
    "tau": ((0.0, 1.0), "Polyak rate of the target critics"),
    "discount": ((0.0, 1.0), "discount gamma: once per chunk (--discount-mode=chunk, DSRL) or gamma^k for a "
                 "chunk of k executed steps (step)"),
    "init_alpha": ((1e-8, 1e3), "initial entropy coefficient alpha"),
    "target_entropy": ((-1e4, 1e4), "target entropy of the learned noise branch (DSRL: 0)"),
    "noise_magnitude": ((1e-3, 10.0), "bound of the actor's noise latent: z in [-m, m]^(H x d_a)"),
    "reward_shift": ((-10.0, 10.0), "added to the env reward per executed step (DSRL: sparse - 1)"),
    "target_kl": ((0.0, 1e4), "target KL(pi^z || N(0, I)) in nats, with latent_regulariser=prior_kl"),
    "distill_actor_fraction": ((0.0, 1.0), "share of each distillation batch whose z^ comes from the "
                               "actor instead of N(0, I) (paper: 0)"),
    "inj_ramp_updates": ((0.0, 1e8), "updates over which the injection scale rises linearly from 0 to "
                         "lambda_inj, counted from the actor's first update (0: no ramp, Eq. 8 as "
                         "written; DLSRL's public Can runs ramp)"),
}

# Settings that follow the authors' code (DSRL-NA, ajwagen/dsrl; DLSRL's published adapter,
# xianchaoxiu/DLSRL), each keeping the earlier behaviour as an option (docs/training.md, "Faithful
# to the authors' code"): name -> (type, allowed (a closed range, or the choices), help). Static
# (compiled in). The adapter settings take their task's value (configs/tasks.py) unless set.
PUBLISHED_SETTINGS: dict[str, tuple[type, tuple, str]] = {
    "adapter": (str, ADAPTERS, "how u reaches the generator: 'published' (the authors' code: a gate "
                "code, delta = s(t) * gate * tanh(feature_scale f), penalties) or 'plain' (Eq. 8: delta = "
                "lambda_inj * f); dlsrl and dlsrl_rep only"),
    "latent_critic_input": (str, CRITIC_INPUTS, "published adapter: what Q_lat reads of it: 'features' "
                            "(critic_effect_scale * delta) or 'codes' (critic_effect_scale * s(t) * [u, g])"),
    "episode_end": (str, ("time_limit", "success"), "training episodes: 'time_limit' (robomimic for DSRL: "
                    "success does not end an episode, each step pays its own success reward, the time limit "
                    "is terminal) or 'success' (the first success ends it, terminal; the time limit "
                    "bootstraps); evaluation episodes always end at the first success"),
    "obs_normalization": (str, ("minmax", "none"), "what the actor and critics read: observations min-max "
                          "normalised to [-1, 1] by the demonstrations' range (DSRL, shipped with the base "
                          "policy) or raw ('none'); the generator keeps its own normaliser"),
    "discount_mode": (str, ("chunk", "step"), "'chunk': gamma once per chunk transition (DSRL's learner sees a "
                      "chunk as one step); 'step': gamma^k for k executed steps"),
    "distill_schedule": (str, ("after_updates", "per_update"), "'after_updates': --distill-steps "
                         "distillation steps on fresh minibatches after each iteration's updates (DSRL); "
                         "'per_update': one inside each update, on its TD minibatch"),
    "distill_steps": (int, (1, 10_000), "distillation steps per vectorised env step with "
                      "--distill-schedule=after_updates (DSRL: 10)"),
    "distill_pairing": (str, ("paired", "min"), "Q_lat head i regresses on Q_act head i ('paired', DSRL) or "
                        "every head on the min over Q_act's heads ('min')"),
    "log_std_min": (float, (-100.0, 0.0), "lower clamp of the actor's log std (DSRL: -20)"),
    "initial_noise_clip": (float, (0.0, 100.0), "the initial random rollouts' z ~ N(0, I) clipped to "
                           "[-c, c] (DLSRL: 1.5); 0: not clipped (DSRL)"),
    "gate_max": (float, (0.0, 100.0), "published adapter: gate(g) = gate_max * sigmoid(gate_logit_scale g "
                 "+ gate_logit_bias)"),
    "gate_logit_scale": (float, (0.0, 1000.0), "published adapter: the gate's logit scale"),
    "gate_logit_bias": (float, (-1000.0, 1000.0), "published adapter: the gate's logit bias (a gate code "
                        "of 0 gives gate_max * sigmoid(bias))"),
    "feature_scale": (float, (0.0, 1000.0), "published adapter: f is bounded as tanh(feature_scale f)"),
    "feature_init_std": (float, (0.0, 1.0), "published adapter: std of the mapper's output-layer init"),
    "control_log_std_init": (float, (-20.0, 2.0), "published adapter: the control and gate codes' initial "
                             "log std (added to the actor's output)"),
    "critic_effect_scale": (float, (0.0, 1e5), "published adapter: multiplies the adapter's part of Q_lat's "
                            "input (DLSRL: Lift 20, Can 100)"),
    "adapter_l2": (float, (0.0, 1e4), "published adapter: actor-loss penalty on tanh(feature_scale f)^2"),
    "adapter_gate_l1": (float, (0.0, 1e4), "published adapter: actor-loss penalty on the gate"),
    "control_code_l2": (float, (0.0, 1e4), "published adapter: actor-loss penalty on u^2"),
    "gate_code_l2": (float, (0.0, 1e4), "published adapter: actor-loss penalty on the gate code^2"),
    "adapter_gradient_scale": (float, (0.0, 100.0), "published adapter: scales the gradient reaching the "
                               "actor through the adapter codes"),
    "adapter_warmup": (int, (0, 10**10), "published adapter: chunk transitions (all training envs) with s(t) "
                       "= 0"),
    "adapter_ramp": (int, (0, 10**10), "published adapter: chunk transitions over which s(t) then rises "
                     "linearly to lambda_inj"),
}
# What these settings were before they followed the authors' code: a saved config without a field
# reads it at this value (TrainConfig.from_json), and a run's identity leaves it out at this value,
# so earlier runs keep resuming and reporting as what they were.
LEGACY_VALUES: dict[str, object] = {
    "adapter": "plain", "latent_critic_input": "codes", "episode_end": "success", "obs_normalization": "none", "discount_mode": "step",
    "distill_schedule": "per_update", "distill_pairing": "min", "log_std_min": -5.0, "initial_noise_clip": 0.0,
}
# The adapter settings a task sets (configs/tasks.py TaskDefaults.adapter).
TASK_ADAPTER_FIELDS = ("critic_effect_scale", "adapter_l2", "adapter_gate_l1", "control_code_l2", "gate_code_l2",
                       "adapter_gradient_scale", "adapter_warmup", "adapter_ramp")

# Settings of the baselines (--algo=jsrl, --algo=dppo; docs/training.md): name -> (type, allowed
# closed range, help). They are static (compiled into the program, not sweepable); the other
# algorithms ignore them. Defaults (TrainConfig below) are the papers' values where they give one.
ALGO_SETTINGS: dict[str, tuple[type, tuple[float, float], str]] = {
    "jsrl_stages": (int, (1, 1000), "JSRL curriculum stages n: the guide's steps h go from h_0 down to "
                    "0 in n equal steps"),
    "jsrl_tolerance": (float, (0.0, 1.0), "JSRL: a stage ends once the recent training success rate "
                       "reaches this fraction of the previous stage's"),
    "jsrl_window": (int, (1, 100_000), "JSRL: finished training episodes of the current stage that make "
                    "its recent success rate (a sliding window; a stage lasts at least this many)"),
    "jsrl_start_steps": (int, (0, 1_000_000), "JSRL h_0, the guide's steps at stage 0; 0 = the guide's "
                         "mean training episode length over the initial iterations (where it acts alone)"),
    "dppo_ft_steps": (int, (1, 1000), "DPPO K': the last K' DDPM denoising steps are fine-tuned, the "
                      "earlier ones stay the base policy's"),
    "dppo_rollout_steps": (int, (1, 1_000_000), "DPPO: vectorised chunk steps per collection round "
                           "(DPPO's n_steps); the round's num_envs x this transitions are its data"),
    "dppo_epochs": (int, (1, 1000), "DPPO: epochs of minibatch (--batch-size) updates per round"),
    "dppo_microbatch": (int, (0, 1 << 16), "DPPO: each minibatch's gradients are averaged over chunks "
                        "of this many transitions (the same update, the memory of one chunk); 0 = the "
                        "whole minibatch in one pass; must divide --batch-size"),
    "dppo_gae_lambda": (float, (0.0, 1.0), "DPPO: GAE lambda at the env-step (chunk) level"),
    "dppo_gamma_denoising": (float, (0.0, 1.0), "DPPO: discount of the denoising steps inside one env "
                             "step (the advantage of step k is scaled by this^(K'-1-k))"),
    "dppo_clip": (float, (0.0, 1.0), "DPPO: PPO ratio clip of the last denoising step"),
    "dppo_clip_base": (float, (0.0, 1.0), "DPPO: PPO ratio clip of the first fine-tuned denoising step "
                       "(exponential in between, see --dppo-clip-rate)"),
    "dppo_clip_rate": (float, (0.0, 100.0), "DPPO: rate of the exponential from --dppo-clip-base to "
                       "--dppo-clip over the fine-tuned steps"),
    "dppo_min_std": (float, (1e-6, 10.0), "DPPO: floor of every denoising step's std, for sampling and "
                     "for the log-probabilities"),
    "dppo_noise_clip": (float, (0.1, 100.0), "DPPO: sampled denoising noise clipped at this many std"),
    "dppo_target_kl": (float, (0.0, 1e4), "DPPO: a round's updates stop once a minibatch's approximate "
                       "KL exceeds this; 0 = never"),
}


_ADAPTER = AdapterSpec()


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A fully resolved run configuration (what config.json holds)."""

    env: str = "lift_mjx"
    algo: str = "dlsrl"
    generator: str = "diffusion"
    preset: str = "cpu"
    seed: int = 0
    seeds: int = 1
    steps: int = 80_000  # env (control) steps, initial random rollouts included
    num_envs: int = 16
    utd: int = 2  # gradient steps per vectorised chunk step
    batch_size: int = 64
    buffer_size: int = 100_000
    initial_random_iterations: int = 60  # vectorised chunk steps with z ~ N(0, I), no injection
    hidden_width: int = 256  # actor, Q_act, Q_lat MLP width
    hidden_layers: int = 2
    mapper_width: int = 128
    mapper_shared_tokens: bool = True  # one residual shared by the N_a action tokens (DLSRL config)
    mapper_bound: str = "none"  # the paper's f = A_omega(u); "tanh" bounds f to [-1, 1]
    u_dim: int = 16  # d_u, representation latent
    actor_delay_updates: int = 0  # critic-only updates before actor, mapper and alpha move (paper: 0)
    critic_ensemble: int = 2
    inject_blocks: str = "all"  # "all" or comma separated block indices
    sample_steps: int = 0  # generator K (DDIM / Euler steps); 0 = the policy's own
    policy_path: str | None = None  # a base-policy checkpoint; None = the shipped one
    eval_every: int = 10_000  # env steps between evaluations
    eval_episodes: int = 100  # reporting episodes per evaluation (the paper: 100)
    selection_episodes: int = 100  # selection episodes per evaluation (checkpoints/best, tuning); 0: none
    eval_seed: int = 0  # the evaluation episodes' seed (dlsrl_jax/episodes.py), apart from `seed`
    latent_regulariser: str = "entropy"  # alpha's term on z: "entropy" (paper) or "prior_kl"
    # "soft" (SAC, DSRL): the TD target subtracts alpha times that term at o'; "none": it
    # regularises the actor only, so the critic's values stay on the task reward's scale
    td_regulariser: str = "soft"
    eval_mode: str = "sample"  # "sample": latents drawn from the actor; "mean": its squashed means
    # Compute precision of the matmuls of the generator's Transformer and the agents' MLPs
    # (actor, mapper, critics; DPPO's value MLP stays float32): "float32" or "bfloat16"
    # (bf16 operands, float32 results, params and everything else float32).
    matmul_dtype: str = "float32"
    out: str | None = None
    resume: bool = False
    checkpoints: bool = True
    sweep: tuple[tuple[str, tuple[float, ...]], ...] = ()
    # float hyperparameters (FLOAT_HPARAMS); paper / DSRL values
    lambda_inj: float = 0.03  # DLSRL's injection_scale (Lift, Can, Square)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    tau: float = 0.005
    discount: float = 0.99
    init_alpha: float = 1.0
    target_entropy: float = 0.0
    noise_magnitude: float = 1.0  # DSRL-NA acts in the tiled [-1, 1] action box
    reward_shift: float = -1.0
    distill_actor_fraction: float = 0.0
    target_kl: float = 5.0
    inj_ramp_updates: float = 0.0
    # the authors' code (PUBLISHED_SETTINGS; LEGACY_VALUES are the earlier behaviour)
    adapter: str = "published"
    latent_critic_input: str = "features"
    episode_end: str = "time_limit"
    obs_normalization: str = "minmax"
    discount_mode: str = "chunk"
    distill_schedule: str = "after_updates"
    distill_steps: int = 10
    distill_pairing: str = "paired"
    log_std_min: float = -20.0
    initial_noise_clip: float = 1.5
    # the published adapter (dlsrl_jax/adapter.py's defaults, DLSRL's Lift / Square values;
    # resolve() takes the task's)
    gate_max: float = _ADAPTER.gate_max
    gate_logit_scale: float = _ADAPTER.gate_logit_scale
    gate_logit_bias: float = _ADAPTER.gate_logit_bias
    feature_scale: float = _ADAPTER.feature_scale
    feature_init_std: float = _ADAPTER.feature_init_std
    control_log_std_init: float = _ADAPTER.control_log_std_init
    critic_effect_scale: float = _ADAPTER.critic_effect_scale
    adapter_l2: float = _ADAPTER.l2
    adapter_gate_l1: float = _ADAPTER.gate_l1
    control_code_l2: float = _ADAPTER.control_l2
    gate_code_l2: float = _ADAPTER.gate_code_l2
    adapter_gradient_scale: float = _ADAPTER.gradient_scale
    adapter_warmup: int = _ADAPTER.warmup
    adapter_ramp: int = _ADAPTER.ramp
    # baselines (ALGO_SETTINGS): JSRL's curriculum (our choices; the paper gives none) and DPPO's
    # robomimic settings (irom-princeton/dppo's configs)
    jsrl_stages: int = 10
    jsrl_tolerance: float = 0.9
    jsrl_window: int = 100
    jsrl_start_steps: int = 0
    dppo_ft_steps: int = 10
    dppo_rollout_steps: int = 300
    dppo_epochs: int = 10
    dppo_microbatch: int = 0
    dppo_gae_lambda: float = 0.95
    dppo_gamma_denoising: float = 0.99
    dppo_clip: float = 0.01
    dppo_clip_base: float = 0.001
    dppo_clip_rate: float = 3.0
    dppo_min_std: float = 0.1
    dppo_noise_clip: float = 3.0
    dppo_target_kl: float = 1.0

    # ---- derived quantities (static shapes of the compiled program) ----
    def chunk_env_steps(self, horizon: int) -> int:
        """Env steps of one vectorised iteration."""
        return self.num_envs * horizon

    def iterations_per_interval(self, horizon: int) -> int:
        """Iterations between two evaluations (eval_every rounded up to whole iterations)."""
        return max(1, math.ceil(self.eval_every / self.chunk_env_steps(horizon)))

    def num_intervals(self, horizon: int) -> int:
        """Evaluation intervals of the run (steps rounded up to whole intervals)."""
        per = self.iterations_per_interval(horizon) * self.chunk_env_steps(horizon)
        return max(1, math.ceil(self.steps / per))

    def float_hparams(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in FLOAT_HPARAMS}

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["sweep"] = {name: list(vals) for name, vals in self.sweep}
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> "TrainConfig":
        d = dict(d)
        d["sweep"] = tuple((k, tuple(float(x) for x in v)) for k, v in d.get("sweep", {}).items())
        d = {**LEGACY_VALUES, **d}  # a config saved before a setting existed ran its earlier behaviour
        known = {f.name for f in dataclasses.fields(TrainConfig)}
        return TrainConfig(**{k: v for k, v in d.items() if k in known})


def parse_inject_blocks(spec: str, num_blocks: int | None = None) -> tuple[int, ...] | None:
    """`all` -> None (every block); `0,2` -> (0, 2). ValueError on anything else."""
    spec = spec.strip().lower()
    if spec == "all":
        return None
    try:
        blocks = tuple(sorted({int(s) for s in spec.split(",") if s.strip()}))
    except ValueError:
        raise ValueError(f"--inject-blocks={spec!r}: expected 'all' or comma separated block "
                         "indices such as '0,1,2,3'") from None
    if not blocks:
        raise ValueError("--inject-blocks is empty; use 'all' or indices such as '0,3'")
    if min(blocks) < 0 or (num_blocks is not None and max(blocks) >= num_blocks):
        raise ValueError(f"--inject-blocks={spec!r}: indices must be in [0, {num_blocks})"
                         if num_blocks is not None else
                         f"--inject-blocks={spec!r}: indices must be >= 0")
    return blocks


def parse_sweep(specs: list[str] | tuple[str, ...]) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """['lambda_inj=0,0.03'] -> (('lambda_inj', (0.0, 0.03)),). Clear errors otherwise."""
    out = []
    seen = set()
    for spec in specs:
        if "=" not in spec:
            raise ValueError(f"--sweep {spec!r}: expected NAME=V1,V2,... with NAME one of "
                             f"{sorted(FLOAT_HPARAMS)}")
        name, values = spec.split("=", 1)
        name = name.strip().replace("-", "_")
        if name not in FLOAT_HPARAMS:
            raise ValueError(f"--sweep {spec!r}: {name!r} is not a sweepable float hyperparameter; "
                             f"sweepable: {sorted(FLOAT_HPARAMS)}")
        if name in seen:
            raise ValueError(f"--sweep names {name!r} twice")
        seen.add(name)
        try:
            vals = tuple(float(v) for v in values.split(",") if v.strip())
        except ValueError:
            raise ValueError(f"--sweep {spec!r}: values must be numbers separated by commas") from None
        if not vals:
            raise ValueError(f"--sweep {spec!r}: no values")
        out.append((name, vals))
    return tuple(out)


def _check_range(name: str, value, lo, hi, what: str = ""):
    if not (lo <= value <= hi) or (isinstance(value, float) and math.isnan(value)):
        raise ValueError(f"{name}={value!r} is out of range: allowed [{lo}, {hi}]{what}")


# string fields with a fixed set of values: (field, name in the error, allowed values)
_CHOICE_FIELDS = (
    ("generator", "generator", GENERATORS), ("latent_regulariser", "latent regulariser", LATENT_REGULARISERS),
    ("td_regulariser", "TD regulariser", TD_REGULARISERS), ("mapper_bound", "mapper bound", MAPPER_BOUNDS),
    ("matmul_dtype", "matmul dtype", MATMUL_DTYPES), ("eval_mode", "eval mode", EVAL_MODES),
)


def validate(cfg: TrainConfig) -> TrainConfig:
    """Raise ValueError naming the bad field and what is allowed; return cfg."""
    if cfg.env not in tasks_lib.TASKS:
        raise ValueError(f"unknown env {cfg.env!r}; known envs: {sorted(tasks_lib.TASKS)}")
    if cfg.algo not in ALGOS:
        raise ValueError(f"unknown algo {cfg.algo!r}; known algos: {list(ALGOS)}")
    for field, label, allowed in _CHOICE_FIELDS:
        if getattr(cfg, field) not in allowed:
            raise ValueError(f"unknown {label} {getattr(cfg, field)!r}; allowed: {list(allowed)}")
    if not isinstance(cfg.mapper_shared_tokens, bool):
        raise ValueError(f"mapper_shared_tokens={cfg.mapper_shared_tokens!r} must be True or False")
    if cfg.preset not in presets_lib.PRESET_NAMES:
        raise ValueError(f"unknown preset {cfg.preset!r}; allowed: {list(presets_lib.PRESET_NAMES)} or auto")
    ints = {
        "seed": (0, 2**31 - 1), "seeds": (1, 4096), "steps": (1, 10**10), "num_envs": (1, 1 << 16),
        "utd": (0, 10_000), "batch_size": (1, 1 << 16), "buffer_size": (1, 1 << 26),
        "initial_random_iterations": (0, 10**8), "hidden_width": (1, 1 << 15),
        "hidden_layers": (1, 16), "mapper_width": (1, 1 << 15), "u_dim": (1, 4096),
        "critic_ensemble": (1, 16), "actor_delay_updates": (0, 10**9), "sample_steps": (0, 1000), "eval_every": (1, 10**10), "eval_episodes": (1, 100_000),
        "selection_episodes": (0, 100_000), "eval_seed": (0, 2**31 - 1),
    }
    for name, (lo, hi) in ints.items():
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{name}={v!r} must be an integer in [{lo}, {hi}]")
        _check_range(name, v, lo, hi)
    for name, ((lo, hi), _) in FLOAT_HPARAMS.items():
        v = getattr(cfg, name)
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ValueError(f"{name}={v!r} must be a number in [{lo}, {hi}]")
        _check_range(name, float(v), lo, hi)
    for name, vals in cfg.sweep:
        (lo, hi), _ = FLOAT_HPARAMS[name]
        for v in vals:
            _check_range(f"--sweep {name}", v, lo, hi)
    parse_inject_blocks(cfg.inject_blocks)
    validate_table(cfg, PUBLISHED_SETTINGS)
    validate_algo_settings(cfg)
    if cfg.buffer_size < cfg.num_envs:
        raise ValueError(f"buffer_size={cfg.buffer_size} must hold at least one iteration "
                         f"(num_envs={cfg.num_envs})")
    if cfg.algo == "base" and cfg.sweep:
        raise ValueError("--algo=base evaluates the frozen policy only; --sweep has nothing to sweep")
    return cfg


def validate_table(cfg: TrainConfig, table: dict[str, tuple[type, tuple, str]]) -> None:
    """Each field of a (type, allowed, help) table: one of its choices, or a number in its range."""
    for name, (kind, allowed, _) in table.items():
        v = getattr(cfg, name)
        if kind is str:
            if v not in allowed:
                raise ValueError(f"{name}={v!r} is not allowed; allowed: {list(allowed)}")
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind is int and not isinstance(v, int)):
            raise ValueError(f"{name}={v!r} must be {'an integer' if kind is int else 'a number'} in "
                             f"[{allowed[0]}, {allowed[1]}]")
        _check_range(name, v, *allowed)


def validate_algo_settings(cfg: TrainConfig) -> None:
    """The baselines' settings: ranges, and what DPPO needs of the rest of the config."""
    validate_table(cfg, ALGO_SETTINGS)
    if cfg.algo != "dppo":
        return
    if cfg.generator != "diffusion":
        raise ValueError(f"--algo=dppo fine-tunes a diffusion policy through its stochastic DDPM denoising "
                         f"steps (DPPO); the {cfg.generator} policy has none: use --generator=diffusion")
    if cfg.num_envs * cfg.dppo_rollout_steps < cfg.batch_size:
        raise ValueError(f"batch_size={cfg.batch_size} is more than one DPPO round holds (num_envs x "
                         f"dppo_rollout_steps = {cfg.num_envs * cfg.dppo_rollout_steps}); allowed: at most that")
    if cfg.dppo_microbatch and cfg.batch_size % cfg.dppo_microbatch:
        raise ValueError(f"dppo_microbatch={cfg.dppo_microbatch} must divide batch_size={cfg.batch_size} "
                         "(equal chunks give the minibatch's mean gradient); allowed: 0 or a divisor")
    if cfg.dppo_clip_base > cfg.dppo_clip:
        raise ValueError(f"dppo_clip_base={cfg.dppo_clip_base} must be <= dppo_clip={cfg.dppo_clip} (the "
                         "earlier denoising steps get the smaller clip)")


def resolve(env: str, preset: str = "auto", preset_values: dict | None = None, **overrides) -> TrainConfig:
    """Build a validated TrainConfig: overrides > algorithm preset > preset > task > defaults.

    The algorithm preset (presets.ALGO_PRESETS, for jsrl and dppo) replaces some of the scale
    preset's values, e.g. DPPO's own batch and env counts.

    `overrides` holds only what the user set (None values are ignored); `preset_values` change the
    preset itself (below the algorithm preset): how the experiments' cpu_plain scale runs the
    earlier cpu preset.
    """
    if env not in tasks_lib.TASKS:
        raise ValueError(f"unknown env {env!r}; known envs: {sorted(tasks_lib.TASKS)}")
    if preset == "auto":
        preset = presets_lib.auto_preset()
    if preset not in presets_lib.PRESETS:
        raise ValueError(f"unknown preset {preset!r}; allowed: {list(presets_lib.PRESET_NAMES)} or auto")
    task = tasks_lib.TASKS[env]
    values: dict[str, Any] = {"env": env, "preset": preset, "discount": task.discount, **task.adapter}
    algo_preset = presets_lib.ALGO_PRESETS.get(overrides.get("algo") or TrainConfig.algo, {})
    for name, v in {**presets_lib.PRESETS[preset], **(preset_values or {}), **algo_preset.get(preset, {})}.items():
        values[name] = getattr(task, name) if v == "task" else v
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for name, v in overrides.items():
        if name not in known:
            raise ValueError(f"unknown setting {name!r}; known: {sorted(known)}")
        if v is not None:
            values[name] = v
    _scale_adapter_schedule(values, task, overrides)
    return validate(TrainConfig(**values))


def _scale_adapter_schedule(values: dict[str, Any], task, overrides: dict) -> None:
    """The published warm-up and ramp, scaled by this run's initial-rollout transitions.

    DLSRL's values count transitions of a run with the published initial rollouts (1,501
    iterations x 50 envs); a run with fewer (the cpu preset's 240 x 4) gets them scaled by the
    ratio, so the adapter comes on at the same point relative to the start of learning. The
    published rollouts give the published values; a value set by the caller is kept.
    """
    initial = values.get("initial_random_iterations", TrainConfig.initial_random_iterations)
    envs = values.get("num_envs", TrainConfig.num_envs)
    ratio = initial * envs / (task.initial_random_iterations * tasks_lib.PUBLISHED_NUM_ENVS)
    for name in ("adapter_warmup", "adapter_ramp"):
        if overrides.get(name) is None and ratio != 1.0:
            values[name] = int(round(values[name] * ratio))
