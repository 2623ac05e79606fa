"""The earlier behaviour, kept as options, regenerates what the earlier code computed, bit for bit.

Every setting that now follows the authors' code keeps its earlier behaviour as an option
(configs/presets.py CPU_PLAIN, the experiments' cpu_plain scale). These tests run that
configuration in a fresh process at XLA's default compile level (as runs are made, not as the
test suite compiles) and compare every metric of every evaluation row.

Bit for bit holds only on one instruction set: XLA:CPU compiles for the host, and a contact-rich
rollout carries the last-bit differences of AVX-512 against AVX2 code into whole episodes. So the
reference rows are kept per host CPU's vectorising features, and a host with features no row set
was made on skips, saying so.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from dlsrl_jax import provenance

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _rows(*args: str) -> list[dict]:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "DLSRL_TEST_CACHE")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "legacy_rows.py"), *args],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def _assert_same(expected: list[dict], got: list[dict]) -> None:
    assert len(got) >= len(expected)
    for want, row in zip(expected, got):
        differ = {k: (v, row.get(k)) for k, v in want.items() if row.get(k) != v}
        assert not differ, f"row at {want['env_steps']} env steps differs: {differ}"


def _skip_unless_made_on_this_cpu(made_on: list[str], what: str) -> str:
    """This host's CPU features, or a skip when `what` was made on none like it."""
    features = provenance.host_cpu()["cpu_features"]
    if features not in made_on:
        pytest.skip(f"{what} exist for CPUs with features {made_on}; this host has '{features}'")
    return features


def _legacy_rows(algo: str) -> list[dict]:
    data = json.loads((ROOT / "tests" / "data" / "legacy_plain_rows.json").read_text())["by_cpu_features"]
    features = _skip_unless_made_on_this_cpu(
        sorted(data), "rows of the earlier code (tests/legacy_rows.py's earlier mode makes more)"
    )
    return data[features][algo]


@pytest.mark.parametrize("algo", ["dlsrl", pytest.param("dsrl", marks=pytest.mark.slow)])
def test_plain_settings_reproduce_the_earlier_codes_rows(tmp_path, algo):
    """tests/data/legacy_plain_rows.json: the same config run by the code before the change, on this CPU's kind."""
    expected = _legacy_rows(algo)
    _assert_same(expected, _rows("tiny", algo, str(tmp_path / "run")))


@pytest.mark.slow  # 20k env steps of Lift: about 15 minutes on the 2-core CPU
def test_the_committed_departures_run_regenerates(tmp_path):
    folder = ROOT / "results" / "departures_plain-cpu_plain" / "lift_mjx" / "dlsrl" / "seeds=0-0"
    made_on = json.loads((folder / "config.json").read_text())["versions"][0]["cpu_features"]
    _skip_unless_made_on_this_cpu([made_on], "the committed run's rows")
    committed = folder / "metrics.jsonl"
    expected = [json.loads(line) for line in committed.read_text().splitlines()][:2]
    for row in expected:
        row.pop("wall_time")
    got = _rows("committed", str(tmp_path / "run"))
    # the committed rows predate the per-evaluation diagnostics; every metric they hold must agree
    _assert_same(expected, got)
