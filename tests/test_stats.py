"""dlsrl_jax/stats.py on data whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from dlsrl_jax import stats


def test_budget_interpolation_rule():
    steps, values = [0, 10, 20], np.array([0.2, 0.6, 0.4])
    assert stats.at_budget(steps, values, 10) == pytest.approx(0.6)  # an evaluation point: its value
    assert stats.at_budget(steps, values, 5) == pytest.approx(0.4)  # linear between points
    assert stats.at_budget(steps, values, 15) == pytest.approx(0.5)
    assert stats.at_budget(steps, values, 20) == pytest.approx(0.4) and stats.at_budget(steps, values, 0) == 0.2
    both = stats.at_budget(steps, np.stack([values, 1 - values]), 5)  # leading axes broadcast
    np.testing.assert_allclose(both, [0.4, 0.6])
    with pytest.raises(ValueError, match="outside the evaluated range"):
        stats.at_budget(steps, values, 21)
    with pytest.raises(ValueError, match="strictly increasing"):
        stats.at_budget([0, 10, 10], values, 5)


def test_auc_of_known_curves():
    assert stats.normalised_auc([0, 5, 10], [0.3, 0.3, 0.3], 10) == pytest.approx(0.3)  # constant c -> c
    assert stats.normalised_auc([0, 10], [0.0, 1.0], 10) == pytest.approx(0.5)  # a ramp -> one half
    assert stats.normalised_auc([0, 10], [0.0, 1.0], 5) == pytest.approx(0.25)  # half the ramp
    assert stats.normalised_auc([0, 1, 2, 3], [0, 0, 1, 1], 3) == pytest.approx(0.5)  # a step at 1.5
    # faster adaptation has the larger area at the same final success
    fast = stats.normalised_auc([0, 1, 2], [0.2, 0.9, 0.9], 2)
    slow = stats.normalised_auc([0, 1, 2], [0.2, 0.2, 0.9], 2)
    assert fast == pytest.approx((0.55 + 0.9) / 2) and slow == pytest.approx((0.2 + 0.55) / 2)
    assert stats.normalised_auc([0, 10], [0.4, 1.0], 0) == pytest.approx(0.4)


def test_bootstrap_over_episodes_matches_the_binomial_interval():
    success = np.zeros((1, 400))
    success[0, :200] = 1.0  # p = 0.5 over 400 episodes, one seed
    est = stats.estimate(stats.mean_of, [success], n_boot=4000)
    half = 1.96 * np.sqrt(0.25 / 400)
    assert est.value == 0.5 and est.seeds == 1 and est.episodes == 400
    assert est.low == pytest.approx(0.5 - half, abs=0.01) and est.high == pytest.approx(0.5 + half, abs=0.01)
    const = stats.estimate(stats.mean_of, [np.full((3, 50), 0.7)])
    assert (const.low, const.value, const.high) == pytest.approx((0.7, 0.7, 0.7))


def test_bootstrap_resamples_seeds():
    """Two seeds at 20 % and 80 % on every episode: seed draws give 0.2, 0.5, 0.8 w.p. 1/4, 1/2, 1/4."""
    success = np.repeat(np.array([[0.2], [0.8]]), 30, axis=1)
    est = stats.estimate(stats.mean_of, [success], n_boot=4000)
    assert (est.low, est.value, est.high) == pytest.approx((0.2, 0.5, 0.8))
    assert est.per_seed == pytest.approx((0.2, 0.8))


def test_paired_difference_shares_the_episode_draw():
    rng = np.random.default_rng(0)
    a = (rng.random((1, 200)) < 0.5).astype(float)
    # the same episodes, one more success: a replicate's difference is k / 200 with k the times that
    # episode was drawn (never negative, rarely above 3 / 200)
    b = a.copy()
    b[0, np.argmin(a[0])] = 1.0
    value, low, high = stats.difference(stats.mean_of, [b], [a], n_boot=500)
    assert value == pytest.approx(0.005) and low == 0.0 and high <= 0.02
    # unpaired data of the same success rates give a wide interval
    c = rng.permutation(a[0])[None]
    _, low_u, high_u = stats.difference(stats.mean_of, [c], [a], n_boot=500)
    assert high_u - low_u > 0.1


def test_mean_length_over_successful_episodes():
    success = np.array([[1.0, 0.0, 1.0, 0.0]])
    length = np.array([[100.0, 300.0, 50.0, 300.0]])
    assert stats.mean_over_successes(success, length) == pytest.approx(75.0)
    assert np.isnan(stats.mean_over_successes(np.zeros((1, 4)), length))
    est = stats.estimate(stats.mean_over_successes, [success, length], n_boot=500)
    assert 50.0 <= est.low <= est.value <= est.high <= 100.0  # NaN replicates (no success drawn) are left out


def test_curve_statistics_and_errors():
    steps = [0, 10, 20]
    success = np.zeros((2, 3, 4))
    success[:, 1:, :2] = 1.0  # 0 % at 0, 50 % at 10 and 20
    assert stats.curve_at_budget(steps, 5)(success) == pytest.approx(0.25)
    assert stats.curve_auc(steps, 20)(success) == pytest.approx((0.25 + 0.5) / 2)
    steady = np.zeros((2, 3, 4))
    steady[:, 1, :] = 1.0  # 0 -> 100 -> 0 %: each seed moves by 1 between consecutive evaluations
    assert stats.fluctuation(steady) == pytest.approx(1.0) and stats.fluctuation(success) == pytest.approx(0.25)
    value, low, high = stats.compare(lambda a, b: stats.mean_of(*a) / stats.mean_of(*b), [success + 1], [success + 1])
    assert (value, low, high) == pytest.approx((1.0, 1.0, 1.0))  # a ratio of a method with itself
    with pytest.raises(ValueError, match="same number of episodes"):
        stats.bootstrap(stats.mean_of, [[np.zeros((1, 3))], [np.zeros((1, 4))]])
    with pytest.raises(ValueError, match="level"):
        stats.percentile_interval(np.zeros(3), 1.5)


def test_fall_after_the_peak_reads_the_whole_curve():
    # one seed, 4 evaluations of 2 episodes: 0.5 -> 1.0 (peak) -> 0.5 -> 1.0
    success = np.asarray([[[0, 1], [1, 1], [0, 1], [1, 1]]], float)
    assert stats.fall_after_peak(success) == 0.5
    assert stats.fall_after_peak(np.asarray([[[0, 0], [0, 1], [1, 1]]], float)) == 0.0  # never falls
