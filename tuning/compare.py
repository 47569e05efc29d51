"""Comparison of gain sets on the held-out test batch and on the paper's Section 5 scenario.

Every gain set is loaded into a :class:`fasjax.Config` by ``cfg.replace(...)`` (the same path
as ``fj.load_gains``), so it is validated again, and simulated with the public API
(``fj.simulate_batch``, ``fj.simulate``), independently of the tuner's own loss code path.
Statistics over a batch leave failed trajectories out and say how many; the test loss counts
every trajectory (a failure by the loss's failure term). The verdict names the gain set with
the lowest held-out loss, whichever it is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import fasjax as fj

from .problem import Problem, initial_errors, sample_batch

PAPER_EPSILON = 1e-5

#: (key, column header, format) of the test-batch table
TEST_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("loss", "test loss", ".4g"), ("rms_ex_tail", "RMS e_x after t_settle (m)", ".3g"),
    ("rms_ez_tail", "RMS e_z after t_settle (m)", ".3g"),
    ("max_abs_ex_tail", "max e_x after t_settle (m)", ".3g"),
    ("max_abs_ez_tail", "max e_z after t_settle (m)", ".3g"),
    ("peak_u1", "peak u1 (m/s^2)", ".1f"), ("peak_u2", "peak u2 (rad/s^2)", ".1f"),
    ("violation_rate", "share beyond the input bound", ".3f"),
    ("failure_rate", "failure rate", ".3f"), ("theorem1_z_held", "Thm 1 z held", ".3f"))
SECTION5_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("max_abs_ex", "max abs ex (m)", ".4f"), ("max_abs_ez", "max abs ez (m)", ".4f"),
    ("rms_ex", "RMS ex (m)", ".4f"), ("rms_ez", "RMS ez (m)", ".4f"),
    ("peak_u1", "peak u1 (m/s^2)", ".1f"), ("peak_u2", "peak u2 (rad/s^2)", ".1f"),
    ("violation_fraction", "violation fraction", ".3f"), ("failed", "failed", ""),
    ("theorem1_ratio_z", "V_z/envelope", ".3g"), ("theorem1_ratio_x", "V_x/envelope", ".3g"))


def paper_gain_sets(mu: float) -> dict[str, dict[str, Any]]:
    """The paper's two hand-chosen gain sets (eps = 1e-5, the spec's mu, Q = I)."""
    return {"paper printed": {"x_poles": fj.PRINTED_X_POLES, "z_poles": fj.PRINTED_Z_POLES,
                              "epsilon": PAPER_EPSILON, "mu": mu, "Q_x": None, "Q_z": None},
            "paper stated": {"x_poles": fj.STATED_X_POLES, "z_poles": fj.STATED_Z_POLES,
                             "epsilon": PAPER_EPSILON, "mu": mu, "Q_x": None, "Q_z": None}}


def _stat(values: np.ndarray, ok: np.ndarray, how: str) -> float:
    v = np.asarray(values, float)[ok]
    if v.size == 0:
        return math.nan
    return float(np.max(v) if how == "max" else np.mean(v))


def evaluate_test(problem: Problem, values: Mapping[str, Any], seed: int,
                  batch: int) -> dict[str, Any]:
    """The test-batch row for one gain set: means over the trajectories that did not fail
    (errors), maxima (input peaks), the share of trajectories beyond the input bound, the
    failure rate and the loss of the spec over every trajectory; ``failed`` counts the
    trajectories the statistics leave out."""
    spec = problem.spec
    s = spec.simulation
    cfg = problem.cfg.replace(**values)
    x0s, dist, plants = sample_batch(spec, seed, batch)
    out = fj.simulate_batch(cfg, x0s, dist, plants=plants, t_final=s.t_final, dt=s.dt,
                            diagnostics="basic", block=s.block, dtype=s.precision,
                            t_settle=s.t_settle)
    m = out.metrics
    ok = ~out.failed
    ctx = problem.context(e0=initial_errors(x0s))
    with jax.enable_x64(True):
        loss, _ = problem.loss({k: jnp.asarray(v) for k, v in m.items()}, ctx)
    row: dict[str, Any] = {"loss": float(loss), "failed": int(np.sum(out.failed)), "n": batch}
    for k in ("rms_ex_tail", "rms_ez_tail", "max_abs_ex_tail", "max_abs_ez_tail"):
        row[k] = _stat(m[k], ok, "mean")
    for k in ("peak_u1", "peak_u2"):
        row[k] = _stat(m[k], ok, "max")
    row["violation_rate"] = float(np.mean(np.asarray(m["bound_violation"], bool) & ok))
    row["failure_rate"] = float(np.mean(out.failed))
    row["theorem1_z_held"] = _stat(np.asarray(m["theorem1_ratio_z"]) <= 1.0, ok, "mean")
    return row


def evaluate_section5(problem: Problem, values: Mapping[str, Any], *, sampled: bool,
                      t_final: float) -> dict[str, Any]:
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
    return row


def _fmt(v: Any, f: str) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if v is None or isinstance(v, float) and math.isnan(v):
        return "n/a"
    return format(v, f) if f else str(v)


def markdown_table(rows: Mapping[str, Mapping[str, Any]],
                   columns: tuple[tuple[str, str, str], ...]) -> str:
    """A Markdown table: one row per gain set. Error statistics that leave failed
    trajectories out are marked with the count left out (never a survivor's RMS presented as
    the set's)."""
    head = "| gains | " + " | ".join(c[1] for c in columns) + " |"
    sep = "|---|" + "---|" * len(columns)
    body = []
    for name, r in rows.items():
        cells = []
        for k, _, f in columns:
            cell = _fmt(r.get(k, math.nan), f)
            if r.get("failed") and k not in ("loss", "failure_rate", "violation_rate") and \
                    isinstance(r.get("failed"), int) and not isinstance(r.get("failed"), bool):
                cell += f" ({r['failed']} failed left out)" if cell != "n/a" else \
                    " (all failed)"
            cells.append(cell)
        body.append("| " + name + " | " + " | ".join(cells) + " |")
    return "\n".join([head, sep] + body)


def verdict(test_rows: Mapping[str, Mapping[str, Any]], batch: int, seed: int) -> str:
    """One sentence naming the gain set with the lowest held-out test loss, by how much it
    beats the next best, and where it stands against the paper's gains."""
    ranked = sorted(test_rows.items(), key=lambda kv: kv[1]["loss"])
    (best, b), (second, s2) = ranked[0], ranked[1] if len(ranked) > 1 else ranked[0]
    gap = (s2["loss"] - b["loss"]) / abs(s2["loss"]) * 100 if s2["loss"] else math.nan
    text = (f"On the held-out test batch ({batch} trajectories, seed {seed}) the lowest loss "
            f"is {best}'s: {b['loss']:.4g}, {gap:.1f} % below the next best ({second}, "
            f"{s2['loss']:.4g}); its share of trajectories beyond the input bound is "
            f"{b['violation_rate']:.3f} and its failure rate {b['failure_rate']:.3f}.")
    for ref in ("paper printed", "paper stated"):
        if ref in test_rows and ref != best:
            r = test_rows[ref]
            text += (f" Against the {ref} gains: loss {r['loss']:.4g} "
                     f"({(b['loss'] - r['loss']) / abs(r['loss']) * 100:+.1f} %), failure rate "
                     f"{r['failure_rate']:.3f}, share beyond the bound "
                     f"{r['violation_rate']:.3f}.")
    return text
