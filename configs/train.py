"""TrainConfig: every setting of an online-adaptation run, declared once, resolved and validated.

Each field is declared with `setting(...)` (configs/settings.py): default, type (the
annotation), allowed range or choices, help, CLI flag and whether it is a sweepable
float. train.py derives its flags from these declarations, `validate` checks each field
against its own, and the tables other modules read (FLOAT_HPARAMS, PUBLISHED_SETTINGS,
ALGO_SETTINGS, LEGACY_VALUES, TASK_ADAPTER_FIELDS) are views of them.

Resolution order for each field: the command line, else the algorithm's preset
(jsrl, dppo: presets.ALGO_PRESETS), else the preset (cpu/gpu, configs/presets.py),
else the task (configs/tasks.py), else the default below (DSRL's / DLSRL's / the
baseline paper's published value where one exists).

The sweepable floats (FLOAT_HPARAMS) are not baked into the compiled program: they
travel as a pytree argument (dlsrl_jax.algos.hparams.Hparams), so a sweep vmaps over them
(`--sweep lambda_inj=0,0.03,0.06,0.09`). Everything else is static (compiled in), e.g.
`matmul_dtype`, the compute precision of the generator's and the agents' matmuls
(dlsrl_jax/precision.py, docs/generator.md "Matmul precision").

The JSRL and DPPO settings are nested in their own frozen dataclasses (JsrlConfig, DppoConfig),
read as `cfg.jsrl.stages`, `cfg.dppo.ft_steps`. Everywhere a setting has a name (the CLI flags,
validation errors, `resolve`'s overrides and the presets, the tables below, saved config.json
files and run identities) they keep their flat names `jsrl_stages`, `dppo_ft_steps`
(configs/settings.py `nested`); `settings_lib.replace(cfg, jsrl_stages=5)` changes one of them.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

from configs import presets as presets_lib
from configs import settings as settings_lib
from configs import tasks as tasks_lib
from configs.settings import setting

ALGOS = ("dlsrl", "dsrl", "dlsrl_rep", "dsrl_sac", "base", "jsrl", "dppo")
# The algorithms with a u branch (representation latent, mapper, injection; Eqs. 5 and 8).
INJECTING_ALGOS = ("dlsrl", "dlsrl_rep")
GENERATORS = ("diffusion", "flow")
EVAL_MODES = ("sample", "mean")
LATENT_REGULARISERS = ("entropy", "prior_kl")
TD_REGULARISERS = ("soft", "none")
MAPPER_BOUNDS = ("none", "tanh")
# Compute precisions of the matmuls (`matmul_dtype`; dlsrl_jax/precision.py).
MATMUL_DTYPES = ("float32", "bfloat16")
# How u reaches the generator (`adapter`; dlsrl_jax/algos/dlsrl/injection.py).
ADAPTERS = ("published", "plain")
# What Q_lat reads of the published adapter (`latent_critic_input`): "codes" (the authors' code:
# the 45 latent numbers, the adapter's 17 scaled by critic_effect_scale * s(t)) or "features" (the
# paper's Q_lat(o, z, f): with the published adapter the delta itself, scaled by critic_effect_scale).
CRITIC_INPUTS = ("codes", "features")
# Where the published schedule's t starts counting (`adapter_schedule_origin`): "first_update" (the
# authors' code: online chunk transitions, SB3's num_timesteps after the initial rollouts) or "start"
# (every chunk transition from step 0, the initial rollouts included: the earlier reading, kept for
# the runs made with it).
SCHEDULE_ORIGINS = ("first_update", "start")
_PUBLISHED = "published adapter: "


def _check_path(name: str, value) -> None:
    """A path is a string (or os.PathLike), or None for the default place."""
    if value is not None and not isinstance(value, (str, os.PathLike)):
        raise ValueError(f"{name}={value!r} must be a path (a string) or None")


def _check_sweep(name: str, grid) -> None:
    """Every value of a --sweep grid within its hyperparameter's range, and each value once."""
    for hp, vals in grid:
        if hp not in FLOAT_HPARAMS:
            raise ValueError(
                f"--sweep {hp!r} is not a sweepable float hyperparameter; sweepable: {sorted(FLOAT_HPARAMS)}"
            )
        (lo, hi), _ = FLOAT_HPARAMS[hp]
        for v in vals:
            settings_lib.check_range(f"--sweep {hp}", v, lo, hi)
        _check_distinct(hp, vals)


def _check_distinct(hp: str, vals) -> None:
    """ValueError for a sweep value given twice: its two agents (one setting, one seed) would write
    one folder, each metrics row twice."""
    seen = set()
    for v in vals:
        if float(v) in seen:
            raise ValueError(f"--sweep {hp}: the value {v!r} is given twice; give each value once")
        seen.add(float(v))


def _float(default: float, lo: float, hi: float, help: str, **kw) -> Any:
    """A sweepable float hyperparameter: not compiled in, it travels as dlsrl_jax.algos.hparams.Hparams."""
    return setting(default, range=(lo, hi), help=help, sweepable=True, **kw)


