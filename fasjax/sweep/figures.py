"""Figures of a finished sweep: ECDFs and histograms of the error metrics per controller,
heatmaps (or curves) over the grid, and the few worst trajectories, simulated again.

Figures are drawn on Agg canvases (no pyplot state) and written atomically as PNG.
"""

from __future__ import annotations

import io
import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._io import atomic_write_bytes
from .._simulate import simulate_batch
from ..controllers import get_controller
from .scenarios import controller_config, draw_chunk
from .spec import SweepSpec
from .statistics import ERROR_METRICS, controller_summary

_LABELS = {"max_abs_ex": "max |x - x*| (m)", "max_abs_ez": "max |z - z*| (m)",
           "rms_ex": "RMS of x - x* (m)", "rms_ez": "RMS of z - z* (m)"}


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Any, np.ndarray]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def _save(fig: Any, path: pathlib.Path) -> None:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    atomic_write_bytes(path, buf.getvalue())


def _included(m: dict[str, np.ndarray]) -> np.ndarray:
    ok = ~np.asarray(m["failed"], bool)
    for name in ERROR_METRICS:
        ok &= np.isfinite(np.asarray(m[name], np.float64))
    return ok


def distributions(results: dict[str, Any], kind: str = "ecdf") -> Any:
    """ECDFs (``kind="ecdf"``) or histograms (``"hist"``) of the error metrics, one curve per
    controller, over the trajectories that did not fail; returns the Figure."""
    fig, axes = _figure(2, 2, (10, 7))
    for ax, name in zip(axes.ravel(), ERROR_METRICS, strict=True):
        for lab, m in results["metrics"].items():
            v = np.sort(np.asarray(m[name], np.float64)[_included(m)])
            v = v[v > 0]
            if v.size == 0:
                continue
            if kind == "ecdf":
                ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=lab)
                ax.set_ylabel("fraction of trajectories")
            else:
                bins = np.geomspace(v[0], v[-1] * (1 + 1e-9), 40) if v[-1] > v[0] else 10
                ax.hist(v, bins=bins, histtype="step", label=lab)
                ax.set_ylabel("trajectories")
        ax.set_xscale("log")
        ax.set_xlabel(_LABELS[name])
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    return fig


def grid_figure(spec: SweepSpec, results: dict[str, Any], quantity: str) -> Any:
    """Heatmaps over the first two grid axes (other axes pooled), one panel per controller,
    of ``quantity``: "failure_rate", "theorem1_inside" or "<metric>_p95"/"_median"/"_mean";
    with one axis, curves instead."""
    axes_names = [a["axis"] for a in spec.grid]
    vals = [a["values"] for a in spec.grid]
    cells = spec.cells
    labels = list(results["metrics"])
    rho, tol = tuple(spec.config(0).rho), spec.theorem1_tol

    def value(m: dict, sel: np.ndarray) -> float:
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
        return np.nan if v is None else v

    if len(axes_names) == 1:
        fig, ax = _figure(1, 1, (6, 4))
        for lab in labels:
            ax[0, 0].plot(vals[0], [pooled(results["metrics"][lab], i, None)
                                    for i in range(len(vals[0]))], "o-", label=lab)
        ax[0, 0].set_xlabel(axes_names[0])
        ax[0, 0].set_ylabel(quantity)
        ax[0, 0].grid(True, alpha=0.3)
        ax[0, 0].legend()
        return fig
    fig, ax = _figure(1, len(labels), (4.8 * len(labels), 4))
    for k, lab in enumerate(labels):
        z = np.array([[pooled(results["metrics"][lab], i, j) for i in range(len(vals[0]))]
                      for j in range(len(vals[1]))])
        im = ax[0, k].imshow(z, origin="lower", aspect="auto", cmap="viridis")
        ax[0, k].set_xticks(range(len(vals[0])), [f"{v:g}" for v in vals[0]])
        ax[0, k].set_yticks(range(len(vals[1])), [f"{v:g}" for v in vals[1]])
        ax[0, k].set_xlabel(axes_names[0])
        ax[0, k].set_ylabel(axes_names[1])
        ax[0, k].set_title(f"{lab}: {quantity}")
        for j in range(z.shape[0]):
            for i in range(z.shape[1]):
                ax[0, k].text(i, j, "—" if np.isnan(z[j, i]) else f"{z[j, i]:.3g}",
                              ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax[0, k])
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
    """The ``k`` worst trajectories of a controller: e_x, e_z, theta, u1, u2 against time."""
    ctrl = [c["label"] for c in spec.controllers].index(label)
    m = results["metrics"][label]
    every = max(1, spec.n_steps // 2000)
    while spec.n_steps % every:
        every -= 1
    fig, axes = _figure(5, 1, (8, 10))
    names = ("e_x (m)", "e_z (m)", "theta (rad)", "u1 commanded (m/s^2)",
             "u2 commanded (rad/s^2)")
    for row in worst_indices(m, k):
        cell, index = int(results["cell"][row]), int(results["index"][row])
        r = resimulate(spec, ctrl, cell, index, every)
        s, u = r["states"], r["inputs"]
        curves = (s[:, 0] - r["reference"][:, 0], s[:, 1] - r["reference"][:, 1], s[:, 2],
                  u[:, 0], u[:, 1])
        tag = (f"failed at {m['t_fail'][row]:.3g} s" if m["failed"][row] else
               f"max|e_x| {m['max_abs_ex'][row]:.3g}, max|e_z| {m['max_abs_ez'][row]:.3g}")
        for ax, y in zip(axes[:, 0], curves, strict=True):
            ax.plot(r["time"], y, lw=1, label=f"cell {cell} #{index}: {tag}")
    for ax, name in zip(axes[:, 0], names, strict=True):
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    axes[0, 0].set_title(f"{label}: the {k} worst trajectories")
    axes[-1, 0].set_xlabel("time (s)")
    return fig


def write_figures(out: str | pathlib.Path, spec: SweepSpec, results: dict[str, Any]) -> list[str]:
    """Write every figure into ``out/figures``; returns the file names."""
    folder = pathlib.Path(out) / "figures"
    names = []

    def save(fig: Any, name: str) -> None:
        _save(fig, folder / name)
        names.append(name)

    save(distributions(results, "ecdf"), "ecdf_errors.png")
    save(distributions(results, "hist"), "hist_errors.png")
    if spec.grid:
        for q in ("max_abs_ex_p95", "max_abs_ez_p95", "failure_rate", "theorem1_inside"):
            save(grid_figure(spec, results, q), f"grid_{q}.png")
    if spec.worst:
        for lab in results["metrics"]:
            save(worst_figure(spec, results, lab, spec.worst), f"worst_{lab}.png")
    return names
