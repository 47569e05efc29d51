"""Figure conventions shared by every command's figures.

Every figure is a :class:`matplotlib.figure.Figure` on its own Agg canvas (no pyplot state),
laid out by matplotlib's constrained layout, with its legends outside the data: one legend
for the whole figure below the panels (:func:`figure_legend`) or one beside a panel
(:func:`legend_beside`). Axis labels carry their unit in parentheses, ``"time (s)"``,
``"x - x* (m)"``; dimensionless quantities say so, ``"(1)"``. A spike that would flatten a
panel is clipped to a stated range and marked (:func:`clip_spikes`). The figure functions
return their Figure, so that the tests can inspect exactly what the commands save.
"""

from __future__ import annotations

import io
import pathlib
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

#: legend entries longer than this lose their parenthesised description (a compared
#: controller's label carries its registry description, too long for a legend)
LEGEND_LABEL_MAX = 40


def new_figure(rows: int = 1, cols: int = 1, *, figsize: tuple[float, float],
               layout: Any = "constrained", **subplots: Any) -> tuple[Any, np.ndarray]:
    """A Figure on an Agg canvas (constrained layout unless ``layout`` says otherwise) and
    its ``rows x cols`` axes (a 2-D array); ``subplots`` go to :meth:`Figure.subplots`
    (``sharex``, ``gridspec_kw``...)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False, **subplots))
    return fig, axes


_LINESTYLES = ("-", "--", "-.", ":")


def line_style(index: int) -> dict[str, Any]:
    """The style of the ``index``-th of several compared curves: colour and dash pattern both
    vary, so that curves lying on top of each other stay visible."""
    return {"color": f"C{index % 10}", "ls": _LINESTYLES[index % len(_LINESTYLES)],
            "lw": 1.3}


def short_label(label: str) -> str:
    """A legend label: a long one loses its trailing " (description)"."""
    return label.split(" (")[0] if len(label) > LEGEND_LABEL_MAX else label


def _entries(axes: Iterable[Any], only: Callable[[str], bool] | None = None
             ) -> tuple[list[Any], list[str]]:
    """The legend entries of several axes whose label passes ``only``, each label once
    (first handle wins)."""
    handles, labels, seen = [], [], set()
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in seen and (only is None or only(lab)):
                seen.add(lab)
                handles.append(h)
                labels.append(short_label(lab))
    return handles, labels


def figure_legend(fig: Any, axes: Iterable[Any] | None = None, *, where: str = "bottom",
                  ncol: int | None = None, fontsize: str = "small",
                  only: Callable[[str], bool] | None = None) -> Any:
    """One legend for the whole figure, outside every panel: below them (``where =
    "bottom"``) or to their right (``"right"``); entries gathered from ``axes`` (default:
    all of the figure's) whose label passes ``only``, each label once. Returns the legend,
    or None without entries."""
    handles, labels = _entries(fig.axes if axes is None else axes, only)
    if not handles:
        return None
    if where == "bottom":
        n = ncol or min(len(labels), 3 if max(len(s) for s in labels) > 28 else 4)
        return fig.legend(handles, labels, loc="outside lower center", ncol=n,
                          fontsize=fontsize, frameon=False)
    return fig.legend(handles, labels, loc="outside right upper", ncol=ncol or 1,
                      fontsize=fontsize, frameon=False)


def legend_beside(ax: Any, *, fontsize: str = "small",
                  only: Callable[[str], bool] | None = None, **kw: Any) -> Any:
    """The axes' legend (the entries whose label passes ``only``) to the right of its
    panel, outside the data; None without entries."""
    handles, labels = _entries([ax], only)
    if not handles:
        return None
    return ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                     borderaxespad=0.0, fontsize=fontsize, frameon=False, **kw)


def clip_spikes(ax: Any, x: np.ndarray, ys: Sequence[np.ndarray], *, unit: str,
                ratio: float = 4.0, keep: float = 99.0) -> str | None:
    """Clip the y-range of a panel whose curves ``ys`` (against ``x``) hold a spike: if the
    full range is more than ``ratio`` times the range of the central ``keep`` % of the
    samples, the axis is limited to that range (padded by 15 %), each sample beyond it is
    marked by a triangle on the panel's edge, and a note in the panel states the range and
    the largest value left out. Returns that note (None when nothing was clipped)."""
    values = np.concatenate([np.asarray(y, float).ravel() for y in ys])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    lo, hi = float(np.min(values)), float(np.max(values))
    qlo, qhi = np.percentile(values, [(100.0 - keep) / 2, (100.0 + keep) / 2])
    span = max(float(qhi - qlo), 1e-12 * max(abs(lo), abs(hi), 1.0))
    if hi - lo <= ratio * span:
        return None
    pad = 0.15 * span
    return clip_to(ax, x, ys, float(qlo) - pad, float(qhi) + pad, unit=unit)


def clip_to(ax: Any, x: np.ndarray, ys: Sequence[np.ndarray], bottom: float, top: float, *,
            unit: str) -> str | None:
    """Limit a panel to [``bottom``, ``top``]; if any sample of the curves ``ys`` lies
    beyond, mark each by a triangle on the panel's edge and state the range and the largest
    value left out in a note above the panel (returned; None when nothing lies beyond)."""
    ax.set_ylim(bottom, top)
    worst_x, worst_y = None, 0.0
    for y in ys:
        y = np.asarray(y, float)
        above, below = y > top, y < bottom
        for where, edge, marker in ((above, top, "^"), (below, bottom, "v")):
            if np.any(where):
                ax.plot(np.asarray(x)[where], np.full(int(where.sum()), edge), marker,
                        color="k", ms=4)
        out = above | below
        if np.any(out):
            i = int(np.argmax(np.where(out, np.abs(y), -np.inf)))
            if abs(y[i]) > abs(worst_y):
                worst_x, worst_y = float(np.asarray(x)[i]), float(y[i])
    if worst_x is None:
        return None
    note = (f"range clipped to [{bottom:.3g}, {top:.3g}] {unit} (▲▼: beyond it; peak "
            f"{worst_y:.3g} {unit} at {worst_x:.3g} s)")
    ax.set_title(note, fontsize="x-small", loc="right", color="0.25")
    return note


def png_bytes(fig: Any, dpi: int) -> bytes:
    """The figure as PNG bytes at ``dpi`` (no software tag: the bytes depend on the data
    only)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def save_png(fig: Any, path: str | pathlib.Path, dpi: int) -> None:
    """Write the figure atomically as PNG at ``dpi``."""
    from ._io import atomic_write_bytes

    atomic_write_bytes(pathlib.Path(path), png_bytes(fig, dpi))
