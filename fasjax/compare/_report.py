"""Statistics, plots and the Markdown report of ``fasjax compare`` (no simulation here).

Inputs are plain NumPy results per controller: the paper scenario's sampled trajectory and
metrics, and the Monte-Carlo batch's per-trajectory metrics. Failed trajectories are counted,
and left out of every error statistic (never a silent NaN in an average).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._io import atomic_write_bytes

#: metrics reported per controller (name, label, unit)
REPORTED: tuple[tuple[str, str, str], ...] = (
    ("max_abs_ex", "max ∣e_x∣", "m"), ("max_abs_ez", "max ∣e_z∣", "m"),
    ("rms_ex", "RMS e_x", "m"), ("rms_ez", "RMS e_z", "m"),
    ("max_abs_ex_tail", "max ∣e_x∣, 2nd half", "m"),
    ("max_abs_ez_tail", "max ∣e_z∣, 2nd half", "m"),
    ("peak_u1", "peak ∣u1∣", "m/s²"), ("peak_u2", "peak ∣u2∣", "rad/s²"),
    ("violation_fraction", "time beyond bounds", "fraction"),
    ("min_thrust", "min rotor thrust", "N"),
)


def batch_statistics(metrics: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Median, 95th percentile and worst value of each reported metric over the trajectories
    that did not fail, plus failure and bound-violation counts."""
    failed = np.asarray(metrics["failed"], bool)
    n = int(failed.size)
    ok = ~failed
    out: dict[str, Any] = {"n": n, "failures": int(failed.sum()),
                           "violations": int(np.sum(np.asarray(metrics["bound_violation"],
                                                               bool) & ok)),
                           "metrics": {}}
    for name, _, _ in REPORTED:
        vals = np.asarray(metrics[name], float)[ok]
        if vals.size == 0:
            out["metrics"][name] = None
            continue
        worst = float(np.min(vals)) if name == "min_thrust" else float(np.max(vals))
        out["metrics"][name] = {"median": float(np.median(vals)),
                                "p95": float(np.percentile(vals, 5 if name == "min_thrust"
                                                           else 95)),
                                "worst": worst}
    return out


