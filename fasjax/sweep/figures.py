"""Figures of a finished sweep: ECDFs and histograms of the error metrics per controller,
heatmaps (or curves) over the grid, and the few worst trajectories, simulated again.

Figures are drawn on Agg canvases (no pyplot state) and written atomically as PNG.
"""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._plotting import clip_spikes, figure_legend, new_figure, save_png
from .._simulate import simulate_batch
from ..controllers import get_controller
from .scenarios import controller_config, draw_chunk
from .spec import FAMILIES, SweepSpec
from .statistics import ERROR_METRICS, controller_summary

_LABELS = {"max_abs_ex": "max |x - x*| (m)", "max_abs_ez": "max |z - z*| (m)",
           "rms_ex": "RMS of x - x* (m)", "rms_ez": "RMS of z - z* (m)"}
#: units of the ``setup.*`` grid axes (Config fields)
SETUP_UNITS: dict[str, str] = {
    "mass": "kg", "inertia": "kg m²", "gravity": "m/s²", "mu": "1/s", "epsilon": "1",
    "epsilon_x": "1", "epsilon_z": "1", "lyapunov_q": "1", "control_period": "s",
    "theta_limit": "rad"}
#: what a grid quantity is: (axis label with its unit, title)
_QUANTITY = {"failure_rate": ("failure rate (fraction, 1)",
                              "Failure rate (fraction of the trajectories that failed)"),
             "theorem1_inside": ("inside Theorem 1's bound (fraction, 1)",
                                 "Fraction inside Theorem 1's bound, among the trajectories "
                                 "that satisfied Assumption 2")}
_STAT = {"p95": "95th percentile", "median": "median", "mean": "mean", "p99": "99th percentile",
         "max": "largest"}
#: why a grid cell has no value, per quantity
_NO_VALUE = {"theorem1_inside": "no trajectory of the cell satisfied Assumption 2: nothing to "
                                "check",
             "failure_rate": "the cell holds no trajectory"}
_NO_VALUE_METRIC = "every trajectory of the cell failed: no error statistic"
#: quantities that are fractions: their colour scale runs from 0 to 1
RATES: tuple[str, ...] = ("failure_rate", "theorem1_inside")


def axis_label(axis: str) -> str:
    """A grid axis as an axis label with its unit: "sinusoid amplitude (m/s², d3: rad/s²)"."""
    head, _, tail = axis.partition(".")
    if head == "setup":
        unit = SETUP_UNITS.get(tail, f"unit of [setup] {tail}")
    else:
        unit = FAMILIES[head][tail].unit
    unit = unit.replace("^2", "²").replace("^4", "⁴")
    return f"{head.replace('_', ' ')} {tail.replace('_', ' ')} ({unit})"


def quantity_label(quantity: str) -> str:
    """A grid quantity with its unit: "95th percentile of max |x - x*| (m)"."""
    if quantity in _QUANTITY:
        return _QUANTITY[quantity][0]
    metric, _, stat = quantity.rpartition("_")
    return f"{_STAT[stat]} of {_LABELS.get(metric, metric)}"


def quantity_title(quantity: str) -> str:
    """A grid quantity in words, for a title."""
    if quantity in _QUANTITY:
        return _QUANTITY[quantity][1]
    return quantity_label(quantity).rsplit(" (", 1)[0].capitalize()


def _included(m: dict[str, np.ndarray]) -> np.ndarray:
    ok = ~np.asarray(m["failed"], bool)
    for name in ERROR_METRICS:
        ok &= np.isfinite(np.asarray(m[name], np.float64))
    return ok