@dataclasses.dataclass(frozen=True)
class JsrlConfig:
    """JSRL's curriculum (--algo=jsrl; TrainConfig.jsrl): our choices, the paper gives none.

    Static (compiled in), ignored by the other algorithms. Each setting is named jsrl_<field> on the
    command line, in errors, overrides and saved configs (configs/settings.py `nested`).
    """

    stages: int = setting(
        10,
        range=(1, 1000),
        group="jsrl",
        help="JSRL curriculum stages n: the guide's steps h go from h_0 down to 0 in n equal steps",
    )
    tolerance: float = setting(
        0.9,
        range=(0.0, 1.0),
        group="jsrl",
        help="JSRL: a stage ends once the recent training success rate reaches this fraction of the previous stage's",
    )
    window: int = setting(
        100,
        range=(1, 100_000),
        group="jsrl",
        help="JSRL: finished training episodes "
        "of the current stage that make its recent success rate (a sliding window; a "
        "stage lasts at least this many)",
    )
    start_steps: int = setting(
        0,
        range=(0, 1_000_000),
        group="jsrl",
        help="JSRL h_0, the guide's steps "
        "at stage 0; 0 = the guide's mean training episode length over the initial "
        "iterations (where it acts alone)",
    )


@dataclasses.dataclass(frozen=True)
class DppoConfig:
    """DPPO's settings (--algo=dppo; TrainConfig.dppo): its robomimic settings (irom-princeton/dppo's configs).

    Static (compiled in), ignored by the other algorithms. Each setting is named dppo_<field> on the
    command line, in errors, overrides and saved configs (configs/settings.py `nested`).
    """

    ft_steps: int = setting(
        10,
        range=(1, 1000),
        group="dppo",
        help="DPPO K': the last K' DDPM denoising steps are fine-tuned, the earlier ones stay the base policy's",
    )
    rollout_steps: int = setting(
        300,
        range=(1, 1_000_000),
        group="dppo",
        help="DPPO: vectorised chunk "
        "steps per collection round (DPPO's n_steps); the round's num_envs x this "
        "transitions are its data",
    )
    epochs: int = setting(
        10, range=(1, 1000), group="dppo", help="DPPO: epochs of minibatch (--batch-size) updates per round"
    )
    microbatch: int = setting(
        0,
        range=(0, 1 << 16),
        group="dppo",
        help="DPPO: each minibatch's "
        "gradients are averaged over chunks of this many transitions (the same "
        "update, the memory of one chunk); 0 = the whole minibatch in one pass; "
        "must divide --batch-size",
    )
    gae_lambda: float = setting(
        0.95, range=(0.0, 1.0), group="dppo", help="DPPO: GAE lambda at the env-step (chunk) level"
    )
    gamma_denoising: float = setting(
        0.99,
        range=(0.0, 1.0),
        group="dppo",
        help="DPPO: discount of the "
        "denoising steps inside one env step (the advantage of step k is "
        "scaled by this^(K'-1-k))",
    )
    clip: float = setting(0.01, range=(0.0, 1.0), group="dppo", help="DPPO: PPO ratio clip of the last denoising step")
    clip_base: float = setting(
        0.001,
        range=(0.0, 1.0),
        group="dppo",
        help="DPPO: PPO ratio clip of the "
        "first fine-tuned denoising step (exponential in between, see "
        "--dppo-clip-rate)",
    )
    clip_rate: float = setting(
        3.0,
        range=(0.0, 100.0),
        group="dppo",
        help="DPPO: rate of the exponential from --dppo-clip-base to --dppo-clip over the fine-tuned steps",
    )
    min_std: float = setting(
        0.1,
        range=(1e-6, 10.0),
        group="dppo",
        help="DPPO: floor of every denoising step's std, for sampling and for the log-probabilities",
    )
    noise_clip: float = setting(
        3.0, range=(0.1, 100.0), group="dppo", help="DPPO: sampled denoising noise clipped at this many std"
    )
    target_kl: float = setting(
        1.0,
        range=(0.0, 1e4),
        group="dppo",
        help="DPPO: a round's updates stop once a minibatch's approximate KL exceeds this; 0 = never",
    )


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A fully resolved run configuration (what config.json holds).

    Each field is declared once with `setting(...)` (configs/settings.py): its default here,
    its type from the annotation, its allowed range or choices, its help, its CLI flag (train.py
    derives the parser) and whether it is a sweepable float. Defaults are DSRL's / DLSRL's / the
    baseline papers' published values where one exists.
    """

    # ---- the run ----
    env: str = setting(
        "lift_mjx",
        help="task",
        choices=tuple(sorted(tasks_lib.TASKS)),
        choice_error="unknown env {value!r}; known envs: {allowed}",
        flag_default="lift_mjx",
    )
    algo: str = setting(
        "dlsrl",
        choices=ALGOS,
        choice_error="unknown algo {value!r}; known algos: {allowed}",
        help="the algorithm: dlsrl (z and u), dsrl (DSRL-NA, z only), dlsrl_rep (u only, z ~ N(0,I)), dsrl_sac "
        "(SAC on z), base (evaluate the frozen policy), jsrl (the frozen policy guides the first h steps, SAC "
        "in the action space the rest), dppo (PPO on a copy of the diffusion policy's denoiser)",
    )
    generator: str = setting(
        "diffusion",
        choices=GENERATORS,
        help="base policy kind",
        choice_error="unknown generator {value!r}; allowed: {allowed}",
    )
    preset: str = setting(
        "cpu",
        choices=presets_lib.PRESET_NAMES,
        flag_default="auto",
        allowed="",
        choice_error="unknown preset {value!r}; allowed: {allowed} or auto",
        help="scale preset: cpu, gpu or auto (gpu on an accelerator, else cpu)",
    )
    seed: int = setting(0, range=(0, 2**31 - 1), help="first seed")
    seeds: int = setting(
        1, range=(1, 4096), help="number of seeds (consecutive from --seed), each a vmapped agent of the same program"
    )
    steps: int = setting(
        80_000,
        range=(1, 10**10),
        help="env (control) steps per agent, initial random "
        "rollouts included; rounded up to whole evaluation intervals",
    )
    num_envs: int = setting(16, range=(1, 1 << 16), help="training envs per agent")
    utd: int = setting(2, range=(0, 10_000), help="gradient updates per vectorised chunk step")
    batch_size: int = setting(64, range=(1, 1 << 16), help="minibatch size")
    buffer_size: int = setting(100_000, range=(1, 1 << 26), help="replay capacity in chunk transitions")
    initial_rollout_iterations: int = setting(
        60,
        range=(0, 10**8),
        aliases=("--initial-random-iterations",),
        help="the initial rollouts, in vectorised chunk steps: the base policy's own z ~ N(0,I), no "
        "injection and no updates, filling the replay buffer before learning starts",
    )
    hidden_width: int = setting(256, range=(1, 1 << 15), help="width of actor and critic MLPs")
    hidden_layers: int = setting(2, range=(1, 16), help="hidden layers of actor and critic MLPs")
    critic_ensemble: int = setting(2, range=(1, 16), help="heads of the Q_act and Q_lat ensembles")
    actor_delay_updates: int = setting(
        0,
        range=(0, 10**9),
        help="critic-only updates (after the initial "
        "random rollouts) before the actor, mapper and alpha start to move "
        "(paper: 0)",
    )
    sample_steps: int = setting(
        0, range=(0, 1000), help="generator sampling steps K (DDIM / Euler); 0 keeps the base policy's own"
    )
    policy_path: str | None = setting(
        None,
        check=_check_path,
        default_text="default: the shipped dlsrl_jax/policies/<env>_<generator>",
        help="load the base policy from this checkpoint directory instead of the shipped one",
    )
    latent_regulariser: str = setting(
        "entropy",
        choices=LATENT_REGULARISERS,
        cli_choices=True,
        choice_error="unknown latent regulariser {value!r}; allowed: {allowed}",
        help="what alpha weighs on the noise branch: 'entropy' (the paper's -alpha log pi, towards "
        "--target-entropy) or 'prior_kl' (alpha KL(pi^z || N(0, I)), towards --target-kl: keeps z where the "
        "base policy's noise lies)",
    )
    td_regulariser: str = setting(
        "soft",
        choices=TD_REGULARISERS,
        cli_choices=True,
        choice_error="unknown TD regulariser {value!r}; allowed: {allowed}",
        help="'soft': the TD target subtracts alpha times that term at the next observation (SAC's soft "
        "value, DSRL); 'none': it regularises the actor only and the critic learns the task's return",
    )
    # Static (compiled in): dlsrl_jax/precision.py, docs/generator.md "Matmul precision".
    matmul_dtype: str = setting(
        "float32",
        choices=MATMUL_DTYPES,
        cli_choices=True,
        choice_error="unknown matmul dtype {value!r}; allowed: {allowed}",
        help="compute precision of the matmuls of the generator's Transformer and the agents' MLPs: "
        "'float32', or 'bfloat16' (bf16 operands, float32 results; params, layer norms, softmax and outputs "
        "stay float32; DPPO's value MLP stays float32)",
    )
    # Static: which engine steps the envs' physics (envs.make's `engine`; docs/envs.md "The mujoco engine").
    physics: str = setting(
        "mjx",
        choices=tasks_lib.PHYSICS_ENGINES,
        cli_choices=True,
        choice_error="unknown physics engine {value!r}; allowed: {allowed}",
        help="physics engine of the envs: 'mjx' (MuJoCo MJX, any backend; the engine of every committed "
        "result) or 'mujoco' (MuJoCo's C engine on the host, called from the compiled program; for the CPU, "
        "where it is many times faster than MJX; same models, agreeing with MJX to float precision until "
        "contacts make trajectories drift apart)",
    )
    # ---- the sweepable float hyperparameters (FLOAT_HPARAMS, in this order); paper / DSRL values ----
    lambda_inj: float = _float(
        0.03,
        0.0,
        1.0,
        "injection scale: the published adapter's injection_scale "
        "(delta = s(t) * gate * tanh(feature_scale f), s(t) = lambda_inj * schedule; "
        "DLSRL's configs: 0.03), or the plain adapter's delta = lambda_inj * f (Eq. 8; "
        "the paper's best 0.06)",
    )
    actor_lr: float = _float(3e-4, 1e-7, 1.0, "Adam learning rate of actor + mapper")
    critic_lr: float = _float(3e-4, 1e-7, 1.0, "Adam learning rate of Q_act and Q_lat")
    alpha_lr: float = _float(3e-4, 0.0, 1.0, "Adam learning rate of log alpha (0 keeps alpha fixed at init_alpha)")
    tau: float = _float(0.005, 0.0, 1.0, "Polyak rate of the target critics")
    discount: float = _float(
        0.99,
        0.0,
        1.0,
        "discount gamma: once per chunk (--discount-mode=chunk, DSRL) "
        "or gamma^k for a chunk of k executed steps (step)",
    )
    init_alpha: float = _float(1.0, 1e-8, 1e3, "initial entropy coefficient alpha")
    target_entropy: float = _float(0.0, -1e4, 1e4, "target entropy of the learned noise branch (DSRL: 0)")
    noise_magnitude: float = _float(
        1.0,
        1e-3,
        10.0,
        "bound of the actor's noise latent: z in [-m, m]^(H x d_a) (DSRL-NA acts in the tiled [-1, 1] action box)",
    )
    reward_shift: float = _float(-1.0, -10.0, 10.0, "added to the env reward per executed step (DSRL: sparse - 1)")
    target_kl: float = _float(5.0, 0.0, 1e4, "target KL(pi^z || N(0, I)) in nats, with latent_regulariser=prior_kl")
    distill_actor_fraction: float = _float(
        0.0, 0.0, 1.0, "share of each distillation batch whose z^ comes from the actor instead of N(0, I) (paper: 0)"
    )
    inj_ramp_updates: float = _float(
        0.0,
        0.0,
        1e8,
        "updates over which the injection scale rises linearly "
        "from 0 to lambda_inj, counted from the actor's first update (0: no "
        "ramp, Eq. 8 as written; DLSRL's public Can runs ramp)",
    )
    # ---- the adapter: u -> f = A_omega(u) -> delta ----
    u_dim: int = setting(16, range=(1, 4096), group="adapter", help="dimension d_u of the representation latent")
    mapper_width: int = setting(
        128, range=(1, 1 << 15), group="adapter", help="hidden width of the adapter feature mapper A_omega"
    )
    mapper_bound: str = setting(
        "none",
        choices=MAPPER_BOUNDS,
        cli_choices=True,
        group="adapter",
        choice_error="unknown mapper bound {value!r}; allowed: {allowed}",
        help="'none': f = A_omega(u) as in the paper; 'tanh': f = tanh(A_omega(u)) in [-1, 1], so |delta| <= "
        "lambda_inj",
    )
    per_token_features: bool = setting(
        False,
        group="adapter",
        switch=True,
        help="one adapter feature row per action token, f of shape N_a x d_h as the paper writes it; without "
        "the flag one row of d_h is shared by the N_a tokens (DLSRL's public config)",
    )
    inject_blocks: str = setting(
        "all",
        check=lambda name, v: parse_inject_blocks(v),
        group="adapter",
        help="Transformer blocks after which delta is added: 'all' or indices like '0,2'",
    )
    # ---- evaluation (reporting and selection episodes of eval_seed, dlsrl_jax/episodes.py) ----
    eval_every: int = setting(
        10_000,
        range=(1, 10**10),
        group="evaluation",
        help="env steps between evaluations (rounded up to whole iterations)",
    )
    eval_episodes: int = setting(
        100,
        range=(1, 100_000),
        group="evaluation",
        help="reporting episodes per evaluation (the reported success_rate; the paper: 100)",
    )
    selection_episodes: int = setting(
        100,
        range=(0, 100_000),
        group="evaluation",
        help="selection episodes "
        "per evaluation, which alone choose checkpoints/best and tuning (0: no "
        "best checkpoint)",
    )
    eval_devices: int = setting(
        0,
        range=(0, 1024),
        group="evaluation",
        help="CPU devices each evaluation's episodes are split over, the parts run in parallel "
        "(dlsrl_jax/host_devices.py): 0 every CPU device (train.py starts JAX with two per core), 1 "
        "one batch (the layout of the earlier committed results; per-episode outcomes depend on "
        "the batch's float rounding), k the first k; ignored on a GPU",
    )
    eval_seed: int = setting(
        0,
        range=(0, 2**31 - 1),
        group="evaluation",
        help="seed of the evaluation "
        "episodes, apart from --seed; the same for every algorithm and training seed, "
        "so methods meet the same initial states",
    )
    eval_mode: str = setting(
        "sample",
        choices=EVAL_MODES,
        group="evaluation",
        choice_error="unknown eval mode {value!r}; allowed: {allowed}",
        help="agent latents at evaluation: 'sample' (drawn from pi_theta, as the base policy "
        "draws z ~ N(0,I)) or 'mean' (the squashed means); jsrl: the agent's sampled or mean action; dppo: the "
        "training sampler or DPPO's evaluation sampler; jsrl and dppo evaluate with 'mean', as their papers do",
    )
    # ---- the authors' code (DSRL-NA, ajwagen/dsrl; DLSRL's published adapter, xianchaoxiu/DLSRL);
    # `legacy` is the earlier behaviour, kept as an option (docs/training.md, "Faithful to the
    # authors' code"). Static (compiled in). The adapter settings take their task's value
    # (configs/tasks.py) unless set; the defaults here are DLSRL's Lift values.
    adapter: str = setting(
        "published",
        choices=ADAPTERS,
        group="published",
        legacy="plain",
        help="how u reaches the generator: 'published' (the authors' code: a gate code, delta = s(t) * gate * "
        "tanh(feature_scale f), penalties) or 'plain' (Eq. 8: delta = lambda_inj * f); dlsrl and dlsrl_rep "
        "only",
    )
    latent_critic_input: str = setting(
        "features",
        choices=CRITIC_INPUTS,
        group="published",
        legacy="codes",
        help=_PUBLISHED + "what Q_lat reads of it: 'features' (critic_effect_scale * delta) or 'codes' "
        "(critic_effect_scale * s(t) * [u, g])",
    )
    episode_end: str = setting(
        "time_limit",
        choices=("time_limit", "success"),
        group="published",
        legacy="success",
        help="training episodes: 'time_limit' (robomimic for DSRL: success does not end an episode, each step "
        "pays its own success reward, the time limit is terminal) or 'success' (the first success ends it, "
        "terminal; the time limit bootstraps); evaluation episodes always end at the first success",
    )
    obs_normalization: str = setting(
        "minmax",
        choices=("minmax", "none"),
        group="published",
        legacy="none",
        help="what the actor and critics read: observations min-max normalised to [-1, 1] by the "
        "demonstrations' range (DSRL, shipped with the base policy) or raw ('none'); the generator keeps its "
        "own normaliser",
    )
    discount_mode: str = setting(
        "chunk",
        choices=("chunk", "step"),
        group="published",
        legacy="step",
        help="'chunk': gamma once per chunk transition (DSRL's learner sees a chunk as one step); 'step': "
        "gamma^k for k executed steps",
    )
    distill_schedule: str = setting(
        "after_updates",
        choices=("after_updates", "per_update"),
        group="published",
        legacy="per_update",
        help="'after_updates': --distill-steps distillation steps on fresh minibatches after each iteration's "
        "updates (DSRL); 'per_update': one inside each update, on its TD minibatch",
    )
    distill_steps: int = setting(
        10,
        range=(1, 10_000),
        group="published",
        help="distillation steps per vectorised env step with --distill-schedule=after_updates (DSRL: 10)",
    )
    distill_decode: str = setting(
        "per_step",
        choices=("per_step", "batched"),
        help="with --distill-schedule=after_updates: each distillation step draws, decodes and scores its "
        "minibatch in its own generator call ('per_step'), or an iteration's steps do so together in one call "
        "of distill_steps x batch rows before Q_lat's steps ('batched': the same steps and keys, equal up to "
        "float rounding, fewer kernel launches on a GPU)",
    )
    distill_pairing: str = setting(
        "paired",
        choices=("paired", "min"),
        group="published",
        legacy="min",
        help="Q_lat head i regresses on Q_act head i ('paired', DSRL) or every head on the min over Q_act's "
        "heads ('min')",
    )
    log_std_min: float = setting(
        -20.0,
        range=(-100.0, 0.0),
        group="published",
        legacy=-5.0,
        help="lower clamp of the actor's log std (DSRL: -20)",
    )
    initial_noise_clip: float = setting(
        1.5,
        range=(0.0, 100.0),
        group="published",
        legacy=0.0,
        help="the initial random rollouts' z ~ N(0, I) clipped to [-c, c] (DLSRL: 1.5); 0: not clipped (DSRL)",
    )
    gate_max: float = setting(
        0.2,
        range=(0.0, 100.0),
        group="published",
        help=_PUBLISHED + "gate(g) = gate_max * sigmoid(gate_logit_scale g + gate_logit_bias)",
    )
    gate_logit_scale: float = setting(
        5.0, range=(0.0, 1000.0), group="published", help=_PUBLISHED + "the gate's logit scale"
    )
    gate_logit_bias: float = setting(
        -2.5,
        range=(-1000.0, 1000.0),
        group="published",
        help=_PUBLISHED + "the gate's logit bias (a gate code of 0 gives gate_max * sigmoid(bias))",
    )
    feature_scale: float = setting(
        0.25,
        range=(0.0, 1000.0),
        group="published",
        help=_PUBLISHED + "f is bounded as tanh(feature_scale f)",
    )
    feature_init_std: float = setting(
        1e-3,
        range=(0.0, 1.0),
        group="published",
        help=_PUBLISHED + "std of the mapper's output-layer init",
    )
    control_log_std_init: float = setting(
        -2.0,
        range=(-20.0, 2.0),
        group="published",
        help=_PUBLISHED + "the control and gate codes' initial log std (added to the actor's output)",
    )
    critic_effect_scale: float = setting(
        20.0,
        range=(0.0, 1e5),
        group="published",
        help=_PUBLISHED + "multiplies the adapter's part of Q_lat's input (DLSRL: Lift 20, Can 100)",
    )
    adapter_l2: float = setting(
        5e-2,
        range=(0.0, 1e4),
        group="published",
        help=_PUBLISHED + "actor-loss penalty on tanh(feature_scale f)^2",
    )
    adapter_gate_l1: float = setting(
        1e-1, range=(0.0, 1e4), group="published", help=_PUBLISHED + "actor-loss penalty on the gate"
    )
    control_code_l2: float = setting(
        5e-2, range=(0.0, 1e4), group="published", help=_PUBLISHED + "actor-loss penalty on u^2"
    )
    gate_code_l2: float = setting(
        5e-1,
        range=(0.0, 1e4),
        group="published",
        help=_PUBLISHED + "actor-loss penalty on the gate code^2",
    )
    adapter_gradient_scale: float = setting(
        0.5,
        range=(0.0, 100.0),
        group="published",
        help=_PUBLISHED + "scales the gradient reaching the actor through the adapter codes",
    )
    adapter_warmup: int = setting(
        10_000,
        range=(0, 10**10),
        group="published",
        help=_PUBLISHED + "chunk transitions (all training envs, counted from --adapter-schedule-origin) with s(t) = 0",
    )
    adapter_ramp: int = setting(
        75_000,
        range=(0, 10**10),
        group="published",
        help=_PUBLISHED + "chunk transitions over which s(t) then rises linearly to lambda_inj",
    )
    adapter_schedule_origin: str = setting(
        "first_update",
        choices=SCHEDULE_ORIGINS,
        group="published",
        legacy="start",
        choice_error="unknown adapter schedule origin {value!r}; allowed: {allowed}",
        help=_PUBLISHED + "where s(t)'s count of chunk transitions starts: 'first_update' (the authors' code: "
        "the online transitions, SB3's num_timesteps once learning starts after the initial rollouts) or "
        "'start' (from step 0, the initial rollouts included: the earlier reading)",
    )
    # ---- the baselines (--algo=jsrl, --algo=dppo; ALGO_SETTINGS): static, ignored by the other
    # algorithms; read as cfg.jsrl.stages, cfg.dppo.ft_steps, named jsrl_stages, dppo_ft_steps.
    jsrl: JsrlConfig = settings_lib.nested(JsrlConfig)
    dppo: DppoConfig = settings_lib.nested(DppoConfig)
    # ---- where the run goes and what it grids over ----
    sweep: tuple[tuple[str, tuple[float, ...]], ...] = setting(
        (),
        check=_check_sweep,
        allowed=lambda: f"NAME one of {sorted(FLOAT_HPARAMS)}",
        default_text="default: none",
        cli={"action": "append", "default": [], "metavar": "NAME=V1,V2,..."},
        from_flag=lambda specs: parse_sweep(specs),
        help="vmap a grid over float hyperparameters (repeatable), e.g. --sweep lambda_inj=0,0.03,0.06,0.09",
    )
    out: str | None = setting(
        None,
        check=_check_path,
        help="run folder",
        default_text="default: runs/<env>-<algo>-<generator>-seed<seed>, with -2, -3, ... appended when it exists",
    )
    resume: bool = setting(
        False, switch=True, help="continue the run in --out (or the newest default folder) from its latest checkpoint"
    )
    checkpoints: bool = setting(True, flag="--no-checkpoints", switch=False, help="write no orbax checkpoints")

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

    def injected_blocks(self) -> tuple[int, ...] | None:
        """--inject-blocks as block indices, None for every block (validate has checked the string)."""
        return parse_inject_blocks(self.inject_blocks)

    def float_hparams(self) -> dict[str, float]:
        """The sweepable floats' values (the agents' Hparams pytree before a sweep's grid)."""
        return {name: float(getattr(self, name)) for name in FLOAT_HPARAMS}

    def to_json(self) -> dict[str, Any]:
        """config.json's flat dict: one key per setting (jsrl_stages, ...), the sweep as {name: [values]}."""
        d = settings_lib.flatten(self)
        d["sweep"] = {name: list(vals) for name, vals in self.sweep}
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> TrainConfig:
        """A saved config: fields it lacks read their `legacy` value, else their default."""
        d = with_current_names(d)
        d["sweep"] = tuple((k, tuple(float(x) for x in v)) for k, v in d.get("sweep", {}).items())
        d = {**LEGACY_VALUES, **d}  # a config saved before a setting existed ran its earlier behaviour
        return TrainConfig(**settings_lib.nest(TrainConfig, {k: v for k, v in d.items() if k in SETTINGS}))


