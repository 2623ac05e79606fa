"""The paper's experiments (Section IV) and the scales they run at (`python -m dlsrl_jax.experiments`).

An experiment trains *methods* (a train.py `--algo` with fixed settings, possibly
a `--sweep`) on *tasks* with one kind of base policy; every (task, method,
setting) is an *arm*: a curve of a figure or a row of a table. Seeds are
trained in groups: one group is one train.py program (a vmapped stack of its
seeds times the method's sweep grid), so the lambda_inj study of fig7 is one
compiled program per seed group.

Scales (what departs from the paper is listed in docs/RESULTS.md, "Protocol"):
  gpu    the gpu preset, DLSRL's published per-task settings (50 envs, UTD and initial
         rollouts from configs/tasks.py, 3 x 2048 networks, noise bound 1), with the budget
         truncated to what one device session holds: 900k env steps per agent (the published
         1.9M's initial rollouts and 37.5 % of its online transitions), 4 seeds in one
         4-agent program, evaluations every 150k env steps on 100 reporting (the paper's 100)
         + 20 selection episodes.
  cpu    a few hours of the 2-core CPU per experiment: the cpu preset, the authors' settings
         with only budget departures (4 envs, batch 32, UTD 2, 2 x 256 networks), 80,000 env
         steps per run (8 % of Lift's, 4 % of Can's paper budget), 3 seeds, evaluations every
         20k on 100 reporting + 50 selection episodes; the published adapter's schedule counted
         from the first update and scaled by the online budget (Lift 476 / 3,570).
  cpu_start  the cpu scale with that schedule counted from step 0 (Lift 128 / 959), as the
         cpu-scale runs committed before the schedule followed the authors' count were made.
  gpu_plain, cpu_plain  the presets before they followed the authors' code, as the committed
         "before" runs were made (configs/presets.py CPU_PLAIN).
  smoke  a few hundred env steps, 1 seed, 4 + 4 episodes: the whole path on a
         real task in minutes (a check, not a result).
"""

from __future__ import annotations

import dataclasses

from configs.presets import CPU_PLAIN

# Env steps per agent of the gpu scale: the published 1,900,200 truncated to fit one device session.
GPU_SESSION_STEPS = 900_000


@dataclasses.dataclass(frozen=True)
class Method:
    """A train.py algorithm with fixed settings; `sweep` makes one arm per grid value.

    `settings` are TrainConfig fields set on top of the scale (its preset and
    overrides): how the departures study reverts one CPU-preset value at a time.
    """

    name: str
    algo: str
    sweep: tuple[tuple[str, tuple[float, ...]], ...] = ()
    settings: tuple[tuple[str, object], ...] = ()


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("base", "base"),
        Method("dsrl", "dsrl"),
        Method("dlsrl", "dlsrl"),
        Method("dlsrl_rep", "dlsrl_rep"),
        Method("jsrl", "jsrl"),
        Method("dppo", "dppo"),
        # Fig. 7's injection strengths as one sweep (lambda_inj = 0 decodes DSRL's actions)
        Method("dlsrl_lambda", "dlsrl", sweep=(("lambda_inj", (0.0, 0.03, 0.06, 0.09)),)),
        # The cpu preset's departures from the paper / DSRL (configs/presets.py), each reverted alone
        # to the gpu preset's value (TrainConfig's defaults: DSRL's and DLSRL's code)
        Method("dlsrl_unbounded", "dlsrl", settings=(("mapper_bound", "none"),)),
        Method("dlsrl_entropy", "dlsrl", settings=(("latent_regulariser", "entropy"), ("target_entropy", 0.0))),
        Method("dlsrl_no_warmup", "dlsrl", settings=(("actor_delay_updates", 0),)),
        Method("dlsrl_tau", "dlsrl", settings=(("tau", 0.005),)),
        Method("dlsrl_critic_lr", "dlsrl", settings=(("critic_lr", 3e-4),)),
        Method("dlsrl_alpha_lr", "dlsrl", settings=(("alpha_lr", 3e-4),)),
    )
}

_PLAIN_DEPARTURES = (
    "dlsrl_unbounded",
    "dlsrl_entropy",
    "dlsrl_no_warmup",
    "dlsrl_tau",
    "dlsrl_critic_lr",
    "dlsrl_alpha_lr",
)

