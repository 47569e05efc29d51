"""The report of a finished sweep: ``summary.json``, ``report.md`` and the figures.

The statistics are those of :mod:`fasjax.sweep.statistics` (failed trajectories left out of
every statistic and counted in the failure rate; the Theorem 1 check among the trajectories
that satisfied Assumption 2, with the bounds of ``[setup] rho``).
"""

from __future__ import annotations

import pathlib
from typing import Any

import numpy as np

from .._io import atomic_write_json, atomic_write_text
from .._schemas import SWEEP_FORMAT as SUMMARY_FORMAT
from .figures import write_figures
from .spec import SweepSpec
from .statistics import ERROR_METRICS, STATS, SUMMARY_METRICS, controller_summary
from .store import load_results


def summarize(spec: SweepSpec, results: dict[str, Any]) -> dict[str, Any]:
    """The summary dictionary (what summary.json holds) from :func:`load_results` data."""
    rho = tuple(spec.config(0).rho)
    tol = spec.theorem1_tol
    doc: dict[str, Any] = {
        "format": SUMMARY_FORMAT, "spec_hash": spec.hash, "name": spec.name,
        "scenarios": spec.n_trajectories, "samples_per_cell": spec.samples,
        "cells": spec.n_cells, "horizon_s": spec.horizon, "dt_s": spec.dt,
        "precision": spec.precision, "rho": list(rho), "theorem1_tol": tol,
        "controllers": {lab: controller_summary(m, rho, tol)
                        for lab, m in results["metrics"].items()},
    }
    if spec.grid:
        cells = []
        for i, cell in enumerate(spec.cells):
            sel = results["cell"] == i
            cells.append({"cell": i, "values": cell, "controllers": {
                lab: _cell_summary({k: v[sel] for k, v in m.items()}, rho, tol)
                for lab, m in results["metrics"].items()}})
        doc["grid"] = {"axes": [a["axis"] for a in spec.grid], "cells": cells}
    return doc


def _cell_summary(metrics: dict[str, np.ndarray], rho: tuple, tol: float) -> dict[str, Any]:
    full = controller_summary(metrics, rho, tol)
    return {"failure_rate": full["failure_rate"],
            "input_bound_violation_rate": full["input_bound_violation_rate"],
            "theorem1_inside_fraction": full["theorem1"]["inside_bound_fraction"],
            **{f"{name}_{s}": full["metrics"][name][s] for name in ERROR_METRICS
               for s in ("mean", "median", "p95")}}


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None:
        return "—"
    return f"{100 * v:.2f} %" if pct else f"{v:.4g}"


def _best(doc: dict[str, Any], metric: str, stat: str) -> tuple[str, float] | None:
    """The controller with the lowest ``stat`` of ``metric`` and that value."""
    vals = [(lab, c["metrics"][metric][stat]) for lab, c in doc["controllers"].items()
            if c["metrics"].get(metric, {}).get(stat) is not None]
    return min(vals, key=lambda kv: kv[1]) if vals else None


def findings_markdown(doc: dict[str, Any]) -> list[str]:
    """The report's opening: which controller tracks best, how often each failed or broke
    the input bound, whether Theorem 1's bound held, and the grid's worst cell."""
    out = ["## Findings", ""]
    for metric, what in (("max_abs_ex", "max |x − x*|"), ("max_abs_ez", "max |z − z*|")):
        best = _best(doc, metric, "p95")
        if best is not None:
            others = "; ".join(f"{lab} {_fmt(c['metrics'][metric]['p95'])} m"
                               for lab, c in doc["controllers"].items() if lab != best[0])
            out.append(f"- Lowest 95th percentile of {what}: **{best[0]}**, {_fmt(best[1])} m"
                       + (f" (against {others})" if others else "") + ".")
    for lab, c in doc["controllers"].items():
        t = c["theorem1"]
        inside = t["inside_bound_fraction"]
        out.append(f"- `{lab}`: {_fmt(c['failure_rate'], True)} of the trajectories failed "
                   f"({c['failed']} of {c['trajectories']}), "
                   f"{_fmt(c['input_bound_violation_rate'], True)} of the others exceeded the "
                   "input bound; " + (
                       f"Theorem 1's bound held on {_fmt(inside, True)} of the "
                       f"{t['assumption2_satisfied']} trajectories that satisfied Assumption 2"
                       if inside is not None else
                       "no trajectory satisfied Assumption 2, so Theorem 1 was not checked")
                   + ".")
    if "grid" in doc:
        axes = doc["grid"]["axes"]
        for lab in doc["controllers"]:
            cells = [c for c in doc["grid"]["cells"]
                     if c["controllers"][lab]["max_abs_ex_p95"] is not None]
            if not cells:
                continue
            worst = max(cells, key=lambda c: (c["controllers"][lab]["failure_rate"] or 0.0,
                                              c["controllers"][lab]["max_abs_ex_p95"]))
            where = ", ".join(f"{a} = {worst['values'][a]:g}" for a in axes)
            w = worst["controllers"][lab]
            out.append(f"- Hardest grid cell for `{lab}`: {where} (failure rate "
                       f"{_fmt(w['failure_rate'], True)}, 95th percentile of max |x − x*| "
                       f"{_fmt(w['max_abs_ex_p95'])} m).")
    return out + [""]


