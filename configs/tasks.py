"""Per-task defaults of online adaptation (DLSRL's robomimic configs, xianchaoxiu/DLSRL).

Units: `initial_rollout_iterations` counts *vectorised chunk steps* (one chunk of
H actions in every training env), the unit DSRL's and DLSRL's configs use (1,501
in DLSRL's Lift, Can and Square configs; DSRL's Square used 2,001). `utd` is
gradient steps per vectorised chunk step: DLSRL's 10 with 50 envs (DSRL's own
were 30 Lift / 20 Can, Square with 4 envs). `steps` is DLSRL's budget: 1,501 x 50
initial chunk transitions plus 400,000 online ones, x H = 4 control steps each
(1,900,200). The discount is DLSRL's 0.99 on all three (DSRL's Square: 0.999).
`adapter` holds the published adapter's per-task values (dlsrl_*_transformer.yaml;
Square's config repeats Lift's). The episode horizon comes from the env itself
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
    initial_rollout_iterations: int
    steps: int  # total env (control) steps of a default GPU run
    adapter: dict = dataclasses.field(default_factory=dict)  # published-adapter fields (TrainConfig names)


# The chunk length H (control steps per chunk transition) of every shipped base policy: what
# converts env steps to chunk transitions before a policy is loaded (the experiments' plan, the
# published budget, the adapter schedule's scaling in configs/train.py).
CHUNK_HORIZON = 4
# The training envs of DLSRL's runs.
PUBLISHED_NUM_ENVS = 50
# DLSRL's online chunk transitions (`learn(total_timesteps=400000)`), the budget its adapter
# warm-up and ramp are counted in.
PUBLISHED_ONLINE_TRANSITIONS = 400_000
_BUDGET = (1501 * PUBLISHED_NUM_ENVS + PUBLISHED_ONLINE_TRANSITIONS) * CHUNK_HORIZON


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

TASKS: dict[str, TaskDefaults] = {
    "lift_mjx": TaskDefaults(
        max_episode_steps=300,
        discount=0.99,
        utd=10,
        initial_rollout_iterations=1501,
        steps=_BUDGET,
        adapter=_LIFT_ADAPTER,
    ),
    "can_mjx": TaskDefaults(
        max_episode_steps=300,
        discount=0.99,
        utd=10,
        initial_rollout_iterations=1501,
        steps=_BUDGET,
        adapter=_CAN_ADAPTER,
    ),
    "square_mjx": TaskDefaults(
        max_episode_steps=400,
        discount=0.99,
        utd=10,
        initial_rollout_iterations=1501,
        steps=_BUDGET,
        adapter=_LIFT_ADAPTER,
    ),
}