def parse_inject_blocks(spec: str, num_blocks: int | None = None) -> tuple[int, ...] | None:
    """`all` -> None (every block); `0,2` -> (0, 2). ValueError on anything else."""
    spec = spec.strip().lower()
    if spec == "all":
        return None
    try:
        blocks = tuple(sorted({int(s) for s in spec.split(",") if s.strip()}))
    except ValueError:
        raise ValueError(
            f"--inject-blocks={spec!r}: expected 'all' or comma separated block indices such as '0,1,2,3'"
        ) from None
    if not blocks:
        raise ValueError("--inject-blocks is empty; use 'all' or indices such as '0,3'")
    if min(blocks) < 0 or (num_blocks is not None and max(blocks) >= num_blocks):
        raise ValueError(
            f"--inject-blocks={spec!r}: indices must be in [0, {num_blocks})"
            if num_blocks is not None
            else f"--inject-blocks={spec!r}: indices must be >= 0"
        )
    return blocks


def parse_sweep(specs: list[str] | tuple[str, ...]) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """['lambda_inj=0,0.03'] -> (('lambda_inj', (0.0, 0.03)),). Clear errors otherwise."""
    out = []
    seen = set()
    for spec in specs:
        if "=" not in spec:
            raise ValueError(f"--sweep {spec!r}: expected NAME=V1,V2,... with NAME one of {sorted(FLOAT_HPARAMS)}")
        name, values = spec.split("=", 1)
        name = name.strip().replace("-", "_")
        if name not in FLOAT_HPARAMS:
            raise ValueError(
                f"--sweep {spec!r}: {name!r} is not a sweepable float hyperparameter; "
                f"sweepable: {sorted(FLOAT_HPARAMS)}"
            )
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