# The earlier cpu preset's algorithmic departures, each added alone to the authors' settings
# (the cpu scale): a departure comes back into the preset only on this evidence.
METHODS.update(
    {
        m.name: m
        for m in (
            Method("dlsrl_prior_kl", "dlsrl", settings=(("latent_regulariser", "prior_kl"), ("target_kl", 1.2))),
            Method("dlsrl_tau_0.05", "dlsrl", settings=(("tau", 0.05),)),
            Method("dlsrl_critic_warmup", "dlsrl", settings=(("actor_delay_updates", 1000),)),
            Method(
                "dlsrl_plain_tanh",
                "dlsrl",
                settings=(("adapter", "plain"), ("mapper_bound", "tanh"), ("lambda_inj", 0.005)),
            ),
        )
    }
)
_DEPARTURES = ("dlsrl_prior_kl", "dlsrl_tau_0.05", "dlsrl_critic_warmup", "dlsrl_plain_tanh")


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One figure or table of the paper: tasks, base policy, methods, what is compared."""

    name: str
    title: str
    claim: str  # what the paper says, for docs/RESULTS.md and the table's header
    envs: tuple[str, ...]  # default tasks at gpu scale
    cpu_envs: tuple[str, ...]  # default tasks at cpu and smoke scale
    generator: str
    methods: tuple[str, ...]  # METHODS names; those whose algo train.py lacks are skipped
    comparisons: tuple[tuple[str, str], ...]  # (arm, reference arm) pairs, paired differences
    table: str = "curves"  # "curves": success at budgets + AUC; "lengths": Table I
    refused_scales: tuple[str, ...] = ()  # scales it means nothing at
    chooses_settings: bool = False  # its tables add the selection episodes' success (what a choice reads)
    # TrainConfig fields set per scale on top of the scale's overrides: {scale: ((field, value), ...)}
    scale_overrides: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = ()

    def overrides_at(self, scale: Scale) -> dict[str, object]:
        """The scale's overrides, then this experiment's for that scale."""
        return {**dict(scale.overrides), **dict(dict(self.scale_overrides).get(scale.name, ()))}

    def default_envs(self, scale: Scale) -> tuple[str, ...]:
        """The tasks run when --env is not given: the paper's, or fewer at a CPU-sized scale."""
        return self.cpu_envs if scale.cpu_sized else self.envs


_LAMBDAS = [f"dlsrl_lambda lambda_inj={v}" for v in ("0.03", "0.06", "0.09")]

EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            "fig4",
            "Fig. 4: online adaptation of a frozen diffusion policy",
            "DLSRL adapts faster than DSRL on Lift, Can and Square, most on Can and Square (Can about "
            "99 % vs 90 % late in training); DPPO improves more slowly; JSRL does not consistently beat "
            "the base policy",
            envs=("lift_mjx", "can_mjx", "square_mjx"),
            cpu_envs=("lift_mjx", "can_mjx"),
            generator="diffusion",
            methods=("base", "dsrl", "dlsrl", "jsrl", "dppo"),
            comparisons=(("dlsrl", "dsrl"), ("dlsrl", "base"), ("dsrl", "base"), ("jsrl", "base"), ("dppo", "dsrl")),
        ),
        Experiment(
            "fig6",
            "Fig. 6: representation modulation alone (DLSRL-Rep) on Can",
            "DLSRL-Rep (u learned, z ~ N(0, I)) lifts Can from about 27 % to 52 %",
            envs=("can_mjx",),
            cpu_envs=("can_mjx",),
            generator="diffusion",
            methods=("base", "dlsrl_rep"),
            comparisons=(("dlsrl_rep", "base"),),
        ),
        Experiment(
            "fig7",
            "Fig. 7: injection strength lambda_inj",
            "lambda_inj = 0.06 balances speed and stability and reaches 100 %; 0.09 is fastest early but "
            "fluctuates; 0.03 is slow and steady (Can)",
            envs=("can_mjx",),
            cpu_envs=("lift_mjx",),
            generator="diffusion",
            methods=("base", "dlsrl_lambda"),
            comparisons=tuple((arm, "dlsrl_lambda lambda_inj=0") for arm in _LAMBDAS),
        ),
        Experiment(
            "table1",
            "Table I: flow-matching base policies, success and episode length",
            "with flow-matching policies DLSRL's episodes are 15-25 % shorter than DSRL's (pi0 on LIBERO "
            "in the paper; here the robomimic ports' flow policies)",
            envs=("lift_mjx", "can_mjx", "square_mjx"),
            cpu_envs=("lift_mjx", "can_mjx"),
            generator="flow",
            methods=("base", "dsrl", "dlsrl"),
            comparisons=(("dlsrl", "dsrl"),),
            table="lengths",
        ),
        Experiment(
            "departures",
            "The earlier cpu preset's departures, each added alone to the authors' settings",
            "not a claim of the paper: a departure returns to the cpu preset only if adding it raises "
            "held-out selection success over the whole budget (final value and lowest evaluation after "
            "the peak; the reporting episodes are read after that)",
            envs=("lift_mjx",),
            cpu_envs=("lift_mjx",),
            generator="diffusion",
            methods=("base", "dlsrl") + _DEPARTURES,
            comparisons=tuple((arm, "dlsrl") for arm in _DEPARTURES),
            refused_scales=("gpu", "gpu_plain", "cpu_plain"),
            chooses_settings=True,
        ),
        Experiment(
            "departures_plain",
            "The plain cpu preset's departures from the paper, reverted one at a time",
            "not a claim of the paper: a departure of the plain cpu preset stayed only if reverting it "
            "lowered held-out selection success at 40k (the reporting episodes were read after that)",
            envs=("lift_mjx",),
            cpu_envs=("lift_mjx",),
            generator="diffusion",
            methods=("base", "dlsrl") + _PLAIN_DEPARTURES,
            comparisons=tuple((arm, "dlsrl") for arm in _PLAIN_DEPARTURES),
            # 40k env steps (evaluations at 20k and 40k) halved the cost
            refused_scales=("gpu", "gpu_plain", "cpu", "cpu_start", "smoke"),
            chooses_settings=True,
            scale_overrides=(("cpu_plain", (("steps", 40_000),)),),
        ),
    )
}