def report_markdown(spec: SweepSpec, doc: dict[str, Any], figures: list[str]) -> str:
    """report.md: the findings, the headline tables, the Theorem 1 check, grid tables,
    figure links."""
    lines = [f"# Sweep report: {spec.name}", "",
             f"{doc['scenarios']} scenarios ({doc['cells']} cell(s) x {spec.samples}), horizon "
             f"{spec.horizon:g} s, dt {spec.dt:g} s, {spec.precision}, seed {spec.seed}; "
             f"spec hash `{spec.hash[:16]}`.", "", *findings_markdown(doc), "## Details", "",
             "Failed trajectories are excluded from the statistics and counted in the "
             "failure rate. Input-bound violations are counted among the trajectories that "
             "did not fail.", "",
             "| controller | failure rate | input-bound violations | Assumption 2 held | "
             "inside Theorem 1 bound |", "|---|---|---|---|---|"]
    for lab, c in doc["controllers"].items():
        t = c["theorem1"]
        lines.append(f"| {lab} | {_fmt(c['failure_rate'], True)} ({c['failed']}) | "
                     f"{_fmt(c['input_bound_violation_rate'], True)} | "
                     f"{t['assumption2_satisfied']} | {_fmt(t['inside_bound_fraction'], True)} |")
    lines += ["", f"Assumption 2: psi_x_max <= rho1 = {doc['rho'][0]:g} and psi_z_max <= rho2 "
              f"= {doc['rho'][1]:g}; inside the bound: theorem1_ratio_x and _z <= 1 + "
              f"{doc['theorem1_tol']:g} (channels checked: "
              f"{next(iter(doc['controllers'].values()))['theorem1']['checked_channels']}).",
              ""]
    for name in ERROR_METRICS:
        lines += [f"## {name} (m)", "", "| controller | mean | median | p95 | p99 | max |",
                  "|---|---|---|---|---|---|"]
        for lab, c in doc["controllers"].items():
            s = c["metrics"][name]
            lines.append(f"| {lab} | " + " | ".join(_fmt(s[k]) for k in STATS) + " |")
        lines.append("")
    if "grid" in doc:
        axes = doc["grid"]["axes"]
        lines += ["## Grid", "", "| " + " | ".join(axes) + " | controller | failure rate | "
                  "p95 max_abs_ex | p95 max_abs_ez | inside Theorem 1 |",
                  "|" + "---|" * (len(axes) + 5)]
        for cell in doc["grid"]["cells"]:
            for lab, c in cell["controllers"].items():
                lines.append("| " + " | ".join(f"{cell['values'][a]:g}" for a in axes) +
                             f" | {lab} | {_fmt(c['failure_rate'], True)} | "
                             f"{_fmt(c['max_abs_ex_p95'])} | {_fmt(c['max_abs_ez_p95'])} | "
                             f"{_fmt(c['theorem1_inside_fraction'], True)} |")
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{f}](figures/{f})" for f in figures] + [""]
    return "\n".join(lines)


def write_summary(out: str | pathlib.Path, spec: SweepSpec, *,
                  figures: bool = True) -> dict[str, Any]:
    """Write summary.json, report.md and (``figures``) the figures of a finished sweep."""
    out = pathlib.Path(out)
    results = load_results(out, spec, params=False, metrics=SUMMARY_METRICS)
    doc = summarize(spec, results)
    names: list[str] = []
    if figures:
        names = write_figures(out, spec, results)
    atomic_write_json(out / "summary.json", doc)
    atomic_write_text(out / "report.md", report_markdown(spec, doc, names))
    return doc