# ---- views of the declarations, for the modules that read tables ----
SETTINGS: dict[str, settings_lib.Setting] = settings_lib.settings_of(TrainConfig)
_KINDS = settings_lib.kinds_of(TrainConfig)


def _table(group: str) -> dict[str, tuple[type, tuple, str]]:
    """name -> (type, allowed (a closed range, or the choices), help) of one group's fields."""
    return {
        name: (_KINDS[name], s.choices if s.choices is not None else s.range, s.help)
        for name, s in SETTINGS.items()
        if s.group == group
    }


# name -> (allowed closed range, help) of the sweepable floats, in declaration order
# (dlsrl_jax.algos.hparams.Hparams is built from it): they are not baked into the compiled program but
# travel as a pytree argument, so a sweep vmaps over them (`--sweep lambda_inj=0,0.03,0.06,0.09`).
FLOAT_HPARAMS: dict[str, tuple[tuple[float, float], str]] = {
    name: (s.range, s.help) for name, s in SETTINGS.items() if s.sweepable
}
# The settings that follow the authors' code: name -> (type, allowed, help).
PUBLISHED_SETTINGS: dict[str, tuple[type, tuple, str]] = _table("published")
# What these settings were before they followed the authors' code: a saved config without a field
# reads it at this value (TrainConfig.from_json), and a run's identity leaves it out at this value,
# so earlier runs keep resuming and reporting as what they were.
LEGACY_VALUES: dict[str, object] = {
    name: s.legacy for name, s in SETTINGS.items() if s.legacy is not settings_lib.NO_LEGACY
}
# The adapter settings a task sets (configs/tasks.py Task.adapter), in declaration order.
TASK_ADAPTER_FIELDS: tuple[str, ...] = tuple(
    name for name in SETTINGS if any(name in t.adapter for t in tasks_lib.TASKS.values())
)
# Fields renamed since runs were saved: old name -> (current name, what an old value means now).
# A saved config or identity reads under the current names (TrainConfig.from_json,
# dlsrl_jax.driver.identity_matches), so committed runs keep resuming and counting as done.
RENAMED_FIELDS: dict[str, tuple[str, Any]] = {
    "mapper_shared_tokens": ("per_token_features", lambda shared: not shared),
    "initial_random_iterations": ("initial_rollout_iterations", lambda iterations: iterations),
}


