"""The task registry: every robomimic task declared once (TASKS), and what the rest of the code reads of it.

A Task names its MJX env class and its scripted expert (envs.make, envs.expert import them
on first use: the envs pull in MuJoCo), the recipe of its base policies' pretraining (its
demonstrations also give the agents' observation range, agent_obs_range.json beside each
policy), and its defaults of online adaptation. Plain facts only: configs/ imports nothing of
the library, and the library reads the task names (ENV_NAMES) and entries from here.

Defaults of online adaptation are DLSRL's robomimic configs (xianchaoxiu/DLSRL). Units:
`initial_rollout_iterations` counts *vectorised chunk steps* (one chunk of H actions in
every training env), the unit DSRL's and DLSRL's configs use (1,501 in DLSRL's Lift, Can
and Square configs; DSRL's Square used 2,001). `utd` is gradient steps per vectorised
chunk step: DLSRL's 10 with 50 envs (DSRL's own were 30 Lift / 20 Can, Square with 4
envs). `steps` is DLSRL's budget: 1,501 x 50 initial chunk transitions plus 400,000
online ones, x H = 4 control steps each (1,900,200). The discount is DLSRL's 0.99 on all
three (DSRL's Square: 0.999). `adapter` holds the published adapter's per-task values
(dlsrl_*_transformer.yaml; Square's config repeats Lift's). The episode horizon is the
env's own (`max_episode_steps`: 300 / 300 / 400).
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Task:
    """One task: its env and expert, its base policies' pretraining, its defaults at paper / DSRL scale."""

    env_class: str  # "module:Class" of the MJX env (envs.make)
    expert: str  # "module:function" of the scripted expert's clean policy (envs.expert)
    # Pretraining of its base policies: PretrainRecipe fields that differ from the defaults
    # (configs/pretrain.py `recipe_for`); the same for both generators unless overridden.
    recipe: dict
    discount: float
    utd: int
    initial_rollout_iterations: int
    steps: int  # total env (control) steps of a default GPU run
    adapter: dict = dataclasses.field(default_factory=dict)  # published-adapter fields (TrainConfig names)


# The chunk length H (control steps per chunk transition) of every shipped base policy: what
# converts env steps to chunk transitions before a policy is loaded (the experiments' plan, the
# published budget, the adapter schedule's scaling in configs/train.py).
CHUNK_HORIZON = 4
# The training envs of DLSRL's runs.
PUBLISHED_NUM_ENVS = 50
# The physics engines the envs step with (envs.make's `engine`, train.py's --physics): MuJoCo MJX
# (the default, the engine of every committed result) or MuJoCo's C engine on the host CPU
# (envs/mujoco_engine.py).
PHYSICS_ENGINES = ("mjx", "mujoco")
# DLSRL's online chunk transitions (`learn(total_timesteps=400000)`), the budget its adapter
# warm-up and ramp are counted in.
PUBLISHED_ONLINE_TRANSITIONS = 400_000
_BUDGET = (1501 * PUBLISHED_NUM_ENVS + PUBLISHED_ONLINE_TRANSITIONS) * CHUNK_HORIZON
# DLSRL's configs train every task with the same discount, UTD, initial rollouts and budget.
_DLSRL_TRAINING = dict(discount=0.99, utd=10, initial_rollout_iterations=1501, steps=_BUDGET)


def online_transitions(steps: int, num_envs: int, initial_rollout_iterations: int) -> int:
    """The online chunk transitions (all training envs) of a budget of `steps` env steps: its chunk
    transitions (steps / CHUNK_HORIZON) less the initial rollouts' (iterations x num_envs), at least 0."""
    return max(steps // CHUNK_HORIZON - initial_rollout_iterations * num_envs, 0)


_LIFT_ADAPTER = dict(
    critic_effect_scale=20.0,
    adapter_l2=5e-2,
    adapter_gate_l1=1e-1,
    control_code_l2=5e-2,
    gate_code_l2=5e-1,
    adapter_gradient_scale=0.5,
    adapter_warmup=10_000,
    adapter_ramp=75_000,
)
_CAN_ADAPTER = dict(
    critic_effect_scale=100.0,
    adapter_l2=1e-2,
    adapter_gate_l1=2e-2,
    control_code_l2=1e-2,
    gate_code_l2=5e-2,
    adapter_gradient_scale=1.0,
    adapter_warmup=5_000,
    adapter_ramp=25_000,
)

TASKS: dict[str, Task] = {
    "lift_mjx": Task(
        env_class="envs.lift:Lift",
        expert="envs.experts:lift_policy",
        # Lift is easy: on CPU, 50 MH demos (37 successful) and batch 128 entered the band after
        # 300 steps (probe: 46 % over 50 episodes).
        # On the rebuilt (slower, robosuite-like) hand the CPU probes went 2 % (300 steps),
        # 33.5 % (500), 97 % (1k), 99 % (2k): the band is crossed between 500 and 1k steps, so
        # probes come every 250 steps. Flow crosses its band between 300 (18 %) and 400 (77.5-88.5 %)
        # steps: the shipped lift_mjx_flow is the 350-step policy of this schedule (--probe-every=350
        # --steps-per-call=50; 45.0 % over 200 episodes).
        recipe=dict(
            episodes=50,
            steps=5_000,
            batch_size=128,
            num_train_steps=20,
            probe_first=0,
            probe_every=250,
            target_success=(0.40, 0.70),
        ),
        adapter=_LIFT_ADAPTER,
        **_DLSRL_TRAINING,
    ),
    "can_mjx": Task(
        env_class="envs.can:Can",
        expert="envs.experts:can_policy",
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
        recipe=dict(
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
        adapter=_CAN_ADAPTER,
        **_DLSRL_TRAINING,
    ),
    "square_mjx": Task(
        env_class="envs.square:Square",
        expert="envs.experts:square_policy",
        # Square: this recipe unchanged gave the shipped square_mjx policies on the rebuilt envs
        # (one H100, 2026-12-15, two processes sharing it, --max-train-seconds=470): 300 MH demos
        # with failures kept, no NaN episode, T = 100. Flow entered the band at the 6k-step probe
        # (23 %), 23.5 % on eval_seed (mean length 351.4 / 400); diffusion was stopped by the time
        # limit at 16k steps (probe 7 %), 5.5 % on eval_seed (388.4 / 400), below the band.
        recipe=dict(episodes=300, steps=30_000, num_train_steps=100, target_success=(0.10, 0.35)),
        adapter=_LIFT_ADAPTER,
        **_DLSRL_TRAINING,
    ),
}
ENV_NAMES = tuple(TASKS)


def task(name: str) -> Task:
    """TASKS[name]; a ValueError naming the known tasks for any other name."""
    if name not in TASKS:
        raise ValueError(f"unknown env {name!r}; known envs: {', '.join(ENV_NAMES)}")
    return TASKS[name]
