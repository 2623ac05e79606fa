"""Scale presets: `gpu` is DLSRL's published scale, `cpu` is sized for a 2-core laptop.

A preset only fills values the user did not set on the command line. `auto`
picks `gpu` when `jax.default_backend()` is "gpu"/"cuda"/"rocm" (or "tpu") and
`cpu` otherwise. Every algorithmic setting is the authors' (TrainConfig's
defaults and configs/tasks.py; docs/training.md, "Faithful to the authors'
code"); a preset sets only what its budget decides.

gpu (DLSRL's public Lift / Can / Square configs on the DSRL-NA backend): 3-layer
MLPs of width 2048 with LayerNorm + Tanh for actor and critics, a mapper with
one hidden layer of 128, batch 256, 50 training envs, UTD 10, 1,501 initial
random-noise iterations, 400,000 online chunk transitions (1,900,200 env steps),
replay holding every transition of the run.

cpu: the costly parts of an update are the generator decodes (the TD target's
a' = G(o', z', delta') and each distillation step's a^ = G(o, z^, delta^)),
each K DDIM steps of the 4-block Transformer over the whole minibatch; so the
CPU preset keeps the minibatch small, the UTD low (with as many distillation
steps per iteration as updates, DLSRL's ratio of 10 to 10), the networks
narrow, and uses few envs so that one iteration (N envs x H MJX steps) stays
short. Its departures from the authors' settings are only these budget ones.

The published adapter's warm-up and ramp follow a preset's budget: resolve() scales the task's
values by the preset's online chunk transitions over DLSRL's 400,000 (cpu: 80,000 / 4 - 240 x 4
= 19,040; gpu: the published values), whatever a run's --steps (configs/train.py
`_scale_adapter_schedule`).
"""

from __future__ import annotations

import jax

PRESET_NAMES = ("cpu", "gpu")

# Values are overrides of TrainConfig fields; "task" means: take it from
# configs/tasks.py for the chosen env.
PRESETS: dict[str, dict] = {
    "gpu": dict(
        hidden_width=2048,
        hidden_layers=3,
        mapper_width=128,
        batch_size=256,
        num_envs=50,
        utd="task",
        distill_steps=10,
        initial_rollout_iterations="task",
        steps="task",
        buffer_size=1_000_000,
        eval_every=50_000,
        eval_episodes=100,
        selection_episodes=100,
        # float32 until bf16 is timed on a GPU (docs/generator.md, "Matmul precision").
        matmul_dtype="float32",
    ),
    "cpu": dict(
        hidden_width=256,
        hidden_layers=2,
        mapper_width=128,
        # One update costs ~60 ms at batch 32 on 2 cores, almost all of it generator decodes;
        # 4 envs (DSRL's robomimic count) give 4 x more updates per env step than 16 at the
        # same UTD.
        batch_size=32,
        num_envs=4,
        utd=2,
        distill_steps=2,
        initial_rollout_iterations=240,  # 3,840 env steps of z ~ N(0, I)
        steps=80_000,
        buffer_size=100_000,
        eval_every=20_000,
        eval_episodes=100,
        # Checkpoint selection reads its own 50 episodes (the 100 reporting ones stay unread
        # by any choice); 50, not 100, because an evaluation of 150 episodes already steps
        # the envs up to 45,000 times against 20,000 training steps between evaluations.
        selection_episodes=50,
        matmul_dtype="float32",
    ),
}

# The cpu preset before it followed the authors' code: its algorithmic departures and the
# earlier behaviour of every setting that now follows DSRL-NA / DLSRL's code. The experiments'
# `cpu_plain` scale (configs/experiments.py) runs on these, so the committed runs made with them
# still resume and report; docs/training.md has the evidence each departure was chosen on.
CPU_PLAIN: dict[str, object] = dict(
    adapter="plain",
    episode_end="success",
    obs_normalization="none",
    discount_mode="step",
    distill_schedule="per_update",
    distill_pairing="min",
    log_std_min=-5.0,
    initial_noise_clip=0.0,
    noise_magnitude=2.5,
    tau=0.05,
    critic_lr=1e-3,
    latent_regulariser="prior_kl",
    target_kl=1.2,
    lambda_inj=0.005,
    mapper_bound="tanh",
    init_alpha=1.0,
    alpha_lr=1e-2,
    actor_delay_updates=1000,
)


# The baselines replace some of the scale preset's values (resolve() applies these after
# PRESETS). Both evaluate as their papers report: eval_mode "mean" (JSRL: the agent's mean
# action, SAC's deterministic evaluation; DPPO: its evaluation sampler). JSRL's exploration
# agent is SAC in the action box [-1, 1]^(H x d_a): SAC's usual target entropy -dim(A) = -28
# (H = 4, d_a = 7), no critic warm-up, and a curriculum whose window fits the budget (a stage
# lasts at least `jsrl_window` training episodes; gpu: TrainConfig's 10 stages, window 100).
# DPPO keeps its robomimic settings at gpu scale (50 envs, 300 chunk steps per round,
# minibatch 7,500, 10 epochs, lr 1e-5 / 1e-3, 2 rounds of critic-only updates, value MLP
# 3 x 256) and shrinks the round at cpu scale. Neither is tuned on these ports
# (docs/training.md).
# JSRL's curriculum reads training episodes that end at their first success, and DPPO's rounds
# were built on them: both keep the episodes and the step discount they were made with (the
# DSRL-NA settings of the authors' code are the DLSRL family's).
_BASELINE_EPISODES = dict(episode_end="success", discount_mode="step", obs_normalization="none", log_std_min=-5.0)
ALGO_PRESETS: dict[str, dict[str, dict]] = {
    "jsrl": {
        "gpu": dict(target_entropy=-28.0, eval_mode="mean", **_BASELINE_EPISODES),
        "cpu": dict(
            target_entropy=-28.0,
            eval_mode="mean",
            actor_delay_updates=0,
            jsrl_stages=5,
            jsrl_window=10,
            **_BASELINE_EPISODES,
        ),
    },
    "dppo": {
        # minibatch 7,500 in 5 chunks of 1,500 (dppo_microbatch: the same mean gradient; one pass
        # would ask for about 39 GB)
        "gpu": dict(
            num_envs=50,
            batch_size=7500,
            dppo_microbatch=1500,
            actor_lr=1e-5,
            critic_lr=1e-3,
            eval_mode="mean",
            initial_rollout_iterations=0,
            actor_delay_updates=2 * 10 * 2,
            hidden_width=256,
            hidden_layers=3,
            **_BASELINE_EPISODES,
        ),
        # 8 envs x 50 chunk steps = 400 transitions (1,600 env steps) per round, 4 minibatches
        # x 5 epochs; critic-only for the first 2 rounds, as DPPO's n_critic_warmup_itr.
        "cpu": dict(
            num_envs=8,
            dppo_rollout_steps=50,
            batch_size=100,
            dppo_epochs=5,
            actor_lr=3e-5,
            critic_lr=1e-3,
            eval_mode="mean",
            initial_rollout_iterations=0,
            actor_delay_updates=2 * 5 * 4,
            hidden_width=256,
            hidden_layers=3,
            **_BASELINE_EPISODES,
        ),
    },
}


def auto_preset() -> str:
    """`gpu` on an accelerator backend, `cpu` otherwise."""
    return "cpu" if jax.default_backend() == "cpu" else "gpu"
