"""The numbers an experiment reports, computed once from its arms (dlsrl_jax/stats.py).

Per arm: the success curve (mean and 95 % interval at every evaluation), success
at the env-step budgets, the normalised area under the success curve up to the
last budget, the fluctuation between consecutive evaluations, and at the last
evaluation success and mean episode length (all episodes, successful ones only),
each with its per-seed values; success on the selection episodes at the last
budget (for choosing settings, never reported as a result), and the fall after the
peak (the mean curve's peak minus its lowest value after it) on both families. Per comparison (arm
vs reference arm on one task): paired differences, and for episode lengths the
relative reduction.
The frozen base policy is one evaluation; as a curve it is constant.
The result is plain JSON (summary.json); tables and figures are drawn from it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dlsrl_jax import stats
from dlsrl_jax.experiments.collect import Arm

BAND_BOOTSTRAP = 1000  # replicates per point of a figure's band (the tables use stats' default)


def _success_at(arm: Arm, budget: float) -> Callable[[np.ndarray], float]:
    """statistic(success) of the arm's curve at `budget` (a frozen base policy is constant)."""
    if arm.is_base:
        return lambda success: float(np.mean(success[:, 0]))
    return stats.curve_at_budget(arm.steps, budget)


def _auc(arm: Arm, budget: float) -> Callable[[np.ndarray], float]:
    if arm.is_base:
        return lambda success: float(np.mean(success[:, 0]))
    return stats.curve_auc(arm.steps, budget)


def _final(statistic):
    """A statistic of (success, length) at the arm's last evaluation."""
    return lambda success, length: statistic(success[:, -1], length[:, -1])


FINAL_STATISTICS = {
    "success": _final(lambda s, length: stats.mean_of(s)),
    "length": _final(lambda s, length: stats.mean_of(length)),
    "length_successful": _final(stats.mean_over_successes),
}


def reached(arm: Arm, budget: float) -> bool:
    return arm.is_base or arm.steps[0] <= budget <= arm.steps[-1]


def arm_summary(arm: Arm, budgets: list[float]) -> dict:
    """Every number of one arm, as JSON (Estimate dicts; None where a budget was not reached)."""
    est = lambda fn, *arrays, **kw: stats.estimate(fn, arrays, **kw).to_json()  # noqa: E731
    curve = [est(stats.mean_of, arm.success[:, p], n_boot=BAND_BOOTSTRAP) for p in range(arm.steps.size)]
    at = {str(int(b)): est(_success_at(arm, b), arm.success) if reached(arm, b) else None for b in budgets}
    last = budgets[-1]
    out = dict(
        env=arm.env,
        label=arm.label,
        algo=arm.algo,
        seeds=list(arm.seeds),
        complete=arm.complete,
        episodes=int(arm.success.shape[-1]),
        steps=arm.steps.tolist(),
        curve=curve,
        at_budget=at,
        auc=est(_auc(arm, last), arm.success) if reached(arm, last) else None,
        auc_budget=last,
        final_steps=float(arm.steps[-1]),
    )
    has_selection = arm.selection is not None and reached(arm, last)
    out["selection_at_last_budget"] = est(_success_at(arm, last), arm.selection) if has_selection else None
    out["fluctuation"] = None if arm.is_base or arm.steps.size < 2 else est(stats.fluctuation, arm.success)
    # judged over the whole budget: how far the curve falls after its peak (reporting; selection)
    out["fall_after_peak"] = None if arm.is_base else est(stats.fall_after_peak, arm.success)
    out["selection_fall_after_peak"] = (
        est(stats.fall_after_peak, arm.selection) if has_selection and not arm.is_base else None
    )
    out.update({name: est(fn, arm.success, arm.length) for name, fn in FINAL_STATISTICS.items()})
    return out


def _contrast(fa, fb, kind: str):
    if kind == "difference":
        return lambda a, b: fa(*a) - fb(*b)
    return lambda a, b: 1.0 - fa(*a) / fb(*b)  # relative reduction (of an episode length)


def compare_arms(arm: Arm, ref: Arm, budgets: list[float]) -> dict:
    """Paired contrasts of `arm` against `ref` on the same task (same reporting episodes)."""
    last = budgets[-1]
    both = reached(arm, last) and reached(ref, last)
    out = {"arm": arm.label, "reference": ref.label, "env": arm.env}

    def contrast(fa, fb, kind="difference", with_length=False):
        a = (arm.success, arm.length) if with_length else (arm.success,)
        b = (ref.success, ref.length) if with_length else (ref.success,)
        return list(stats.compare(_contrast(fa, fb, kind), a, b))

    out["success_at_last_budget"] = contrast(_success_at(arm, last), _success_at(ref, last)) if both else None
    out["auc"] = contrast(_auc(arm, last), _auc(ref, last)) if both else None
    with_selection = both and arm.selection is not None and ref.selection is not None
    out["selection_at_last_budget"] = (
        list(
            stats.compare(
                lambda a, b: _success_at(arm, last)(*a) - _success_at(ref, last)(*b), (arm.selection,), (ref.selection,)
            )
        )
        if with_selection
        else None
    )
    # At the last evaluation, which for a run still going is an earlier budget than its reference's:
    # compared only once both arms have reached the last budget.
    finals = {
        "final_success": ("success", "difference"),
        "length_reduction": ("length", "reduction"),
        "length_successful_reduction": ("length_successful", "reduction"),
    }
    for key, (name, kind) in finals.items():
        fn = FINAL_STATISTICS[name]
        out[key] = contrast(fn, fn, kind, with_length=True) if both else None
    return out


def summarise(arms: list[Arm], budgets: dict[str, list[float]], comparisons: tuple[tuple[str, str], ...]) -> dict:
    """{"arms": [...], "comparisons": [...]} for every task with results."""
    by_key = {(a.env, a.label): a for a in arms}
    out = {"arms": [arm_summary(a, budgets[a.env]) for a in arms], "comparisons": []}
    for env in dict.fromkeys(a.env for a in arms):
        for label, ref in comparisons:
            if (env, label) in by_key and (env, ref) in by_key:
                out["comparisons"].append(compare_arms(by_key[(env, label)], by_key[(env, ref)], budgets[env]))
    return out
