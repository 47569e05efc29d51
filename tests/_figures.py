"""Checks a reviewer makes of every figure, made on the Figure objects the commands save.

:func:`check_figure` renders a figure on its Agg canvas and asserts, in display coordinates:

* no legend's box covers more than ``max_covered`` of the plotted data of any panel (the
  lines, markers, bars, spans and image cells, each line sampled every 2 pixels along its
  drawn path, so that a legend over a long straight line counts as covering it);
* every panel (insets included) and every colour bar has an axis label with a unit in
  parentheses or brackets, on each axis, or shares the axis with a panel whose label has one;
* the figure has a title (its suptitle or a panel's title), and no title, axis label or
  legend entry runs off the canvas;
* the images and colour-mapped collections of the figure's panels share one colour scale
  (the same norm limits and colour map), so that a colour means one value across panels.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

UNIT = re.compile(r"\([^()]*\S[^()]*\)|\[[^\[\]]*\S[^\[\]]*\]")
#: spacing of the points sampled along a drawn path (pixels)
STEP_PX = 2.0


def has_unit(label: str) -> bool:
    """Whether an axis label names a unit: "(m)", "[rad/s]", "(1)"."""
    return bool(UNIT.search(label or ""))


def _is_colorbar(ax: Any) -> bool:
    return getattr(ax, "_colorbar", None) is not None


def _densify(xy: np.ndarray) -> np.ndarray:
    """Points every STEP_PX pixels along a polyline in display coordinates (NaN breaks)."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    finite = np.all(np.isfinite(xy), axis=1)
    if len(xy) < 2:
        return xy[finite]
    a, b = xy[:-1], xy[1:]
    ok = finite[:-1] & finite[1:]
    a, b = a[ok], b[ok]
    n = np.minimum((np.hypot(*(b - a).T) // STEP_PX).astype(int), 5000)
    seg = np.repeat(np.arange(len(a)), n)
    # the k-th of n points of a segment lies at k / n of it (k = 0 .. n - 1)
    k = np.arange(seg.size) - np.repeat(np.cumsum(n) - n, n)
    s = (k / np.repeat(np.maximum(n, 1), n))[:, None]
    return np.concatenate([xy[finite], a[seg] + s * (b[seg] - a[seg])])


def _path_points(path: Any, transform: Any, closed: bool = False) -> np.ndarray:
    """A path's drawn points in display coordinates (each polyline of the path densified)."""
    pts = []
    for poly in path.to_polygons(transform=transform, closed_only=False):
        poly = np.asarray(poly, float)
        if closed and len(poly) > 2:
            poly = np.concatenate([poly, poly[:1]])
        pts.append(_densify(poly))
    return np.concatenate(pts) if pts else np.empty((0, 2))


def data_points(ax: Any) -> np.ndarray:
    """Every plotted point of a panel in display coordinates, (n, 2), inside the panel."""
    pts = []
    for line in ax.get_lines():
        if not line.get_visible():
            continue
        xy = line.get_transform().transform(np.asarray(line.get_xydata(), float))
        with np.errstate(invalid="ignore"):
            drawn = line.get_linestyle() not in ("None", "none", "", " ")
        pts.append(_densify(xy) if drawn else xy[np.all(np.isfinite(xy), axis=1)])
    for coll in ax.collections:
        if not coll.get_visible() or type(coll).__name__ == "QuadMesh":
            continue
        offsets = np.asarray(coll.get_offsets(), float)
        if offsets.size and len(coll.get_paths()) <= 1:  # scatter: one marker per offset
            pts.append(coll.get_offset_transform().transform(offsets))
            continue
        for path in coll.get_paths():
            pts.append(_path_points(path, coll.get_transform()))
    for patch in ax.patches:
        if patch.get_visible():
            pts.append(_path_points(patch.get_path(), patch.get_transform(), closed=True))
    for im in ax.images:
        arr = np.asarray(im.get_array())
        x0, x1, y0, y1 = im.get_extent()
        ny, nx = arr.shape[:2]
        xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
        gx, gy = np.meshgrid(xs, ys)
        pts.append(ax.transData.transform(np.column_stack([gx.ravel(), gy.ravel()])))
    if not pts:
        return np.empty((0, 2))
    p = np.concatenate(pts)
    p = p[np.all(np.isfinite(p), axis=1)]
    box = ax.bbox
    inside = (p[:, 0] >= box.x0 - 0.5) & (p[:, 0] <= box.x1 + 0.5) & \
        (p[:, 1] >= box.y0 - 0.5) & (p[:, 1] <= box.y1 + 0.5)
    return p[inside]


def _all_axes(fig: Any) -> list[Any]:
    out = []
    for ax in fig.axes:
        out.append(ax)
        out.extend(getattr(ax, "child_axes", []))
    return [ax for ax in out if ax.get_visible()]


def _legends(fig: Any) -> list[Any]:
    legs = list(fig.legends)
    for ax in _all_axes(fig):
        if ax.get_legend() is not None:
            legs.append(ax.get_legend())
    return [leg for leg in legs if leg.get_visible()]


def legend_coverage(fig: Any) -> list[tuple[str, float]]:
    """For every (legend, panel) pair: a description and the fraction of the panel's
    plotted points that the legend's box covers."""
    renderer = fig.canvas.get_renderer()
    out = []
    for i, leg in enumerate(_legends(fig)):
        box = leg.get_window_extent(renderer)
        for ax in _all_axes(fig):
            if _is_colorbar(ax):
                continue
            p = data_points(ax)
            if len(p) == 0:
                continue
            inside = (p[:, 0] > box.x0) & (p[:, 0] < box.x1) & (p[:, 1] > box.y0) & \
                (p[:, 1] < box.y1)
            out.append((f"legend {i} over panel {ax.get_title() or ax.get_ylabel()!r}",
                        float(np.mean(inside))))
    return out


def _labelled(ax: Any, axis: str) -> bool:
    """Whether this axis, or one it shares, has a label with a unit."""
    get = "get_xlabel" if axis == "x" else "get_ylabel"
    if has_unit(getattr(ax, get)()):
        return True
    shared = ax.get_shared_x_axes() if axis == "x" else ax.get_shared_y_axes()
    return any(has_unit(getattr(s, get)()) for s in shared.get_siblings(ax))


def _shows_axis(ax: Any, axis: str) -> bool:
    a = ax.xaxis if axis == "x" else ax.yaxis
    return a.get_visible() and bool(a.get_ticklocs().size) and ax.axison


def unlabelled_axes(fig: Any) -> list[str]:
    """The axes of panels and colour bars without a label with a unit."""
    bad = []
    for ax in _all_axes(fig):
        if _is_colorbar(ax):
            cb = ax._colorbar
            label = ax.get_ylabel() if cb.orientation == "vertical" else ax.get_xlabel()
            if not has_unit(label):
                bad.append(f"colour bar {label!r}")
            continue
        for axis in ("x", "y"):
            if _shows_axis(ax, axis) and not _labelled(ax, axis):
                label = ax.get_xlabel() if axis == "x" else ax.get_ylabel()
                bad.append(f"{axis} axis {label!r} of panel {ax.get_title()!r}")
    return bad


def colour_scales(fig: Any) -> set[tuple]:
    """The distinct colour scales (norm limits, colour map) of the figure's panels."""
    scales = set()
    for ax in _all_axes(fig):
        if _is_colorbar(ax):
            continue
        for m in list(ax.images) + [c for c in ax.collections if c.get_array() is not None]:
            norm = m.norm
            scales.add((round(float(norm.vmin), 12), round(float(norm.vmax), 12),
                        m.get_cmap().name))
    return scales


def texts_outside(fig: Any) -> list[str]:
    """The titles, axis labels and legend entries that do not lie wholly on the canvas."""
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    texts = [fig._suptitle] if fig._suptitle is not None else []
    for ax in _all_axes(fig):
        texts += [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label]
    for leg in _legends(fig):
        texts += list(leg.get_texts())
    out = []
    for t in texts:
        if not t.get_visible() or not t.get_text().strip():
            continue
        e = t.get_window_extent(renderer)
        if e.x0 < box.x0 - 1 or e.x1 > box.x1 + 1 or e.y0 < box.y0 - 1 or e.y1 > box.y1 + 1:
            out.append(t.get_text()[:60])
    return out


def check_figure(fig: Any, name: str, *, max_covered: float = 0.01) -> None:
    """Assert every property of the module docstring for the figure ``name``."""
    fig.canvas.draw()
    problems = []
    for what, frac in legend_coverage(fig):
        if frac > max_covered:
            problems.append(f"{what} covers {100 * frac:.1f} % of its data")
    problems += [f"{b} has no unit" for b in unlabelled_axes(fig)]
    problems += [f"text {t!r} runs off the figure" for t in texts_outside(fig)]
    titles = [fig.get_suptitle()] + [ax.get_title(loc) for ax in fig.axes
                                     for loc in ("center", "left")]
    if not any(t.strip() for t in titles):
        problems.append("no title")
    scales = colour_scales(fig)
    if len(scales) > 1:
        problems.append(f"the panels use {len(scales)} colour scales: {sorted(scales)}")
    assert not problems, f"{name}: " + "; ".join(problems)


def check_figures(figures: dict[str, Any], **kw: Any) -> None:
    """:func:`check_figure` on every figure of a dict name -> Figure."""
    assert figures, "no figures"
    for name, fig in figures.items():
        check_figure(fig, name, **kw)
