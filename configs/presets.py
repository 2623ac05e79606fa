"""Scale presets: `gpu` is paper / DSRL scale, `cpu` is sized for a 2-core laptop.

A preset only fills values the user did not set on the command line. `auto`
picks `gpu` when `jax.default_backend()` is "gpu"/"cuda"/"rocm" (or "tpu") and
`cpu` otherwise.

gpu (DSRL / DLSRL published settings, REFERENCE.md s.3-4): 3-layer MLPs of
width 2048 with LayerNorm + Tanh for actor and critics, batch 256, lr 3e-4,
50 training envs (DLSRL's Can run), UTD from the task (30 Lift / 20 Can,
Square), 1501 / 2001 initial random-noise iterations, replay holding every
transition of the run.

cpu: the costly parts of an update are the two generator decodes (TD target
a' = G(o', z', delta') and the distillation action a^ = G(o, z^, lambda f^)),
each K DDIM steps of the 4-block Transformer over the whole minibatch; so the
CPU preset keeps the minibatch small, the UTD low and the networks narrow,
and uses few envs so that one iteration (N envs x H MJX steps) stays short.
It also departs from the paper in how the noise branch is regularised (a
KL to N(0, I) with alpha tuned towards target_kl, and a critic warm-up), in
lambda_inj (0.03), tau and the learning rates, and in bounding the adapter
feature f by a tanh; see the comments below and docs/training.md.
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
        mapper_width=256,
        batch_size=256,
        num_envs=50,
        utd="task",
        initial_random_iterations="task",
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
        # One update (TD + distillation + actor) costs ~120 ms at batch 64 on 2 cores, almost
        # all of it the two generator decodes; batch 32 halves that, and 4 envs (DSRL's
        # robomimic count) give 4 x more updates per env step than 16 at the same UTD.
        batch_size=32,
        num_envs=4,
        utd=2,
        initial_random_iterations=240,  # 3,840 env steps of z ~ N(0, I), as 60 x 16 envs
        steps=80_000,
        buffer_size=100_000,
        eval_every=20_000,
        eval_episodes=100,
        # Checkpoint selection reads its own 50 episodes (the 100 reporting ones stay unread
        # by any choice); 50, not 100, because an evaluation of 150 episodes already steps
        # the envs up to 45,000 times against 20,000 training steps between evaluations.
        selection_episodes=50,
        # Value propagation: a success at the end of a Lift episode reaches the first chunks
        # only through ~60 TD backups, each paced by the target net (tau 0.005 -> ~200
        # updates per backup: 12k updates, several CPU hours). Measured on Lift (docs/RESULTS.md,
        # departures): tau 0.005 gave 31.3 % selection success at 20k and 84.0 % at 40k against
        # this value's 73.3 % and 90.7 % (3 seeds each).
        tau=0.05,
        # DSRL's 3e-4 on Lift: 88.0 % selection success at 40k against this value's 90.7 %
        # (-2.7 points, interval [-12.7, +8.0]; docs/RESULTS.md, departures): kept, not firmly.
        critic_lr=1e-3,
        # The noise branch is held near the base policy's own noise: alpha weighs
        # KL(pi^z || N(0, I)) instead of DSRL's entropy, tuned towards 1.2 nats (the tanh
        # bound alone costs ~1.0), and the actor waits 1,000 critic-only updates. With a few
        # thousand updates the critic's z-gradient is mostly noise; on Lift a shift of the
        # noise worth 0.5 nats of KL already broke the base policy, and the entropy target
        # let the noise shrink or drift until success fell far below the base policy's
        # (docs/training.md, runs A-Q). This is the best CPU setting found, not a tuned one.
        latent_regulariser="prior_kl",
        target_kl=1.2,
        # On the rebuilt Lift, DLSRL's public Can value 0.03 broke the base policy (fig4's dlsrl
        # arm: 73.3 % -> 20.0 % at 40k, selection 22 / 2 / 44 %); 0.005 took it to 91.0 % at 40k
        # (selection 98 / 94 / 84 %, 3 seeds), so the preset changed to 0.005 on those selection
        # episodes (docs/RESULTS.md, "The main command"); it then ended at 96.0 % at 80k (97 / 93 /
        # 98 per seed, base 73.3 %). The paper's 0.06 sat at its bound on the
        # earlier hand (run Q vs R, docs/training.md).
        lambda_inj=0.005,
        # f = tanh(A_omega(u)), |delta| <= lambda_inj: without the bound Adam grew mean |delta|
        # to 0.066 within 500 updates on Lift while Q_lat's f-gradient was still extrapolation,
        # and success fell (docs/training.md). The paper's f is unbounded (the gpu preset's).
        mapper_bound="tanh",
        init_alpha=1.0,
        # DSRL's 3e-4 since 2026-12-18: the preset's earlier 1e-2 did not earn its place. On Lift
        # (docs/RESULTS.md, departures; 3 seeds, 40k env steps) 3e-4 gave 94.0 % selection success
        # (100 / 94 / 88) against 1e-2's 90.7 %, +3.3 points [-7.3, +12.7]; alpha then stays near
        # 1.0-1.6 and the KL overshoots its 1.2-nat target (3.0-3.4 nats at 40k) without harm. The
        # cpu scale of the experiments keeps 1e-2, the value its committed runs were made with
        # (configs/experiments.py, Scale "cpu").
        alpha_lr=3e-4,
        actor_delay_updates=1000,
        # float32: bf16 is only checked for accuracy on CPU, not timed (docs/generator.md).
        matmul_dtype="float32",
    ),
}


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
ALGO_PRESETS: dict[str, dict[str, dict]] = {
    "jsrl": {
        "gpu": dict(target_entropy=-28.0, eval_mode="mean"),
        "cpu": dict(target_entropy=-28.0, eval_mode="mean", actor_delay_updates=0, jsrl_stages=5,
                    jsrl_window=10),
    },
    "dppo": {
        # minibatch 7,500 in 5 chunks of 1,500 (dppo_microbatch: the same mean gradient; one pass
        # would ask for about 39 GB)
        "gpu": dict(num_envs=50, batch_size=7500, dppo_microbatch=1500, actor_lr=1e-5, critic_lr=1e-3,
                    eval_mode="mean", initial_random_iterations=0, actor_delay_updates=2 * 10 * 2,
                    hidden_width=256, hidden_layers=3),
        # 8 envs x 50 chunk steps = 400 transitions (1,600 env steps) per round, 4 minibatches
        # x 5 epochs; critic-only for the first 2 rounds, as DPPO's n_critic_warmup_itr.
        "cpu": dict(num_envs=8, dppo_rollout_steps=50, batch_size=100, dppo_epochs=5, actor_lr=3e-5,
                    critic_lr=1e-3, eval_mode="mean", initial_random_iterations=0,
                    actor_delay_updates=2 * 5 * 4, hidden_width=256, hidden_layers=3),
    },
}


def auto_preset() -> str:
    """`gpu` on an accelerator backend, `cpu` otherwise."""
    return "cpu" if jax.default_backend() == "cpu" else "gpu"
