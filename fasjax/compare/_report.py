"""Statistics, plots and the Markdown report of ``fasjax compare`` (no simulation here).

Inputs are plain NumPy results per controller: the paper scenario's sampled trajectory and
metrics, and the Monte-Carlo batch's per-trajectory metrics. Failed trajectories are counted,
and left out of every error statistic (never a silent NaN in an average).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._plotting import clip_spikes, figure_legend, line_style, new_figure, save_png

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


#: resolution of the comparison's PNGs (dots per inch)
DPI = 110


def _bounds(ax: Any, bound: float, unit: str) -> None:
    """The input bounds ±``bound`` as dotted lines where they lie within the panel's range,
    else a note that they are off the scale."""
    lo, hi = ax.get_ylim()
    inside = [b for b in (bound, -bound) if lo <= b <= hi]
    for k, b in enumerate(inside):
        ax.axhline(b, color="k", ls=":", lw=0.8,
                   label="input bound (Assumption 2)" if k == 0 else None)
    ax.set_ylim(lo, hi)
    if not inside:
        extra = ax.get_title(loc="right")
        ax.set_title((extra + "; " if extra else "") + f"bounds ±{bound:g} {unit} off the "
                     "scale", loc="right", fontsize="x-small", color="0.25")


def paper_figures(paper: Mapping[str, Mapping[str, np.ndarray]],
                  u_max: Sequence[float]) -> dict[str, Any]:
    """The paper scenario: tracking errors and commanded inputs against time, one line per
    controller; file name -> Figure."""
    fig, axes = new_figure(2, 1, figsize=(9, 6.6), sharex=True)
    for i, (ctrl, tr) in enumerate(paper.items()):
        for ax, k in zip(axes[:, 0], range(2), strict=True):
            ax.plot(tr["time"], np.abs(tr["errors"][:, k]) + 1e-12, label=ctrl,
                    **line_style(i))
    for ax, lab, k in zip(axes[:, 0], ("|x - x*| (m)", "|z - z*| (m)"), range(2), strict=True):
        ax.set_yscale("log")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
        peak = max((float(np.nanmax(np.abs(tr["errors"][:, k]))) for tr in paper.values()),
                   default=1.0)
        if np.isfinite(peak) and peak > 0:
            ax.set_ylim(bottom=1e-4 * peak)
    axes[1, 0].set_xlabel("time (s)")
    fig.suptitle("Paper scenario: tracking errors (log scale)")
    figure_legend(fig, [axes[0, 0]])
    errors = fig

    fig, axes = new_figure(2, 1, figsize=(9, 6.6), sharex=True)
    for i, (ctrl, tr) in enumerate(paper.items()):
        for ax, k in zip(axes[:, 0], range(2), strict=True):
            ax.plot(tr["time"], tr["inputs"][:, k], label=ctrl, **line_style(i))
    time = next(iter(paper.values()))["time"] if paper else np.zeros(1)
    for ax, lab, unit, bound, k in zip(axes[:, 0], ("u1 (m/s²)", "u2 (rad/s²)"),
                                       ("m/s²", "rad/s²"), u_max, range(2), strict=True):
        clip_spikes(ax, time, [tr["inputs"][:, k] for tr in paper.values()], unit=unit)
        _bounds(ax, float(bound), unit)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[1, 0].set_xlabel("time (s)")
    fig.suptitle("Paper scenario: commanded inputs")
    figure_legend(fig, [axes[0, 0], axes[1, 0]])
    return {"paper_errors.png": errors, "paper_inputs.png": fig}


def batch_figure(batch: Mapping[str, Mapping[str, np.ndarray]], u_max: Sequence[float]) -> Any:
    """Box plots of the Monte-Carlo metrics (trajectories that did not fail) and the failure
    and bound-violation counts, one column per controller on a shared axis."""
    ctrls = list(batch)
    panels = (("max_abs_ex", "max |e_x| (m)", True), ("max_abs_ez", "max |e_z| (m)", True),
              ("failures", "trajectories (count)", False),
              ("max_abs_ex_tail", "max |e_x|, 2nd half (m)", True),
              ("peak_u1", "peak |u1| (m/s²)", False), ("peak_u2", "peak |u2| (rad/s²)", True))
    fig, axes2 = new_figure(2, 3, figsize=(13, 7.8), sharex=True)
    axes = axes2.ravel()
    x = np.arange(1, len(ctrls) + 1)
    n = max((int(np.asarray(batch[c]["failed"]).size) for c in ctrls), default=0)
    for ax, (name, label, log) in zip(axes, panels, strict=True):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if name == "failures":
            fails = [int(np.sum(batch[c]["failed"])) for c in ctrls]
            viol = [int(np.sum(np.asarray(batch[c]["bound_violation"], bool)
                               & ~np.asarray(batch[c]["failed"], bool))) for c in ctrls]
            ax.bar(x - 0.2, fails, 0.4, label="failed", color="tab:red")
            ax.bar(x + 0.2, viol, 0.4, label="input bound exceeded (did not fail)",
                   color="tab:orange")
            ax.set_ylim(0, max(1, n))
            ax.set_title(f"failures and bound violations (of {n})", fontsize="medium")
            continue
        data = [np.asarray(batch[c][name], float)[~np.asarray(batch[c]["failed"], bool)]
                for c in ctrls]
        data = [d if d.size else np.array([np.nan]) for d in data]
        ax.boxplot(data, positions=x, widths=0.6, showfliers=True)
        if log:
            ax.set_yscale("log")
        for metric, bound in (("peak_u1", u_max[0]), ("peak_u2", u_max[1])):
            if name == metric:
                ax.axhline(bound, color="k", ls=":", lw=0.8,
                           label="input bound (Assumption 2)")
    for ax in axes2[-1]:
        ax.set_xticks(x, ctrls, rotation=30, ha="right", fontsize=8)
        ax.set_xlabel("controller (name)")
    fig.suptitle("Monte-Carlo batch: distributions over the trajectories (failed ones left "
                 "out of the boxes)")
    figure_legend(fig)
    return fig


def make_figures(paper: Mapping[str, Mapping[str, np.ndarray]],
                 batch: Mapping[str, Mapping[str, np.ndarray]],
                 u_max: Sequence[float]) -> dict[str, Any]:
    """Every figure of the comparison, file name -> Figure."""
    return {**paper_figures(paper, u_max), "batch_metrics.png": batch_figure(batch, u_max)}


def plot_paper(paper: Mapping[str, Mapping[str, np.ndarray]], u_max: Sequence[float],
               out_dir: str | os.PathLike) -> list[str]:
    """Write the paper scenario's two figures (PNG) into ``out_dir``; returns the names."""
    figs = paper_figures(paper, u_max)
    for name, fig in figs.items():
        save_png(fig, os.path.join(out_dir, name), DPI)
    return list(figs)