def with_current_names(saved: dict[str, Any]) -> dict[str, Any]:
    """A saved config's or identity's dict with its renamed fields under their current names."""
    out = dict(saved)
    for old, (new, meaning) in RENAMED_FIELDS.items():
        if old in out:
            out[new] = meaning(out.pop(old))
    return out


# Settings of the baselines (--algo=jsrl, --algo=dppo): name -> (type, allowed closed range, help).
ALGO_SETTINGS: dict[str, tuple[type, tuple[float, float], str]] = {**_table("jsrl"), **_table("dppo")}


def validate(cfg: TrainConfig) -> TrainConfig:
    """Raise ValueError naming the bad field and what is allowed; return cfg.

    Each field is checked against its declaration (settings_lib.check_value), then the
    settings that constrain one another.
    """
    settings_lib.validate_fields(cfg)
    if cfg.buffer_size < cfg.num_envs:
        raise ValueError(f"buffer_size={cfg.buffer_size} must hold at least one iteration (num_envs={cfg.num_envs})")
    if cfg.algo == "base" and cfg.sweep:
        raise ValueError("--algo=base evaluates the frozen policy only; --sweep has nothing to sweep")
    if cfg.algo not in ("base", "dppo") and cfg.batch_size > cfg.buffer_size:
        raise ValueError(
            f"batch_size={cfg.batch_size} is more than the replay buffer holds (buffer_size={cfg.buffer_size}); "
            "allowed: at most buffer_size"
        )
    validate_dppo(cfg)
    return cfg