def scalar_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The paper scenario's reported metrics plus its failure and violation flags."""
    out = {name: float(metrics[name]) for name, _, _ in REPORTED}
    out["failed"] = bool(metrics["failed"])
    out["t_fail"] = float(metrics["t_fail"])
    out["bound_violation"] = bool(metrics["bound_violation"])
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    v = float(v)
    if not math.isfinite(v):
        return str(v)
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def _save_png(fig: Any, path: str | os.PathLike) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def plot_paper(paper: Mapping[str, Mapping[str, np.ndarray]], u_max: Sequence[float],
               out_dir: str | os.PathLike) -> list[str]:
    """Tracking errors and inputs against time, one line per controller (two PNGs)."""
    from matplotlib.figure import Figure

    names = []
    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for ctrl, tr in paper.items():
        for ax, k in zip(axes, range(2), strict=True):
            ax.plot(tr["time"], np.abs(tr["errors"][:, k]) + 1e-12, label=ctrl, lw=1)
    for ax, lab in zip(axes, ("|x - x*| (m)", "|z - z*| (m)"), strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time (s)")
    fig.suptitle("Paper scenario: tracking errors")
    _save_png(fig, os.path.join(out_dir, "paper_errors.png"))
    names.append("paper_errors.png")

    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    for ctrl, tr in paper.items():
        for ax, k in zip(axes, range(2), strict=True):
            ax.plot(tr["time"], tr["inputs"][:, k], label=ctrl, lw=1)
    for ax, lab, bound in zip(axes, ("u1 (m/s²)", "u2 (rad/s²)"), u_max, strict=True):
        ax.axhline(bound, color="k", ls=":", lw=0.8)
        ax.axhline(-bound, color="k", ls=":", lw=0.8)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("time (s)")
    fig.suptitle("Paper scenario: commanded inputs (dotted: bounds of Assumption 2)")
    _save_png(fig, os.path.join(out_dir, "paper_inputs.png"))
    names.append("paper_inputs.png")
    return names


def plot_batch(batch: Mapping[str, Mapping[str, np.ndarray]], u_max: Sequence[float],
               out_dir: str | os.PathLike) -> list[str]:
    """Box plots of the Monte-Carlo metrics (non-failed trajectories) and failure counts."""
    from matplotlib.figure import Figure

    ctrls = list(batch)
    panels = (("max_abs_ex", "max |e_x| (m)", True), ("max_abs_ez", "max |e_z| (m)", True),
              ("failures", None, False), ("max_abs_ex_tail", "max |e_x|, 2nd half (m)", True),
              ("peak_u1", "peak |u1| (m/s²)", False), ("peak_u2", "peak |u2| (rad/s²)", True))
    fig = Figure(figsize=(11, 7))
    axes = fig.subplots(2, 3).ravel()
    for ax, (name, label, log) in zip(axes, panels, strict=True):
        if name == "failures":
            fails = [int(np.sum(batch[c]["failed"])) for c in ctrls]
            viol = [int(np.sum(np.asarray(batch[c]["bound_violation"], bool)
                               & ~np.asarray(batch[c]["failed"], bool))) for c in ctrls]
            x = np.arange(len(ctrls))
            ax.bar(x - 0.2, fails, 0.4, label="failed")
            ax.bar(x + 0.2, viol, 0.4, label="input bound exceeded")
            ax.set_xticks(x, ctrls, rotation=30, fontsize=8)
            ax.set_ylabel("trajectories")
            ax.legend(fontsize=8)
            continue
        data = [np.asarray(batch[c][name], float)[~np.asarray(batch[c]["failed"], bool)]
                for c in ctrls]
        data = [d if d.size else np.array([np.nan]) for d in data]
        ax.boxplot(data, tick_labels=ctrls, showfliers=True)
        ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        if log:
            ax.set_yscale("log")
        if name == "peak_u1":
            ax.axhline(u_max[0], color="k", ls=":", lw=0.8)
        if name == "peak_u2":
            ax.axhline(u_max[1], color="k", ls=":", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    fig.suptitle("Monte-Carlo batch (failed trajectories left out of the boxes)")
    _save_png(fig, os.path.join(out_dir, "batch_metrics.png"))
    return ["batch_metrics.png"]


def markdown_report(summary: Mapping[str, Any], figures: Sequence[str]) -> str:
    """The report as Markdown: settings, paper-scenario table, batch table, figures."""
    s = summary["settings"]
    lines = ["# Controller comparison", "",
             f"Generated by `{s['command']}` (fasjax {s['version']}, {s['precision']}, RK4 at "
             f"dt = {s['dt']} s).", "",
             "## Controllers", ""]
    for name, desc in summary["controllers"].items():
        lines.append(f"* `{name}`: {desc}")
    lines += ["", "## Paper scenario", "",
              f"Section 5 setup ({s['gains']} gains), reference x* = sin t, z* = cos t, "
              f"disturbance d = 0.02 sin(pi t) on every channel, from rest at the origin, "
              f"{s['t_final']} s.", ""]
    head = ["controller"] + [f"{lab} ({unit})" for _, lab, unit in REPORTED] + [
        "bound exceeded", "failed"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for name, m in summary["paper"].items():
        row = [f"`{name}`"] + [_fmt(m[k]) for k, _, _ in REPORTED] + [
            _fmt(m["bound_violation"]), _fmt(m["failed"])]
        lines.append("| " + " | ".join(row) + " |")
    b = s["batch"]
    lines += ["", "## Monte-Carlo batch", "",
              f"{b['n']} trajectories (seed {b['seed']}), {b['t_final']} s each: initial "
              f"states scattered about the reference's start (std {b['state_scale']}), "
              "disturbances = random sinusoids + 1 - cos gusts + biases "
              f"(`fasjax.families`), true mass and inertia within ±{b['mismatch']:.0%} of "
              "nominal. Each cell: median / 95th percentile / worst over the trajectories "
              "that did not fail.", ""]
    head = ["controller", "failed", "bound exceeded"] + [
        f"{lab} ({unit})" for _, lab, unit in REPORTED[:8]]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for name, st in summary["batch"].items():
        cells = []
        for k, _, _ in REPORTED[:8]:
            v = st["metrics"][k]
            cells.append("–" if v is None else
                         f"{_fmt(v['median'])} / {_fmt(v['p95'])} / {_fmt(v['worst'])}")
        lines.append("| " + " | ".join([f"`{name}`", f"{st['failures']}/{st['n']}",
                                          f"{st['violations']}/{st['n']}"] + cells) + " |")
    lines += ["", "## Figures", ""]
    lines += [f"![{f}]({f})" for f in figures]
    lines += ["", "Raw numbers: `summary.json`. Metric definitions: `fasjax.METRIC_DOCS`.", ""]
    return "\n".join(lines)