def distributions(results: dict[str, Any], kind: str = "ecdf") -> Any:
    """ECDFs (``kind="ecdf"``) or histograms (``"hist"``) of the error metrics, one curve per
    controller, over the trajectories that did not fail; returns the Figure."""
    fig, axes = new_figure(2, 2, figsize=(10, 7.6))
    counts = []
    for ax, name in zip(axes.ravel(), ERROR_METRICS, strict=True):
        for lab, m in results["metrics"].items():
            v = np.sort(np.asarray(m[name], np.float64)[_included(m)])
            v = v[v > 0]
            if name == ERROR_METRICS[0]:
                counts.append(f"{lab}: {v.size} of {np.asarray(m['failed']).size}")
            if v.size == 0:
                continue
            if kind == "ecdf":
                ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=lab)
            else:
                bins = np.geomspace(v[0], v[-1] * (1 + 1e-9), 40) if v[-1] > v[0] else 10
                ax.hist(v, bins=bins, histtype="step", label=lab)
        ax.set_ylabel("fraction of trajectories (1)" if kind == "ecdf"
                      else "trajectories per bin (count)")
        ax.set_xscale("log")
        ax.set_xlabel(_LABELS[name])
        ax.grid(True, alpha=0.3)
    what = ("Empirical distribution functions" if kind == "ecdf" else "Histograms")
    fig.suptitle(f"{what} of the tracking errors per controller (trajectories that did not "
                 f"fail: {'; '.join(counts)})", fontsize="medium")
    figure_legend(fig, [axes[0, 0]])
    return fig


def _nan_patch(quantity: str) -> Any:
    from matplotlib.patches import Patch

    why = _NO_VALUE.get(quantity, _NO_VALUE_METRIC)
    return Patch(facecolor="white", edgecolor="0.5", hatch="///", label=f"hatched: {why}")


def grid_values(spec: SweepSpec, results: dict[str, Any], quantity: str) -> dict[str, Any]:
    """``quantity`` per grid value, per controller: ``{label: array}`` of shape (n1,) for
    one grid axis, else (n2, n1) over the first two axes (other axes pooled); NaN where a
    cell has no value."""
    axes_names = [a["axis"] for a in spec.grid]
    vals = [a["values"] for a in spec.grid]
    cells = spec.cells
    rho, tol = tuple(spec.config(0).rho), spec.theorem1_tol

    def value(m: dict, sel: np.ndarray) -> float | None:
        s = controller_summary({k: v[sel] for k, v in m.items()}, rho, tol)
        if quantity == "failure_rate":
            return s["failure_rate"]
        if quantity == "theorem1_inside":
            return s["theorem1"]["inside_bound_fraction"]
        metric, _, stat = quantity.rpartition("_")
        return s["metrics"][metric][stat]

    def pooled(m: dict, i: int, j: int | None) -> float:
        cell_ids = [c for c, cell in enumerate(cells) if cell[axes_names[0]] == vals[0][i] and
                    (j is None or cell[axes_names[1]] == vals[1][j])]
        v = value(m, np.isin(results["cell"], cell_ids))
        return np.nan if v is None else float(v)

    out = {}
    for lab, m in results["metrics"].items():
        if len(axes_names) == 1:
            out[lab] = np.array([pooled(m, i, None) for i in range(len(vals[0]))])
        else:
            out[lab] = np.array([[pooled(m, i, j) for i in range(len(vals[0]))]
                                 for j in range(len(vals[1]))])
    return out