def validate_dppo(cfg: TrainConfig) -> None:
    """What DPPO needs of the rest of the config."""
    if cfg.algo != "dppo":
        return
    if cfg.generator != "diffusion":
        raise ValueError(
            f"--algo=dppo fine-tunes a diffusion policy through its stochastic DDPM denoising "
            f"steps (DPPO); the {cfg.generator} policy has none: use --generator=diffusion"
        )
    dppo = cfg.dppo
    if cfg.num_envs * dppo.rollout_steps < cfg.batch_size:
        raise ValueError(
            f"batch_size={cfg.batch_size} is more than one DPPO round holds (num_envs x "
            f"dppo_rollout_steps = {cfg.num_envs * dppo.rollout_steps}); allowed: at most that"
        )
    if dppo.microbatch and cfg.batch_size % dppo.microbatch:
        raise ValueError(
            f"dppo_microbatch={dppo.microbatch} must divide batch_size={cfg.batch_size} "
            "(equal chunks give the minibatch's mean gradient); allowed: 0 or a divisor"
        )
    if dppo.clip_base > dppo.clip:
        raise ValueError(
            f"dppo_clip_base={dppo.clip_base} must be <= dppo_clip={dppo.clip} (the "
            "earlier denoising steps get the smaller clip)"
        )


