"""The CPU's cores as JAX devices: the XLA flag, the device choice, and the split evaluation.

The split is checked in a subprocess with three forced CPU devices (the count is fixed when JAX
starts): on the toy task every episode's success and length are the same split or not, for
shared and per-agent episodes (the frozen base policy's evaluation on the shared ones), with
padding (7 episodes over 3 devices), and every part reports its progress. The child keeps the
suite's compile level (tests/conftest.py).
"""

from __future__ import annotations

import jax
import pytest
from forced_devices import run_with_cpu_devices

from dlsrl_jax import host_devices


def test_request_adds_the_flag_once_and_keeps_the_users(monkeypatch):
    jax.devices()  # once JAX's backends have started the count is fixed: nothing changes
    environ = {"XLA_FLAGS": "--xla_backend_optimization_level=0"}
    assert host_devices.request_cpu_devices(4, environ) == 1
    assert "device_count" not in environ["XLA_FLAGS"]
    monkeypatch.setattr(host_devices, "_backends_started", lambda: False)  # as at a fresh start
    assert host_devices.request_cpu_devices(4, environ) == 4
    assert environ["XLA_FLAGS"] == "--xla_backend_optimization_level=0 --xla_force_host_platform_device_count=4"
    assert host_devices.request_cpu_devices(2, environ) == 4  # already set: kept
    with pytest.raises(ValueError, match="must be >= 1"):
        host_devices.request_cpu_devices(0, {})
    user = {"XLA_FLAGS": "--xla_force_host_platform_device_count=3"}
    assert host_devices.request_cpu_devices(8, user) == 3
    assert user["XLA_FLAGS"] == "--xla_force_host_platform_device_count=3"


def test_evaluation_devices_in_a_one_device_process():
    assert host_devices.evaluation_devices(0) is None  # one CPU device: one batch
    assert host_devices.evaluation_devices(1) is None
    with pytest.raises(ValueError, match="--eval-devices=2: JAX has 1 CPU device"):
        host_devices.evaluation_devices(2)
    with pytest.raises(ValueError, match="must be >= 0"):
        host_devices.evaluation_devices(-1)


@pytest.fixture(scope="module")
def split_run() -> dict:
    return run_with_cpu_devices("split_eval_run.py", 3, timeout=900)


@pytest.mark.parametrize("episodes", ["shared", "per_agent"])
def test_split_evaluation_equals_one_batch_on_the_toy_task(split_run, episodes):
    assert split_run["devices"] == 3
    one, split = split_run[f"{episodes}_1"], split_run[f"{episodes}_3"]
    assert ("base" in one) == (episodes == "shared")  # the base policy's split: on shared episodes
    for policy in ("agents", "base")[: 2 if episodes == "shared" else 1]:
        assert len(one[policy]["success"]) == 2 and len(one[policy]["success"][0]) == 7  # 2 agents x 7
        assert one[policy] == split[policy], (episodes, policy)
    assert one["parts"] == [0] and split["parts"] == [0, 1, 2]
