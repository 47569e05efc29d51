"""Statistics of a sweep's trajectories, shared by the summary and the figures.

Failed trajectories (``metrics["failed"]``) are left out of every statistic and counted in
the failure rate, so that no average is ever NaN. The Theorem 1 check is made on the
trajectories whose disturbance satisfied Assumption 2 along the way (``psi_x_max <= rho1``
and ``psi_z_max <= rho2``): among them, the fraction whose Lyapunov functions stayed inside
the envelope of eq. (34) in both channels (``theorem1_ratio_x`` and ``theorem1_ratio_z``
<= 1 + ``theorem1_tol``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: the error metrics summarised (m)
ERROR_METRICS: tuple[str, ...] = ("max_abs_ex", "max_abs_ez", "rms_ex", "rms_ez")
#: further metrics summarised in summary.json
OTHER_METRICS: tuple[str, ...] = ("max_abs_ex_tail", "max_abs_ez_tail", "peak_u1", "peak_u2",
                                  "theorem1_ratio_x", "theorem1_ratio_z", "psi_x_max",
                                  "psi_z_max")
STATS: tuple[str, ...] = ("mean", "median", "p95", "p99", "max")
#: what the summary and the figures read from the chunk files
SUMMARY_METRICS: tuple[str, ...] = ERROR_METRICS + OTHER_METRICS + (
    "failed", "t_fail", "bound_violation")


def statistics(values: np.ndarray) -> dict[str, float | None]:
    """mean, median, 95th and 99th percentiles (linear interpolation) and max; None for an
    empty set."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return dict.fromkeys(STATS)
    return {"mean": float(np.mean(v)), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95)), "p99": float(np.percentile(v, 99)),
            "max": float(np.max(v))}


def _rate(mask: np.ndarray, among: np.ndarray) -> float | None:
    n = int(np.sum(among))
    return float(np.sum(mask & among)) / n if n else None


def controller_summary(metrics: dict[str, np.ndarray], rho: tuple[float, float],
                       tol: float) -> dict[str, Any]:
    """The statistics of one controller over a set of trajectories."""
    failed = np.asarray(metrics["failed"], bool)
    n = failed.size
    ok = ~failed
    # a trajectory that did not fail has finite metrics; guard anyway, never average a NaN
    finite = np.ones(n, bool)
    for name in ERROR_METRICS:
        finite &= np.isfinite(np.asarray(metrics[name], np.float64))
    nonfinite = ok & ~finite
    ok &= finite
    out: dict[str, Any] = {
        "trajectories": n, "failed": int(np.sum(failed)),
        "failure_rate": float(np.mean(failed)) if n else None,
        "nonfinite_unflagged": int(np.sum(nonfinite)), "included": int(np.sum(ok)),
        "input_bound_violation_rate": _rate(np.asarray(metrics["bound_violation"], bool), ok),
    }
    out["metrics"] = {name: statistics(np.asarray(metrics[name])[ok])
                      for name in ERROR_METRICS + OTHER_METRICS if name in metrics}
    has_x = "psi_x_max" in metrics
    a2 = ok & (np.asarray(metrics["psi_z_max"], np.float64) <= rho[1])
    if has_x:
        a2 &= np.asarray(metrics["psi_x_max"], np.float64) <= rho[0]
    inside_z = np.asarray(metrics["theorem1_ratio_z"], np.float64) <= 1.0 + tol
    inside_x = (np.asarray(metrics["theorem1_ratio_x"], np.float64) <= 1.0 + tol) if has_x \
        else np.zeros(n, bool)
    out["theorem1"] = {
        "assumption2_satisfied": int(np.sum(a2)),
        "checked_channels": "x and z" if has_x else "z only (diagnostics = 'basic')",
        "inside_bound_fraction": _rate(inside_x & inside_z if has_x else inside_z, a2),
        "inside_x_fraction": _rate(inside_x, a2) if has_x else None,
        "inside_z_fraction": _rate(inside_z, a2),
        "failed_with_assumption2_so_far": int(np.sum(failed & (
            np.asarray(metrics["psi_z_max"], np.float64) <= rho[1]) & (
            (np.asarray(metrics["psi_x_max"], np.float64) <= rho[0]) if has_x else True))),
    }
    return out