# The task settings that count chunk transitions of DLSRL's budget: a preset with a smaller one
# scales them (_scale_adapter_schedule).
SCALED_SCHEDULE_FIELDS = ("adapter_warmup", "adapter_ramp")
# The settings of the preset's budget the scaling reads (_preset_budget).
_BUDGET_FIELDS = ("steps", "num_envs", "initial_rollout_iterations")


def task_values(task: tasks_lib.Task) -> dict[str, Any]:
    """The fields a task sets itself (below the presets): its discount and its adapter settings."""
    return {"discount": task.discount, **task.adapter}


def resolve(env: str, preset: str = "auto", preset_values: dict | None = None, **overrides) -> TrainConfig:
    """Build a validated TrainConfig: overrides > algorithm preset > preset > task > defaults.

    Every value is named by its setting's flat name (SETTINGS: jsrl_stages, dppo_ft_steps, ...),
    mapped onto the nested JsrlConfig / DppoConfig here.

    The algorithm preset (presets.ALGO_PRESETS, for jsrl and dppo) replaces some of the scale
    preset's values, e.g. DPPO's own batch and env counts.

    `overrides` holds only what the user set (None values are ignored); `preset_values` change the
    preset itself (below the algorithm preset): how the experiments' cpu_plain scale runs the
    earlier cpu preset.
    """
    task = tasks_lib.task(env)
    if preset == "auto":
        preset = presets_lib.auto_preset()
    if preset not in presets_lib.PRESETS:
        raise ValueError(f"unknown preset {preset!r}; allowed: {list(presets_lib.PRESET_NAMES)} or auto")
    values: dict[str, Any] = {"env": env, "preset": preset, **task_values(task)}
    algo_preset = presets_lib.ALGO_PRESETS.get(overrides.get("algo") or TrainConfig.algo, {})
    scale_preset = {**presets_lib.PRESETS[preset], **(preset_values or {})}
    for name, v in {**scale_preset, **algo_preset.get(preset, {})}.items():
        values[name] = getattr(task, name) if v == "task" else v
    for name, v in overrides.items():
        if name not in SETTINGS:
            raise ValueError(f"unknown setting {name!r}; known: {sorted(SETTINGS)}")
        if v is not None:
            values[name] = v
    _scale_adapter_schedule(values, task, overrides, _preset_budget(scale_preset, task))
    return validate(TrainConfig(**settings_lib.nest(TrainConfig, values)))


