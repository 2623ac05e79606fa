"""benchmarks/analyses/at_init_compare.py: trained agents against the same agents before any update."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from dlsrl_jax import io as io_lib

sys.path.insert(0, "benchmarks/analyses")
import at_init_compare  # noqa: E402

INIT = {0: [1, 0, 0, 1], 1: [0, 0, 1, 1], 2: [1, 1, 1, 0]}
TRAINED = {0: [[1, 1, 0, 1], [0, 0, 0, 0]], 1: [[1, 0, 1, 1], [1, 1, 1, 1]], 2: [[0, 0, 0, 0], [1, 1, 1, 1]]}


def _run_folder(root, seeds, steps=(20_000, 40_000)):
    """A run folder as train.py leaves it: config.json's agents, their metrics.jsonl (a base row,
    then agent rows), and agent_at_init.json."""
    one = len(seeds) == 1
    agents = [{"seed": s, "dir": str(root if one else root / f"seed={s}")} for s in seeds]
    io_lib.write_json(root / "config.json", {"agents": agents})
    for a in agents:
        path = f"{a['dir']}/metrics.jsonl"
        io_lib.append_metrics(path, dict(env_steps=0, policy="base", reporting_success=[0, 0, 0, 0]))
        for step, success in zip(steps, TRAINED[a["seed"]]):
            io_lib.append_metrics(path, dict(env_steps=step, policy="agent", reporting_success=success))
    io_lib.write_json(
        root / "agent_at_init.json",
        {"modes": {"sample": {"per_seed": {str(s): {"reporting_success": INIT[s]} for s in seeds}}}},
    )
    return root


def test_difference_is_trained_minus_untrained_over_every_seed_and_episode(tmp_path):
    dirs = [_run_folder(tmp_path / "a", [0]), _run_folder(tmp_path / "b", [1, 2])]
    out = at_init_compare.main([str(d) for d in dirs] + ["--json", str(tmp_path / "out.json")])
    init = np.mean([INIT[s] for s in (0, 1, 2)])
    assert out["seeds"] == [0, 1, 2]
    assert out["untrained"]["value"] == pytest.approx(init)
    assert out["untrained"]["per_seed"] == pytest.approx([np.mean(INIT[s]) for s in (0, 1, 2)])
    assert [p["env_steps"] for p in out["points"]] == [20_000, 40_000]  # the base row is not a point
    for p, point in enumerate(out["points"]):
        trained = np.mean([TRAINED[s][p] for s in (0, 1, 2)])
        diff, low, high = point["minus_untrained"]
        assert diff == pytest.approx(trained - init)
        assert low <= diff <= high
    assert io_lib.read_json(tmp_path / "out.json")["points"][1]["trained"]["value"] == pytest.approx(2 / 3)


def test_rejects_folders_evaluated_at_other_steps_or_without_at_init(tmp_path):
    a = _run_folder(tmp_path / "a", [0])
    b = _run_folder(tmp_path / "b", [1], steps=(20_000, 50_000))
    with pytest.raises(ValueError, match="evaluated at"):
        at_init_compare.main([str(a), str(b)])
    (tmp_path / "c").mkdir()
    with pytest.raises(SystemExit):
        at_init_compare.main([str(tmp_path / "c")])
    with pytest.raises(ValueError, match="not 'mean'"):
        at_init_compare.main([str(a), "--mode", "mean"])
