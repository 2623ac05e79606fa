"""Spreading runs over devices: cluster flags, placement plans, sharded == unsharded.

The equality checks run the toy-task training in a subprocess with four
forced CPU devices (XLA_FLAGS=--xla_force_host_platform_device_count=4), since
the device count is fixed when JAX starts.
"""

from __future__ import annotations

import numpy as np
import pytest
from forced_devices import run_with_cpu_devices

from dlsrl_jax import distributed


def test_cluster_config_from_env_and_validation():
    cfg = distributed.ClusterConfig.from_env(
        {"DLSRL_COORDINATOR_ADDRESS": "10.0.0.1:1234", "DLSRL_NUM_PROCESSES": "2", "DLSRL_PROCESS_ID": "1"}
    )
    assert cfg == distributed.ClusterConfig("10.0.0.1:1234", 2, 1)
    assert cfg.is_multi_host
    cfg.validate()
    assert not distributed.ClusterConfig.from_env({}).is_multi_host
    with pytest.raises(ValueError, match="not an integer"):
        distributed.ClusterConfig.from_env({"DLSRL_NUM_PROCESSES": "two"})
    with pytest.raises(ValueError, match="coordinator"):
        distributed.ClusterConfig(num_processes=2, process_id=0).validate()
    with pytest.raises(ValueError, match="must be < num_processes"):
        distributed.ClusterConfig("h:1", 2, 2).validate()


def test_single_device_plans_and_errors():
    # This process has one CPU device: a plan is None (plain execution) ...
    assert distributed.plan_placement(4, 16) is None
    assert distributed.plan_placement(1, 16, layout="envs") is None
    # ... and asking for more devices than exist, or an unknown layout, is a clear error.
    with pytest.raises(ValueError, match="--devices=8"):
        distributed.plan_placement(8, 16, devices=8)
    with pytest.raises(ValueError, match="--shard"):
        distributed.plan_placement(4, 16, layout="hosts")
    assert distributed.largest_divisor_at_most(12, 8) == 6
    assert distributed.largest_divisor_at_most(7, 4) == 1


def _run_sharded(case: str) -> dict:
    return run_with_cpu_devices("sharded_run.py", 4, case)


def _assert_rows_match(one: dict, many: dict, exact: bool):
    assert one.keys() == many.keys()
    for name in one:
        assert len(one[name]) == len(many[name]) >= 3
        for a, b in zip(one[name], many[name]):
            assert a.keys() == b.keys()
            for k in a:
                if exact:
                    assert a[k] == b[k], (name, k, a[k], b[k])
                else:
                    np.testing.assert_allclose(a[k], b[k], rtol=1e-4, atol=1e-5, err_msg=f"{name} {k}")


@pytest.mark.slow  # ~110 s on the 2-core CI machine (a 4-device subprocess compiles two programs)
def test_sharded_sweep_equals_unsharded():
    """Four vmapped agents split over four devices give each agent the same metrics
    (up to float rounding: XLA may fuse the partitioned program differently)."""
    out = _run_sharded("sweep")
    assert out["devices"] == 4 and out["sweep"]["mesh"] == 4
    _assert_rows_match(out["sweep"]["one_device"], out["sweep"]["sharded"], exact=False)
    # One program for the one-device layout, one for the sharded: no recompilation
    # between intervals (the outputs keep the inputs' shardings).
    assert out["sweep"]["compiles"]["train_interval"] == 2


@pytest.mark.slow
def test_env_sharded_large_run_matches_one_device():
    """Envs and replay split over four devices, networks replicated: same learning curve
    up to float reduction order."""
    out = _run_sharded("large")
    assert out["large"]["mesh"] == 4
    _assert_rows_match(out["large"]["one_device"], out["large"]["sharded"], exact=False)
