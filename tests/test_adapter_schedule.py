"""The published adapter's schedule s(t) in a real run: what its count starts from (adapter_schedule_origin).

Two tiny runs on the toy task, one per origin, with the same numbers: 2 initial-rollout
iterations of 4 envs, evaluations every 2 iterations (rows at iterations 2, 4, 6: 0, 8 and 16
online chunk transitions, 8, 16 and 24 since step 0), a warm-up of 12 chunk transitions and a
ramp of 2. Each row's `runtime_scale` is s(t) as the evaluation and diagnostics saw it. The
second run (origin "start") is in the slow set.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_loop_toyenv import shared_env, shared_policy, tiny_config

from dlsrl_jax import driver

WARMUP, RAMP = 12, 2
LAMBDA_INJ = 0.03


@pytest.fixture(scope="module")
def rows_of(tmp_path_factory):
    """origin -> {iteration: the agent's metrics row} of one tiny run, run on first use."""
    runs: dict[str, dict[int, dict]] = {}

    def rows(origin: str) -> dict[int, dict]:
        if origin not in runs:
            cfg = tiny_config(
                adapter_schedule_origin=origin,
                adapter_warmup=WARMUP,
                adapter_ramp=RAMP,
                lambda_inj=LAMBDA_INJ,
                checkpoints=False,
            )
            assert (cfg.initial_rollout_iterations, cfg.num_envs, cfg.iterations_per_interval(4)) == (2, 4, 2)
            result = driver.run_training(
                cfg, shared_env(), shared_policy(), tmp_path_factory.mktemp(origin), progress=False
            )
            runs[origin] = {r["iteration"]: r for r in result.rows["seed=0"] if r["policy"] == "agent"}
        return runs[origin]

    return rows


def test_first_update_holds_the_adapter_off_until_the_warmup_of_online_transitions(rows_of):
    rows = rows_of("first_update")
    assert sorted(rows) == [2, 4, 6]
    # initial rollouts done, 0 and then 8 online transitions: both fewer than the warm-up's 12
    assert rows[2]["runtime_scale"] == 0.0 and rows[4]["runtime_scale"] == 0.0
    assert rows[4]["updates"] > 0  # learning had started
    # 16 online transitions, past warm-up + ramp: the full injection scale
    assert rows[6]["runtime_scale"] == np.float32(LAMBDA_INJ)


@pytest.mark.slow  # a second compiled run; tests/test_published.py checks the option's schedule itself
def test_start_counts_the_initial_rollouts_too(rows_of):
    """The earlier reading: at the same row, 16 transitions since step 0 are past the warm-up."""
    rows = rows_of("start")
    assert rows[2]["runtime_scale"] == 0.0  # 8 transitions, within the warm-up
    assert rows[4]["runtime_scale"] == np.float32(LAMBDA_INJ)  # 16: past warm-up + ramp
    assert rows_of("first_update")[4]["runtime_scale"] == 0.0
