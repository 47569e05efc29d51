"""What ``fasjax falsify`` writes besides ``worst.json``: ``history.csv`` (best objective
against rollouts and seconds, per search), ``summary.json``, ``report.md`` (findings first)
and the figures (best objective against rollouts per method; the worst trajectory's errors,
inputs and disturbance against the reference)."""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .._io import atomic_write_bytes, atomic_write_json, atomic_write_text
from .._plotting import clip_to, new_figure, png_bytes
from .._schemas import FALSIFY_FORMAT
from ._properties import PROPERTIES
from ._result import FalsifyResult, MethodRun

#: the share of the best value a method must reach to count as having found it
REACH = 0.95
METHOD_STYLE: dict[str, dict[str, str]] = {
    "gradient": {"color": "tab:blue", "label": "gradient ascent"},
    "monte_carlo": {"color": "tab:gray", "label": "Monte Carlo"},
    "cma_es": {"color": "tab:orange", "label": "CMA-ES"},
    "one_plus_one": {"color": "tab:green", "label": "(1+1)-ES"},
}


def write_history(path: pathlib.Path, runs: Mapping[tuple[str, str], list[MethodRun]]) -> None:
    """One row per call of every search: cumulative rollouts and seconds, best so far."""
    lines = ["controller,property,method,seed,call,rollouts,seconds,best_objective"]
    for (ctrl, prop), rs in runs.items():
        for r in rs:
            for i, (n, s, b) in enumerate(zip(r.rollouts, r.seconds, r.best, strict=True)):
                lines.append(f"{ctrl},{prop},{r.method},{r.seed},{i},{n:.6g},{s:.6g},{b!r}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def reach(r: MethodRun, target: float) -> tuple[float, float] | None:
    """The rollouts and seconds a search needed to reach ``target`` (None: never)."""
    for n, s, b in zip(r.rollouts, r.seconds, r.best, strict=True):
        if b >= target:
            return n, s
    return None


def best_at(r: MethodRun, budget: float) -> float:
    """A search's best value within ``budget`` rollouts (-inf before its first call)."""
    value = -math.inf
    for n, b in zip(r.rollouts, r.best, strict=True):
        if n <= budget + 1e-9:
            value = b
    return value


def method_table(runs: Sequence[MethodRun], methods: Sequence[str]) -> list[dict[str, Any]]:
    """Per method: the median, min and max over seeds of the best objective, and the median
    rollouts and seconds to reach 95 % of the best value any search found."""
    finite = [r.best_value for r in runs if math.isfinite(r.best_value)]
    best_all = max((r.best_value for r in runs), default=-math.inf)
    target = REACH * best_all if math.isfinite(best_all) else best_all
    rows = []
    for m in methods:
        mine = [r for r in runs if r.method == m]
        values = np.asarray([r.best_value for r in mine], float)
        reached = [reach(r, target) for r in mine] if finite or math.isinf(best_all) else []
        hits = [x for x in reached if x is not None]
        rows.append({"method": m, "median": float(np.median(values)),
                     "min": float(np.min(values)), "max": float(np.max(values)),
                     "reached": len(hits), "seeds": len(mine),
                     "rollouts_to_reach": float(np.median([h[0] for h in hits]))
                     if len(hits) == len(mine) and hits else None,
                     "seconds_to_reach": float(np.median([h[1] for h in hits]))
                     if len(hits) == len(mine) and hits else None,
                     "seconds": float(np.median([r.seconds[-1] if r.seconds else 0.0
                                                 for r in mine])),
                     "gradient_cost": mine[0].gradient_cost if mine else None})
    return rows


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    v = float(v)
    if math.isinf(v):
        return "∞ (failure)" if v > 0 else "–"
    if math.isnan(v):
        return "nan"
    return f"{v:.{digits}g}"


def write_report(out: pathlib.Path, result: FalsifyResult, figures: Sequence[str],
                 command: str) -> None:
    """``summary.json`` and ``report.md``: findings first, then each (controller, property)
    with every method's worst value at the same budget."""
    spec = result.spec
    summary: dict[str, Any] = {"format": FALSIFY_FORMAT, "command": command,
                               "budget": spec["budget"], "seeds": spec["seeds"],
                               "methods": spec["methods"], "results": []}
    lines = [f"# Falsification: {spec['name']}", "", "## Findings", ""]
    detail: list[str] = []
    for prop_doc in result.worst["properties"]:
        label = prop_doc["metric"] + ("_assumption2" if prop_doc["assumption2"] else "")
        what = PROPERTIES[prop_doc["metric"]][0]
        unit = prop_doc["unit"]
        for ctrl, case in prop_doc["cases"].items():
            runs = result.runs[(ctrl, label)]
            table = method_table(runs, spec["methods"])
            n_sim = sum(r.rollouts[-1] if r.rollouts else 0.0 for r in runs)
            claim = (what.replace("t_start", f"{prop_doc['t_start']:g} s").replace(">=", "≥")
                     + f" ≤ {prop_doc['threshold']:g}{f' {unit}' if unit else ''}"
                     + (" under Assumption 2" if prop_doc["assumption2"] else ""))
            if case.get("objective_f64") is None:
                verdict = f"no admissible case was found among {n_sim:.0f} simulations"
            elif case["falsified"]:
                fb = case["found_by"]
                verdict = (f"**falsified**: the worst case found has objective "
                           f"{_fmt(case['objective_f64'])} (float64; > 1 breaks the property), "
                           f"found by {fb['method']} (seed {fb['seed']})")
            else:
                verdict = (f"held: no counterexample among {n_sim:.0f} simulations (the "
                           f"worst objective found is {_fmt(case['objective_f64'])} < 1); this "
                           "is evidence, not a proof")
            a2 = case.get("assumption2")
            if a2 is not None:
                verdict += (f"; Assumption 2 along the worst trajectory: psi_{a2['channel']}_max"
                            f" = {_fmt(a2['psi_max'])} against rho = {_fmt(a2['rho'])} "
                            f"({'holds' if a2['holds'] else 'broken'})")
            lines.append(f"- `{ctrl}`, {claim}: {verdict}.")
            best = max(table, key=lambda row: row["median"])
            cost = next((row["gradient_cost"] for row in table if row["method"] == "gradient"),
                        None)
            detail += [f"## `{ctrl}`: {claim}", "",
                       f"Budget {spec['budget']} rollouts per search, {len(spec['seeds'])} "
                       f"seed(s); a gradient of one point costs {_fmt(cost, 3)} rollouts "
                       "(measured). Objective = value / threshold (> 1 falsifies).", "",
                       "| method | worst objective, median [min, max] over seeds | "
                       f"rollouts to {REACH:.0%} of the best | seconds to {REACH:.0%} | "
                       "seconds per search |",
                       "|---|---|---|---|---|"]
            for row in table:
                style = METHOD_STYLE[row["method"]]["label"]
                detail.append(
                    f"| {style} | {_fmt(row['median'])} [{_fmt(row['min'])}, "
                    f"{_fmt(row['max'])}] | {_fmt(row['rollouts_to_reach'], 3)} | "
                    f"{_fmt(row['seconds_to_reach'], 3)} | {_fmt(row['seconds'], 3)} |")
            detail += ["", f"Highest median: {METHOD_STYLE[best['method']]['label']}. "
                       "'–': not reached by every seed within the budget.", ""]
            if case.get("objective_f64") is not None:
                shown = _fmt(case["value_f64"]) + (f" {unit}" if unit else "")
                detail += [f"Worst case: objective {_fmt(case['objective'])} in the search "
                           f"({spec['precision']}), {_fmt(case['objective_f64'])} re-simulated "
                           f"in float64 (value {shown}); mass "
                           f"{_fmt(case['mass'])} kg, inertia {_fmt(case['inertia'])} kg m², "
                           f"x0 = {[round(v, 4) for v in case['x0']]}.", ""]
            for f in figures:
                if f"{ctrl}_{label}" in f:
                    detail.append(f"![{f}](figures/{f})")
            detail.append("")
            summary["results"].append({"controller": ctrl, "property": label,
                                       "falsified": case.get("falsified"),
                                       "objective_f64": case.get("objective_f64"),
                                       "methods": table})
    lines += ["", *detail, f"Generated by `{command}`. Every number: `worst.json`, "
              "`summary.json`, `history.csv`.", ""]
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "report.md", "\n".join(lines))


