"""Comparison of gain sets on the held-out test batch and on the paper's Section 5 scenario.

Every gain set is loaded into a :class:`fasjax.Config` by ``cfg.replace(...)`` (the same path
as ``fj.load_gains``), so it is validated again, and simulated with the public API
(``fj.simulate_batch``, ``fj.simulate``), independently of the tuner's own loss code path.
Statistics over a batch leave failed trajectories out and report the failure rate instead.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import fasjax as fj

from .problem import Problem, sample_batch

PAPER_EPSILON = 1e-5

#: (key, column header, format) of the test-batch table
TEST_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("loss", "test loss", ".4g"), ("max_abs_ex", "max abs ex (m)", ".4f"),
    ("max_abs_ez", "max abs ez (m)", ".4f"), ("rms_ex", "RMS ex (m)", ".4f"),
    ("rms_ez", "RMS ez (m)", ".4f"), ("peak_u1", "peak u1 (m/s^2)", ".1f"),
    ("peak_u2", "peak u2 (rad/s^2)", ".1f"), ("violation_rate", "violation rate", ".3f"),
    ("failure_rate", "failure rate", ".3f"), ("bound", "Thm 1 bound eps/mu", ".3g"),
    ("theorem1_z_held", "Thm 1 z held", ".3f"), ("theorem1_x_held", "Thm 1 x held", ".3f"))
SECTION5_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("max_abs_ex", "max abs ex (m)", ".4f"), ("max_abs_ez", "max abs ez (m)", ".4f"),
    ("rms_ex", "RMS ex (m)", ".4f"), ("rms_ez", "RMS ez (m)", ".4f"),
    ("peak_u1", "peak u1 (m/s^2)", ".1f"), ("peak_u2", "peak u2 (rad/s^2)", ".1f"),
    ("violation_fraction", "violation fraction", ".3f"), ("failed", "failed", ""),
    ("bound", "Thm 1 bound eps/mu", ".3g"), ("theorem1_ratio_z", "V_z/envelope", ".3g"),
    ("theorem1_ratio_x", "V_x/envelope", ".3g"))


def paper_gain_sets(mu: float) -> dict[str, dict[str, Any]]:
    """The paper's two hand-chosen gain sets (eps = 1e-5, the spec's mu)."""
    return {"printed": {"x_poles": fj.PRINTED_X_POLES, "z_poles": fj.PRINTED_Z_POLES,
                        "epsilon": PAPER_EPSILON, "mu": mu},
            "stated": {"x_poles": fj.STATED_X_POLES, "z_poles": fj.STATED_Z_POLES,
                       "epsilon": PAPER_EPSILON, "mu": mu}}


def _stat(values: np.ndarray, ok: np.ndarray, how: str) -> float:
    v = np.asarray(values, float)[ok]
    if v.size == 0:
        return math.nan
    return float(np.max(v) if how == "max" else np.mean(v))


def evaluate_test(problem: Problem, values: dict[str, Any], seed: int,
                  batch: int) -> dict[str, float]:
    """The test-batch row for one gain set: means over surviving trajectories (errors),
    maxima (input peaks), rates, the loss of the spec (failures included)."""
    spec = problem.spec
    s = spec.simulation
    cfg = problem.cfg.replace(**values)
    x0s, dist, plants = sample_batch(spec, seed, batch)
    out = fj.simulate_batch(cfg, x0s, dist, plants=plants, t_final=s.t_final, dt=s.dt,
                            diagnostics="lyapunov", block=s.block, dtype=s.precision)
    m = out.metrics
    ok = ~out.failed
    with jax.enable_x64(True):
        loss, _ = problem.loss({k: jnp.asarray(v) for k, v in m.items()}, problem.context())
    row = {"loss": float(loss)}
    for k in ("max_abs_ex", "max_abs_ez", "rms_ex", "rms_ez"):
        row[k] = _stat(m[k], ok, "mean")
    for k in ("peak_u1", "peak_u2"):
        row[k] = _stat(m[k], ok, "max")
    row["violation_rate"] = float(np.mean(m["bound_violation"]))
    row["failure_rate"] = float(np.mean(out.failed))
    row["bound"] = values["epsilon"] / values["mu"]
    row["theorem1_z_held"] = _stat(np.asarray(m["theorem1_ratio_z"]) <= 1.0, ok, "mean")
    row["theorem1_x_held"] = _stat(np.asarray(m["theorem1_ratio_x"]) <= 1.0, ok, "mean")
    return row


def evaluate_section5(problem: Problem, values: dict[str, Any], *, sampled: bool,
                      t_final: float) -> dict[str, float]:
    """The paper's Section 5 scenario (rest at the origin, nominal plant, d = 0.02 sin(pi t))
    with the spec's sample-and-hold period (``sampled``) or a continuous-time law at 1 ms."""
    cfg = problem.cfg.replace(**values, disturbance=fj.paper_disturbance(), plant=None)
    dt = problem.spec.simulation.dt
    if not sampled:
        cfg, dt = cfg.replace(control_period=None), 1e-3
    res = fj.simulate(cfg, np.zeros(6), t_final=t_final, dt=dt, save_every=1,
                      diagnostics="lyapunov", dtype=problem.spec.simulation.precision)
    m = res.metrics
    row = {k: float(m[k]) for k, _, _ in SECTION5_COLUMNS if k in m}
    row["failed"] = bool(m["failed"])
    row["bound"] = values["epsilon"] / values["mu"]
    return row


def _fmt(v: Any, f: str) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float) and math.isnan(v):
        return "n/a"
    return format(v, f) if f else str(v)


def markdown_table(rows: dict[str, dict[str, Any]],
                   columns: tuple[tuple[str, str, str], ...]) -> str:
    """A Markdown table: one row per gain set."""
    head = "| gains | " + " | ".join(c[1] for c in columns) + " |"
    sep = "|---|" + "---|" * len(columns)
    body = ["| " + name + " | " + " | ".join(_fmt(r.get(k, math.nan), f) for k, _, f in
                                             columns) + " |" for name, r in rows.items()]
    return "\n".join([head, sep] + body)


def verdict(test_rows: dict[str, dict[str, Any]], batch: int, seed: int) -> str:
    """One plain sentence per paper gain set: are the tuned gains better on the test batch?"""
    tuned = test_rows["tuned"]
    out = []
    for ref in ("printed", "stated"):
        if ref not in test_rows:
            continue
        r = test_rows[ref]
        a, b = tuned["loss"], r["loss"]
        change = (a - b) / abs(b) * 100 if b else math.nan
        better = "better" if a < b else "not better"
        rms_t = math.hypot(tuned["rms_ex"], tuned["rms_ez"])
        rms_r = math.hypot(r["rms_ex"], r["rms_ez"])
        out.append(
            f"On the held-out test batch ({batch} trajectories, seed {seed}), the tuned gains "
            f"are {better} than the paper's {ref} gains: test loss {a:.4g} against {b:.4g} "
            f"({change:+.1f} %); combined RMS error {rms_t:.4f} m against {_fmt(rms_r, '.4f')} "
            f"m; failure rate {tuned['failure_rate']:.3f} against {r['failure_rate']:.3f}; "
            f"input-bound violation rate {tuned['violation_rate']:.3f} against "
            f"{r['violation_rate']:.3f}.")
    return "\n".join(out)