def plot_batch(batch: Mapping[str, Mapping[str, np.ndarray]], u_max: Sequence[float],
               out_dir: str | os.PathLike) -> list[str]:
    """Write the Monte-Carlo batch's figure (PNG) into ``out_dir``; returns its name."""
    save_png(batch_figure(batch, u_max), os.path.join(out_dir, "batch_metrics.png"), DPI)
    return ["batch_metrics.png"]


def _lowest(values: Mapping[str, Any]) -> str:
    """"`name` (value)" of the smallest finite value, with the others after it."""
    finite = {k: float(v) for k, v in values.items()
              if v is not None and math.isfinite(float(v))}
    if not finite:
        return "none (every run failed)"
    best = min(finite, key=finite.__getitem__)
    if len(finite) > 1 and max(finite.values()) <= finite[best] * (1 + 1e-6):
        return f"every controller alike ({_fmt(finite[best])} m)"
    rest = ", ".join(f"`{k}` {_fmt(v)}" for k, v in finite.items() if k != best)
    return f"**`{best}`** ({_fmt(finite[best])} m" + (f"; then {rest}" if rest else "") + ")"


def findings_markdown(summary: Mapping[str, Any]) -> list[str]:
    """The report's opening: which controller tracks best on the paper scenario and over
    the batch, and which failed or exceeded the input bound."""
    paper, batch = summary["paper"], summary["batch"]
    out = ["## Findings", ""]
    for k, what in (("max_abs_ex", "max |e_x|"), ("max_abs_ez", "max |e_z|")):
        ok = {n: m[k] for n, m in paper.items() if not m["failed"]}
        out.append(f"- Paper scenario, lowest {what}: {_lowest(ok)}.")
    broke = [f"`{n}`" for n, m in paper.items() if m["bound_violation"]]
    failed = [f"`{n}`" for n, m in paper.items() if m["failed"]]
    out.append("- Paper scenario: " + (f"failed: {', '.join(failed)}; " if failed else
                                       "no controller failed; ")
               + (f"the input bound was exceeded by {', '.join(broke)}." if broke else
                  "every controller kept the input bound."))
    for k, what in (("max_abs_ex", "max |e_x|"), ("max_abs_ez", "max |e_z|")):
        med = {n: (st["metrics"][k] or {}).get("median") for n, st in batch.items()}
        out.append(f"- Monte-Carlo batch, lowest median {what}: {_lowest(med)}.")
    out.append("- Monte-Carlo batch, failed / input bound exceeded: " + "; ".join(
        f"`{n}` {st['failures']} / {st['violations']} of {st['n']}" for n, st in batch.items())
        + ".")
    return out + [""]


def markdown_report(summary: Mapping[str, Any], figures: Sequence[str]) -> str:
    """The report as Markdown: findings, settings, paper-scenario table, batch table,
    figures."""
    s = summary["settings"]
    lines = ["# Controller comparison", "",
             f"Generated by `{s['command']}` (fasjax {s['version']}, {s['precision']}, RK4 at "
             f"dt = {s['dt']} s).", "", *findings_markdown(summary),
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
