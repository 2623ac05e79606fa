"""Summary statistics of evaluation results: budgets, areas under the curve, bootstrap intervals.

Pure numpy functions over per-episode results as runs write them
(`reporting_success` / `reporting_length` in metrics.jsonl). Layout: one method's
data is an array `x[s, ..., e]` over training seeds s and reporting episodes e,
e.g. success[s, p, e] at evaluation point p (env steps `steps[p]`). The reporting
episodes are the same initial states for every seed and every method
(dlsrl_jax/episodes.py): seeds and episodes are *crossed*, and methods are paired
by episode.

Budget rule (`at_budget`): the value at an env-step budget b is the linear
interpolation of the curve between the two evaluation points around b (the
value itself at an evaluation point); b must lie in [steps[0], steps[-1]]:
nothing is extrapolated.

Area under the curve (`normalised_auc`): the integral of that same piecewise
linear curve from steps[0] to b, divided by (b - steps[0]): the mean success over
the budget, in [0, 1] for success curves (a curve constant at c gives c).

Interval (`bootstrap`, `estimate`): a two-way percentile bootstrap over seeds and
episodes. Each replicate draws, with replacement, as many seeds as each method
has (independently per method: different methods' seeds are different runs) and
as many episodes as there are reporting episodes (one draw shared by every seed,
evaluation point and method, since they are the same initial states), and
computes the statistic on the resampled data. The interval is the
(1 - level) / 2 and (1 + level) / 2 percentiles of the replicates (level 0.95:
a 95 % interval). With one seed it is an interval over episodes only and says
nothing about seed-to-seed variation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

DEFAULT_BOOTSTRAP = 4000


def _check_budget(steps: np.ndarray, budget: float) -> None:
    if steps.ndim != 1 or steps.size < 1:
        raise ValueError(f"steps must be a 1-D array of evaluation points, got shape {steps.shape}")
    if np.any(np.diff(steps) <= 0):
        raise ValueError(f"steps must be strictly increasing, got {steps.tolist()}")
    if not steps[0] <= budget <= steps[-1]:
        raise ValueError(
            f"budget {budget:g} is outside the evaluated range [{steps[0]:g}, {steps[-1]:g}] (no extrapolation)"
        )


def at_budget(steps, values, budget: float) -> np.ndarray:
    """values (..., P) at env-step `budget`, linearly interpolated between evaluation points."""
    steps, values = np.asarray(steps, np.float64), np.asarray(values, np.float64)
    _check_budget(steps, budget)
    i = int(np.searchsorted(steps, budget, side="right")) - 1
    if i >= steps.size - 1:
        return values[..., -1]
    w = (budget - steps[i]) / (steps[i + 1] - steps[i])
    return (1.0 - w) * values[..., i] + w * values[..., i + 1]


def normalised_auc(steps, values, budget: float) -> np.ndarray:
    """Area under the piecewise linear curve values(steps) over [steps[0], budget], / (budget - steps[0])."""
    steps, values = np.asarray(steps, np.float64), np.asarray(values, np.float64)
    _check_budget(steps, budget)
    if budget == steps[0]:
        return values[..., 0]
    inside = steps < budget
    xs = np.concatenate([steps[inside], [budget]])
    ys = np.concatenate([values[..., inside], at_budget(steps, values, budget)[..., None]], axis=-1)
    area = np.sum(0.5 * (ys[..., 1:] + ys[..., :-1]) * np.diff(xs), axis=-1)
    return area / (budget - steps[0])


def bootstrap(
    statistic: Callable[..., float],
    methods: Sequence[Sequence[np.ndarray]],
    *,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> np.ndarray:
    """Replicates (n_boot,) of statistic(*resampled methods), resampling seeds and episodes.

    methods: per method a tuple of arrays shaped (S_k, ..., E) (e.g. (success,
    length)); statistic receives one such tuple per method. One seed draw per
    method applies to all its arrays, one episode draw per replicate applies to
    every array of every method.
    """
    methods = [tuple(np.asarray(a) for a in m) for m in methods]
    episodes = {a.shape[-1] for m in methods for a in m}
    if len(episodes) != 1:
        raise ValueError(f"every array needs the same number of episodes (last axis), got {sorted(episodes)}")
    n_ep = episodes.pop()
    for m in methods:
        if len({a.shape[0] for a in m}) != 1:
            raise ValueError("the arrays of one method need the same number of seeds (first axis)")
    rng = np.random.default_rng(seed)
    out = np.empty((n_boot,), np.float64)
    for b in range(n_boot):
        ep = rng.integers(0, n_ep, n_ep)
        draws = []
        for m in methods:
            s = rng.integers(0, m[0].shape[0], m[0].shape[0])
            draws.append(tuple(a[s][..., ep] for a in m))
        out[b] = statistic(*draws)
    return out


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A statistic on all the data, its bootstrap interval, and its value per seed (one method)."""

    value: float
    low: float
    high: float
    per_seed: tuple[float, ...]
    seeds: int
    episodes: int

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def percentile_interval(replicates: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The (1 - level) / 2 and (1 + level) / 2 percentiles, ignoring replicates that are NaN."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level={level} must be in (0, 1)")
    finite = replicates[~np.isnan(replicates)]
    if finite.size == 0:
        return float("nan"), float("nan")
    lo, hi = np.percentile(finite, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def estimate(
    statistic: Callable[..., float],
    arrays: Sequence[np.ndarray],
    *,
    level: float = 0.95,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> Estimate:
    """statistic(*arrays) with its percentile bootstrap interval over seeds and episodes."""
    arrays = tuple(np.asarray(a) for a in arrays)
    reps = bootstrap(lambda method: statistic(*method), [arrays], n_boot=n_boot, seed=seed)
    low, high = percentile_interval(reps, level)
    per_seed = tuple(float(statistic(*(a[s : s + 1] for a in arrays))) for s in range(arrays[0].shape[0]))
    return Estimate(
        value=float(statistic(*arrays)),
        low=low,
        high=high,
        per_seed=per_seed,
        seeds=int(arrays[0].shape[0]),
        episodes=int(arrays[0].shape[-1]),
    )


def compare(
    contrast: Callable[[tuple, tuple], float],
    a: Sequence[np.ndarray],
    b: Sequence[np.ndarray],
    *,
    level: float = 0.95,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> tuple[float, float, float]:
    """contrast(a, b) (e.g. a difference or a ratio of two methods' statistics) and its interval.

    Paired by episode: one episode draw per replicate serves both methods; their
    seeds are drawn independently.
    """
    a, b = tuple(np.asarray(x) for x in a), tuple(np.asarray(y) for y in b)
    low, high = percentile_interval(bootstrap(contrast, [a, b], n_boot=n_boot, seed=seed), level)
    return float(contrast(a, b)), low, high


def difference(
    statistic: Callable[..., float],
    a: Sequence[np.ndarray],
    b: Sequence[np.ndarray],
    *,
    level: float = 0.95,
    n_boot: int = DEFAULT_BOOTSTRAP,
    seed: int = 0,
) -> tuple[float, float, float]:
    """statistic(a) - statistic(b) and its interval, paired by episode (one shared episode draw)."""
    return compare(lambda x, y: statistic(*x) - statistic(*y), a, b, level=level, n_boot=n_boot, seed=seed)


# ---- statistics of one method's arrays (the `statistic` arguments above) -------------------------


def mean_of(success: np.ndarray) -> float:
    """Mean over every seed and episode (success rate, or mean episode length)."""
    return float(np.mean(success))


def mean_over_successes(success: np.ndarray, length: np.ndarray) -> float:
    """Mean episode length over the successful episodes only (NaN when none succeeded)."""
    n = float(np.sum(success))
    return float(np.sum(length * success) / n) if n > 0 else float("nan")


def fluctuation(success: np.ndarray) -> float:
    """Mean absolute change of a seed's success between consecutive evaluations (success (S, P, E))."""
    per_seed = np.mean(success, axis=-1)
    return float(np.mean(np.abs(np.diff(per_seed, axis=1)))) if per_seed.shape[1] > 1 else float("nan")


def fall_after_peak(success: np.ndarray) -> float:
    """Peak of the mean curve (success (S, P, E), over seeds and episodes) minus its lowest value after
    the peak: how far a setting falls back once it got best (0 for a curve that never falls)."""
    curve = np.mean(success, axis=(0, 2))
    peak = int(np.argmax(curve))
    return float(curve[peak] - np.min(curve[peak:]))


def curve_at_budget(steps, budget: float) -> Callable[[np.ndarray], float]:
    """statistic(success (S, P, E)): the mean curve over seeds and episodes, at `budget`."""
    return lambda success: float(at_budget(steps, np.mean(success, axis=(0, 2)), budget))


def curve_auc(steps, budget: float) -> Callable[[np.ndarray], float]:
    """statistic(success (S, P, E)): normalised area under the mean curve over [steps[0], budget]."""
    return lambda success: float(normalised_auc(steps, np.mean(success, axis=(0, 2)), budget))