@dataclasses.dataclass(frozen=True)
class Scale:
    """The budget of every run of an experiment, on top of a train.py preset."""

    name: str
    preset: str
    seeds: int
    agents_per_program: int  # seed groups hold this many agents (seeds x sweep values), at least one seed
    overrides: tuple[tuple[str, object], ...]  # TrainConfig fields set for every run
    budget_fractions: tuple[float, ...]  # success is reported at these fractions of the run's steps
    # env steps per second of one program, all its agents together (training + evaluations), for
    # the plan's time estimate: on the 2-core CPU a program's cost grows with its agents (Can's base
    # evaluation took 2,880 s for 3 agents, about 3 x one agent's); measured or estimated on the
    # 2-core CPU (docs/RESULTS.md); () = unknown
    reference_steps_per_second: tuple[tuple[str, float], ...] = ()
    # seconds of one agent's evaluation (reporting + selection episodes, compilation included): what
    # a base run costs per agent (it trains nothing); () = unknown
    reference_eval_seconds: tuple[tuple[str, float], ...] = ()
    cpu_sized: bool = False  # runs the experiments' cpu_envs by default instead of the paper's tasks
    # TrainConfig fields that change the preset itself, below the algorithm presets (jsrl, dppo)
    preset_values: tuple[tuple[str, object], ...] = ()


# One seed per program (fig7: one seed x its 4 lambda_inj values): a program is the unit that
# resumes, and its checkpoints live on one machine's disk (ignored by git); a one-seed Lift
# program of 80k env steps ends inside three hours even beside another program, a
# 3-seed one does not. On the 2-core CPU two one-seed Lift programs side by side ran at 28-30
# env steps/s each, about 58 in all, where a 3-seed program made 40.8.
_CPU = Scale(
    "cpu",
    "cpu",
    seeds=3,
    agents_per_program=1,
    overrides=(("steps", 80_000), ("eval_every", 20_000), ("eval_episodes", 100), ("selection_episodes", 50)),
    budget_fractions=(0.25, 0.5, 1.0),
    reference_steps_per_second=(("lift_mjx", 30.0), ("can_mjx", 17.7), ("square_mjx", 10.0)),
    reference_eval_seconds=(("lift_mjx", 323.0), ("can_mjx", 960.0), ("square_mjx", 983.0)),
    cpu_sized=True,
)