def _preset_budget(scale_preset: dict[str, Any], task: tasks_lib.Task) -> dict[str, int]:
    """The scale preset's steps, num_envs and initial_rollout_iterations ("task": the task's value,
    configs/tasks.py; unset: TrainConfig's default), whatever the caller or an algorithm preset sets."""
    defaults = settings_lib.defaults_of(TrainConfig)
    budget = {name: scale_preset.get(name, defaults[name]) for name in _BUDGET_FIELDS}
    return {name: getattr(task, name) if v == "task" else v for name, v in budget.items()}


def _scale_adapter_schedule(values: dict[str, Any], task, overrides: dict, preset_budget: dict[str, int]) -> None:
    """The published warm-up and ramp, scaled to the preset's budget; a value the caller set is kept.

    DLSRL's values count chunk transitions of its budget. With the schedule counted from the
    first update (adapter_schedule_origin "first_update", the authors' code) they scale by the
    ratio of online chunk transitions, the preset's over DLSRL's 400,000 (cpu preset: 80,000
    env steps / H = 4 less 240 x 4 initial = 19,040; Lift 10,000 / 75,000 -> 476 / 3,570), so
    the adapter comes on at the same share of learning. The ratio reads the preset's budget, not
    the caller's `steps`: a run truncated or extended with --steps keeps its preset's values
    (the gpu preset's ratio is 1). With the count from step 0 ("start", the earlier reading)
    they scale by the ratio of initial-rollout transitions, this run's over DLSRL's 1,501 x 50
    (cpu preset: 240 x 4; Lift 128 / 959).
    """
    if values.get("adapter_schedule_origin", TrainConfig.adapter_schedule_origin) == "start":
        ratio = _initial_rollouts_ratio(values, task)
    else:
        ratio = _online_budget_ratio(preset_budget, task)
    for name in SCALED_SCHEDULE_FIELDS:
        if overrides.get(name) is None and ratio != 1.0:
            values[name] = int(round(values[name] * ratio))


def _online_budget_ratio(preset_budget: dict[str, int], task: tasks_lib.Task) -> float:
    """The preset's online chunk transitions over DLSRL's (the task's budget at 50 envs: 400,000)."""
    published = tasks_lib.online_transitions(task.steps, tasks_lib.PUBLISHED_NUM_ENVS, task.initial_rollout_iterations)
    return tasks_lib.online_transitions(**preset_budget) / published


def _initial_rollouts_ratio(values: dict[str, Any], task: tasks_lib.Task) -> float:
    """This run's initial-rollout chunk transitions over DLSRL's 1,501 x 50 (the "start" origin's rule)."""
    initial = values.get("initial_rollout_iterations", TrainConfig.initial_rollout_iterations)
    envs = values.get("num_envs", TrainConfig.num_envs)
    return initial * envs / (task.initial_rollout_iterations * tasks_lib.PUBLISHED_NUM_ENVS)