def grid_figure(spec: SweepSpec, results: dict[str, Any], quantity: str) -> Any:
    """Heatmaps over the first two grid axes (other axes pooled), one panel per controller
    on one shared colour scale (rates from 0 to 1), of ``quantity``: "failure_rate",
    "theorem1_inside" or "<metric>_p95"/"_median"/"_mean"; with one axis, curves instead.
    Cells without a value are hatched, and the legend says why."""
    axes_names = [a["axis"] for a in spec.grid]
    vals = [a["values"] for a in spec.grid]
    labels = list(results["metrics"])
    data = grid_values(spec, results, quantity)
    pooled_note = "" if len(axes_names) <= 2 else \
        f" ({', '.join(axis_label(a).split(' (')[0] for a in axes_names[2:])} pooled)"
    if len(axes_names) == 1:
        fig, ax = new_figure(1, 1, figsize=(7, 4.6))
        for lab in labels:
            ax[0, 0].plot(vals[0], data[lab], "o-", label=lab)
        ax[0, 0].set_xlabel(axis_label(axes_names[0]))
        ax[0, 0].set_ylabel(quantity_label(quantity), fontsize="small")
        if quantity in RATES:
            ax[0, 0].set_ylim(-0.03, 1.03)
        ax[0, 0].grid(True, alpha=0.3)
        if any(np.isnan(v).any() for v in data.values()):
            ax[0, 0].set_title(f"missing points: {_NO_VALUE.get(quantity, _NO_VALUE_METRIC)}",
                               fontsize="small")
        fig.suptitle(f"{quantity_title(quantity)} over the grid{pooled_note}",
                     fontsize="medium")
        figure_legend(fig, [ax[0, 0]])
        return fig
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle

    allv = np.concatenate([v.ravel() for v in data.values()])
    finite = allv[np.isfinite(allv)]
    if quantity in RATES:
        vmin, vmax = 0.0, 1.0
    elif finite.size:
        vmin, vmax = float(finite.min()), float(finite.max())
        if vmax <= vmin:
            vmin, vmax = vmin - 0.5 * abs(vmin) - 1e-12, vmax + 0.5 * abs(vmax) + 1e-12
    else:
        vmin, vmax = 0.0, 1.0
    norm = Normalize(vmin, vmax)
    fig, ax = new_figure(1, len(labels), figsize=(4.6 * len(labels) + 1.6, 4.9), sharey=True)
    cmap = "viridis"
    im = None
    any_nan = False
    for k, lab in enumerate(labels):
        a = ax[0, k]
        z = data[lab]
        a.add_patch(Rectangle((-0.5, -0.5), z.shape[1], z.shape[0], facecolor="white",
                              edgecolor="0.6", hatch="///", lw=0, zorder=0))
        im = a.imshow(np.ma.masked_invalid(z), origin="lower", aspect="auto", cmap=cmap,
                      norm=norm, zorder=1)
        a.set_xticks(range(len(vals[0])), [f"{v:g}" for v in vals[0]])
        a.set_yticks(range(len(vals[1])), [f"{v:g}" for v in vals[1]])
        a.set_xlabel(axis_label(axes_names[0]))
        if k == 0:
            a.set_ylabel(axis_label(axes_names[1]))
        a.set_title(lab)
        for j in range(z.shape[0]):
            for i in range(z.shape[1]):
                if np.isnan(z[j, i]):
                    any_nan = True
                    a.text(i, j, "no value", ha="center", va="center", color="0.3",
                           fontsize=7)
                    continue
                light = norm(z[j, i]) > 0.6
                a.text(i, j, f"{z[j, i]:.3g}", ha="center", va="center",
                       color="k" if light else "w", fontsize=8)
    assert im is not None
    fig.colorbar(im, ax=list(ax[0]), label=quantity_label(quantity), shrink=0.95)
    if any_nan:
        fig.legend(handles=[_nan_patch(quantity)], loc="outside lower center",
                   fontsize="small", frameon=False)
    fig.suptitle(f"{quantity_title(quantity)}\nover the grid, per controller, on one colour "
                 f"scale{pooled_note}", fontsize="medium")
    return fig


def worst_indices(m: dict[str, np.ndarray], k: int) -> np.ndarray:
    """The ``k`` worst trajectories: failures first (earliest first), then the largest
    max(max|e_x|, max|e_z|)."""
    failed = np.asarray(m["failed"], bool)
    err = np.maximum(np.asarray(m["max_abs_ex"], np.float64),
                     np.asarray(m["max_abs_ez"], np.float64))
    err = np.where(np.isfinite(err), err, np.inf)
    t_fail = np.asarray(m["t_fail"], np.float64)
    order = np.lexsort((-err, np.where(failed, t_fail, np.inf), ~failed))
    return order[:k]