SCALES: dict[str, Scale] = {
    s.name: s
    for s in (
        # The published settings truncated to what one device session holds: a machine is held at
        # most 30 min and a fresh one cannot resume (the replay buffers are over what a call
        # carries), so a program must finish inside three chained 10-min calls on one warm machine.
        # A 4-agent Can program reached 900k env steps per agent in about 1,460 s of training and
        # evaluation on an H100 (1,704 s of the machine with its start): 1,501 x 50 initial chunk
        # transitions (300,200 env steps, the published ones) and 149,950 online ones, 37.5 % of
        # the published 400,000. The evaluations at 150k and 300k fall in the initial rollouts, so
        # they score the untrained actor. 20 selection episodes keep the evaluations short.
        Scale(
            "gpu",
            "gpu",
            seeds=4,
            agents_per_program=4,
            overrides=(
                ("steps", GPU_SESSION_STEPS),
                ("eval_every", 150_000),
                ("eval_episodes", 100),
                ("selection_episodes", 20),
            ),
            budget_fractions=(1 / 3, 2 / 3, 1.0),
            # Can: measured on an H100, a 4-agent DSRL-NA program, 3.6M env steps in 1,414 s with
            # compilation and evaluations (results/fig4-gpu); Lift and Square not measured yet
            reference_steps_per_second=(("can_mjx", 2_546.0),),
        ),
        # The gpu preset before it followed DLSRL's configs, as its committed Can run was made
        # (results/fig4-gpu_plain): DSRL's UTD 20 and 2M env steps, lambda_inj 0.06, noise bound 2.5.
        Scale(
            "gpu_plain",
            "gpu",
            seeds=5,
            agents_per_program=20,
            overrides=(
                ("eval_every", 50_000),
                ("eval_episodes", 100),
                ("selection_episodes", 100),
                ("adapter", "plain"),
                ("episode_end", "success"),
                ("obs_normalization", "none"),
                ("discount_mode", "step"),
                ("distill_schedule", "per_update"),
                ("distill_pairing", "min"),
                ("log_std_min", -5.0),
                ("initial_noise_clip", 0.0),
                ("noise_magnitude", 2.5),
                ("lambda_inj", 0.06),
                ("mapper_width", 256),
                ("utd", 20),
                ("steps", 2_000_000),
            ),
            budget_fractions=(0.25, 0.5, 1.0),
        ),
        _CPU,
        # The cpu scale with the published adapter's schedule counted from step 0, the initial
        # rollouts included (adapter_schedule_origin "start"; warm-up and ramp scaled by the initial
        # rollouts: Lift 128 / 959, Can 64 / 320), as the cpu-scale runs of the authors' settings
        # committed before the schedule followed the authors' count were made: they still resume
        # and report here (results/*-cpu_start). Runs without the adapter (base, dsrl) are the
        # same at both scales.
        dataclasses.replace(_CPU, name="cpu_start", overrides=_CPU.overrides + (("adapter_schedule_origin", "start"),)),
        # The cpu preset before it followed the authors' code (configs/presets.py CPU_PLAIN): every
        # cpu-scale run committed before that was made here, and still resumes and reports here.
        Scale(
            "cpu_plain",
            "cpu",
            seeds=3,
            agents_per_program=1,
            overrides=(("steps", 80_000), ("eval_every", 20_000), ("eval_episodes", 100), ("selection_episodes", 50)),
            preset_values=tuple(CPU_PLAIN.items()),
            budget_fractions=(0.25, 0.5, 1.0),
            # Lift: measured on the rebuilt envs (fig4's dlsrl, a 3-agent program, 3 x 20k env steps
            # and one evaluation in 1,472 s); Can: measured (fig4's dsrl and dlsrl seed 0, one-agent
            # programs side by side, 80k env steps and five evaluations in about 4,500 s each);
            # Square: an estimate, Can's rate x 84 / 154 (the two envs' control steps/s at batch 64,
            # docs/envs.md "Throughput"), rounded up since the learner's cost is the same on both.
            reference_steps_per_second=(("lift_mjx", 40.8), ("can_mjx", 17.7), ("square_mjx", 10.0)),
            # Lift: fig4's base run, 3 agents in 968 s; Can: fig6's base run, 3 agents in about 2,880 s
            # beside another process (file times; its recorded wall time predates the fix that waits
            # for the evaluation); Square: fig4's base run, 3 agents in 2,950 s with the episodes
            # split over the CPU's four devices, partly beside the test suite.
            reference_eval_seconds=(("lift_mjx", 323.0), ("can_mjx", 960.0), ("square_mjx", 983.0)),
            cpu_sized=True,
        ),
        Scale(
            "smoke",
            "cpu",
            seeds=1,
            agents_per_program=4,
            overrides=(
                ("steps", 256),
                ("eval_every", 128),
                ("eval_episodes", 4),
                ("selection_episodes", 4),
                ("initial_rollout_iterations", 4),
                ("actor_delay_updates", 0),
                ("buffer_size", 1024),
            ),
            budget_fractions=(0.5, 1.0),
            cpu_sized=True,
        ),
    )
}
