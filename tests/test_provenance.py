"""Package versions and host recorded with every run, and a resume that says when they changed."""

from __future__ import annotations

import jax
import mujoco

from dlsrl_jax import driver, provenance
from dlsrl_jax import io as io_lib


def test_package_versions_are_the_imported_ones():
    versions = provenance.package_versions()
    assert set(versions) == set(provenance.PACKAGES)
    assert versions["jax"] == jax.__version__ and versions["mujoco"] == mujoco.__version__
    assert provenance.package_versions(("no-such-distribution-xyz",)) == {
        "no-such-distribution-xyz": provenance.NOT_INSTALLED
    }


def test_host_cpu_reads_the_model_and_the_vectorising_features():
    cpuinfo = (
        "processor\t: 0\nmodel name\t: AMD EPYC 9654 96-Core Processor\n"
        "flags\t\t: fpu sse4_2 avx fma avx2 avx512f bmi2\n\nprocessor\t: 1\n"
    )
    assert provenance.host_cpu(cpuinfo) == {
        "cpu": "AMD EPYC 9654 96-Core Processor",
        "cpu_features": "sse4_2 avx avx2 fma avx512f",
    }
    assert provenance.host_cpu("")["cpu_features"] == "unknown"  # no /proc/cpuinfo (macOS)
    record = provenance.record()
    assert record["device_kind"] == jax.devices()[0].device_kind and record["cpu"]


def test_version_changes_name_each_difference_once():
    before = {"jax": "0.10.2", "mujoco": "4.0.1", "mujoco-mjx": "3.17.0"}
    now = {"jax": "0.10.2", "mujoco": "4.1.0", "mujoco-mjx": "4.1.0", "flax": "0.12.8"}
    assert provenance.version_changes(before, now) == [
        "flax not installed -> 0.12.8",
        "mujoco 4.0.1 -> 4.1.0",
        "mujoco-mjx 3.17.0 -> 4.1.0",
    ]
    assert provenance.version_changes(now, dict(now)) == []


def test_a_resume_keeps_the_earlier_versions_and_warns_when_they_changed(tmp_path, monkeypatch, capsys):
    started = {"jax": "0.10.2", "mujoco": "4.0.1", "mujoco-mjx": "3.17.0"}
    later = {"jax": "0.10.2", "mujoco": "4.1.0", "mujoco-mjx": "4.1.0"}
    io_lib.write_json(tmp_path / "config.json", {"versions": [started]})
    monkeypatch.setattr(provenance, "record", lambda: dict(later))

    assert driver._versions_record(tmp_path, resumed=True) == [started, later]
    err = capsys.readouterr().err
    assert "mujoco 4.0.1 -> 4.1.0" in err and "mujoco-mjx 3.17.0 -> 4.1.0" in err and "jax" not in err

    io_lib.write_json(tmp_path / "config.json", {"versions": [started, later]})
    assert driver._versions_record(tmp_path, resumed=True) == [started, later]  # unchanged: no new record
    assert capsys.readouterr().err == ""
    # a fresh run (or a run folder written before versions were recorded) starts its own record
    assert driver._versions_record(tmp_path, resumed=False) == [later]
    io_lib.write_json(tmp_path / "config.json", {})
    assert driver._versions_record(tmp_path, resumed=True) == [later]