def resimulate(spec: SweepSpec, ctrl: int, cell: int, index: int, save_every: int = 1) -> dict:
    """Simulate trajectory ``index`` of grid cell ``cell`` again for controller ``ctrl`` (its
    draws regenerated from the seed), keeping the time history; returns time, states,
    inputs, reference (N, 2) and the metrics."""
    c = cell * spec.parts_per_cell + index // spec.chunk_size
    draw = draw_chunk(spec, c).take(np.array([index % spec.chunk_size]))
    period = None if draw.control_period is None else float(draw.control_period[0])
    cfg = controller_config(spec, cell, spec.controllers[ctrl], period)
    res = simulate_batch(cfg, draw.x0s, draw.disturbances, t_final=spec.horizon, dt=spec.dt,
                         plants=draw.plants, sensors=draw.sensors,
                         controller=get_controller(spec.controllers[ctrl]["name"], cfg),
                         metrics_only=False, save_every=save_every,
                         diagnostics=spec.diagnostics, block=1,
                         devices=(jax.local_devices()[0],), dtype=spec.precision)
    ref = cfg.reference
    ref_t = np.asarray(jax.vmap(lambda t: jnp.asarray(ref(t)))(jnp.asarray(res.time)))
    return {"time": res.time, "states": res.trajectories["states"][0],
            "inputs": res.trajectories["inputs_raw"][0], "reference": ref_t,
            "metrics": {k: np.asarray(v)[0].item() for k, v in res.metrics.items()}}


def worst_figure(spec: SweepSpec, results: dict[str, Any], label: str, k: int) -> Any:
    """The ``k`` worst trajectories of a controller: e_x, e_z, theta, u1, u2 against time;
    a spike that would flatten a panel (the inputs' first instants, say) is clipped to a
    stated range and marked."""
    ctrl = [c["label"] for c in spec.controllers].index(label)
    m = results["metrics"][label]
    every = max(1, spec.n_steps // 2000)
    while spec.n_steps % every:
        every -= 1
    fig, axes = new_figure(5, 1, figsize=(9, 11), sharex=True)
    names = ("x - x* (m)", "z - z* (m)", "θ (rad)", "u1 commanded (m/s²)",
             "u2 commanded (rad/s²)")
    units = ("m", "m", "rad", "m/s²", "rad/s²")
    curves_by_panel: list[list[np.ndarray]] = [[] for _ in names]
    time = None
    for row in worst_indices(m, k):
        cell, index = int(results["cell"][row]), int(results["index"][row])
        r = resimulate(spec, ctrl, cell, index, every)
        s, u = r["states"], r["inputs"]
        curves = (s[:, 0] - r["reference"][:, 0], s[:, 1] - r["reference"][:, 1], s[:, 2],
                  u[:, 0], u[:, 1])
        tag = (f"failed at {m['t_fail'][row]:.3g} s" if m["failed"][row] else
               f"max |e_x| {m['max_abs_ex'][row]:.3g} m, max |e_z| {m['max_abs_ez'][row]:.3g} m")
        time = r["time"]
        for ax, y, keep in zip(axes[:, 0], curves, curves_by_panel, strict=True):
            ax.plot(r["time"], y, lw=1, label=f"cell {cell} #{index}: {tag}")
            keep.append(y)
    for ax, name, unit, ys in zip(axes[:, 0], names, units, curves_by_panel, strict=True):
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        if ys and time is not None:
            clip_spikes(ax, time, ys, unit=unit)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"{label}: the {k} worst trajectories of the sweep (failures first, then the "
                 "largest error)", fontsize="medium")
    figure_legend(fig, [axes[0, 0]], ncol=1)
    return fig


def make_figures(spec: SweepSpec, results: dict[str, Any]) -> dict[str, Any]:
    """Every figure of a finished sweep, file name -> Figure: the ECDFs and histograms, the
    grid heatmaps (with a grid) and the worst trajectories (``worst`` > 0)."""
    figs = {"ecdf_errors.png": distributions(results, "ecdf"),
            "hist_errors.png": distributions(results, "hist")}
    if spec.grid:
        for q in ("max_abs_ex_p95", "max_abs_ez_p95", "failure_rate", "theorem1_inside"):
            figs[f"grid_{q}.png"] = grid_figure(spec, results, q)
    if spec.worst:
        for lab in results["metrics"]:
            figs[f"worst_{lab}.png"] = worst_figure(spec, results, lab, spec.worst)
    return figs


#: resolution of the sweep's PNGs (dots per inch)
DPI = 110


def write_figures(out: str | pathlib.Path, spec: SweepSpec, results: dict[str, Any]) -> list[str]:
    """Write every figure of :func:`make_figures` into ``out/figures``; returns the file
    names."""
    folder = pathlib.Path(out) / "figures"
    names = []
    for name, fig in make_figures(spec, results).items():
        save_png(fig, folder / name, DPI)
        names.append(name)
    return names