#: resolution of the falsification's PNGs (dots per inch)
DPI = 130


def make_figures(result: FalsifyResult) -> dict[str, Any]:
    """Per (controller, property): the best objective against rollouts and seconds per
    method, and the worst trajectory; file name -> Figure."""
    figs = {}
    for prop_doc in result.worst["properties"]:
        label = prop_doc["metric"] + ("_assumption2" if prop_doc["assumption2"] else "")
        for ctrl, case in prop_doc["cases"].items():
            runs = result.runs[(ctrl, label)]
            figs[f"search_{ctrl}_{label}.png"] = search_figure(
                runs, f"{ctrl}: {prop_doc['description']}")
            if case.get("objective_f64") is not None:
                figs[f"worst_{ctrl}_{label}.png"] = worst_figure(result.spec, case, prop_doc)
    return figs


def write_figures(folder: pathlib.Path, result: FalsifyResult) -> list[str]:
    """Write every figure of :func:`make_figures` into ``folder``; returns the file names."""
    names = []
    for name, fig in make_figures(result).items():
        atomic_write_bytes(folder / name, png_bytes(fig, DPI))
        names.append(name)
    return names


def search_figure(runs: Sequence[MethodRun], title: str) -> Any:
    """Best objective found so far against rollouts (left) and wall time (right), one line
    per search (the median over seeds thick)."""
    fig, axes2 = new_figure(1, 2, figsize=(11, 4.2), sharey=True)
    axes = axes2[0]
    for method, style in METHOD_STYLE.items():
        mine = [r for r in runs if r.method == method]
        for k, r in enumerate(mine):
            best = np.asarray(r.best, float)
            ok = np.isfinite(best)
            for ax, x in zip(axes, (r.rollouts, r.seconds), strict=True):
                ax.step(np.asarray(x)[ok], best[ok], where="post", color=style["color"],
                        lw=1.8 if k == 0 else 0.8, alpha=1.0 if k == 0 else 0.5,
                        label=style["label"] if k == 0 else None)
    for ax, xl in zip(axes, ("rollouts (count; a gradient at its measured cost)",
                             "wall time (s, compilation excluded)"), strict=True):
        ax.set_xscale("log")
        ax.set_xlabel(xl)
        ax.grid(True, which="both", alpha=0.3)
        ax.axhline(1.0, color="k", ls=":", lw=0.9)
    axes[0].set_ylabel("best objective found (value / threshold, 1)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=9)
    fig.suptitle(f"{title}: best objective so far (dotted: threshold; thin: other seeds)",
                 fontsize=10)
    return fig


def worst_trajectory(spec: Mapping[str, Any], case: Mapping[str, Any]) -> Any:
    """The worst case simulated again (float64 where enabled): a SimulationResult."""
    import jax.numpy as jnp

    from .._disturbance import FourierSeries
    from .._io import gains_from_document
    from .._plant import PlantParams
    from .._setup import config_from_setup
    from .._simulate import simulate
    from ..controllers import get_controller

    d = case["disturbance"]
    gains = {k: v for k, v in case["gains"].items() if k not in ("rho", "robust")}
    cfg = config_from_setup(spec["setup"]).replace(
        **gains_from_document(gains, "worst case gains"),
        disturbance=FourierSeries(frequencies=jnp.asarray(d["frequencies"]),
                                  sin=jnp.asarray(d["sin"]), cos=jnp.asarray(d["cos"]),
                                  bias=jnp.asarray(d["bias"])),
        plant=PlantParams(mass=case["mass"], inertia=case["inertia"],
                          gravity=config_from_setup(spec["setup"]).gravity))
    every = 10 if round(spec["horizon"] / spec["dt"]) % 10 == 0 else 1
    return simulate(cfg, np.asarray(case["x0"]), spec["horizon"], spec["dt"],
                    save_every=every, controller=get_controller(case["controller"], cfg),
                    diagnostics="basic")


def worst_figure(spec: Mapping[str, Any], case: Mapping[str, Any],
                 prop_doc: Mapping[str, Any]) -> Any:
    """The worst trajectory: tracking errors, commanded inputs against their bounds and the
    disturbance, against time; the property's window shaded."""
    res = worst_trajectory(spec, case)
    t = res.time
    fig, axes2 = new_figure(3, 1, figsize=(10, 8), sharex=True)
    axes = axes2[:, 0]
    e = res.states[:, :2] - res.reference
    for k, (lab, color) in enumerate((("x - x*", "tab:blue"), ("z - z*", "tab:red"))):
        axes[0].plot(t, e[:, k], color=color, lw=1.1, label=lab)
    axes[0].set_ylabel("tracking error (m)")
    u = res.inputs_raw
    u_max = config_u_max(spec)
    axes[1].plot(t, u[:, 0] / u_max[0], color="tab:purple", lw=1.0, label="u1 / u1_max")
    axes[1].plot(t, u[:, 1] / u_max[1], color="tab:green", lw=1.0, label="u2 / u2_max")
    for s in (1.0, -1.0):
        axes[1].axhline(s, color="k", ls=":", lw=0.9)
    lim = max(1.2, float(np.percentile(np.abs(u / np.asarray(u_max)), 99.5)) * 1.1)
    clip_to(axes[1], t, [u[:, 0] / u_max[0], u[:, 1] / u_max[1]], -lim, lim, unit="of the bound")
    axes[1].set_ylabel("input / its bound (1)")
    dist = _disturbance_samples(case, t)
    # three line styles: a worst case often gives the channels the same curve
    for k, (lab, color, ls) in enumerate((("d1 (m/s²)", "tab:blue", "-"),
                                          ("d2 (m/s²)", "tab:red", "--"),
                                          ("d3 (rad/s²)", "tab:olive", ":"))):
        axes[2].plot(t, dist[:, k], color=color, lw=1.4, ls=ls, label=lab)
    axes[2].set_ylabel("disturbance (m/s², d3: rad/s²)")
    axes[2].set_xlabel("time (s)")
    if prop_doc["metric"] in ("max_abs_ex", "max_abs_ez", "rms_ex", "rms_ez"):
        axes[0].axvspan(prop_doc["t_start"], t[-1], color="0.9", zorder=0,
                        label="window of the property")
        axes[0].axhline(prop_doc["threshold"], color="k", ls=":", lw=0.9)
        axes[0].axhline(-prop_doc["threshold"], color="k", ls=":", lw=0.9,
                        label="± threshold")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.suptitle(f"Worst case found for `{case['label']}`: {prop_doc['description']} "
                 f"(objective {_fmt(case['objective_f64'])}, found by "
                 f"{case['found_by']['method']})", fontsize=10)
    return fig


def config_u_max(spec: Mapping[str, Any]) -> tuple[float, float]:
    from .._setup import config_from_setup

    u = config_from_setup(spec["setup"]).u_max
    return float(u[0]), float(u[1])


def _disturbance_samples(case: Mapping[str, Any], t: np.ndarray) -> np.ndarray:
    """d(t) (N, 3) of a case's Fourier series, evaluated with NumPy."""
    d = case["disturbance"]
    w = np.asarray(d["frequencies"], float)
    wt = t[:, None] * w[None, :]
    return (np.asarray(d["bias"])[None, :] + np.sin(wt) @ np.asarray(d["sin"]).T
            + np.cos(wt) @ np.asarray(d["cos"]).T)
