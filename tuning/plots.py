"""Figures of a tuning run: the loss, the eigenvalue paths, gradient against derivative-free.

Each function takes the data it draws (the history columns of ``history.csv``) and returns a
matplotlib Figure (Agg canvas, legends outside the data); :func:`save_all` writes the PNGs.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fasjax._plotting import figure_legend, line_style, new_figure, save_png

#: resolution of the tuning PNGs (dots per inch)
DPI = 110


def loss_figure(history: Mapping[str, Sequence[float]]) -> Any:
    """Training loss and its weighted terms against the iteration (log scale)."""
    fig, axes = new_figure(1, 1, figsize=(7.0, 4.8))
    ax = axes[0, 0]
    it = np.asarray(history["iteration"])
    ax.semilogy(it, history["loss"], "k-", lw=2, label="loss")
    loss = np.asarray(history["loss"], float)
    k = 0
    for name in history:
        v = np.asarray(history[name], float)
        if name.startswith("term_") and np.any(v > 0):
            ax.semilogy(it, np.where(v > 0, v, np.nan), label=f"term: {name[5:]}",
                        **line_style(k))  # 0: not drawn
            k += 1
    finite = loss[np.isfinite(loss) & (loss > 0)]
    if finite.size:
        ax.set_ylim(bottom=1e-3 * float(np.min(finite)))
    ax.set_xlabel("iteration (count)")
    ax.set_ylabel("training loss and its weighted terms (1)")
    ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Gradient-based tuning: the training loss against the iteration")
    figure_legend(fig)
    return fig


def eigenvalue_figure(history: Mapping[str, Sequence[float]]) -> Any:
    """Paths of the F eigenvalues in the complex plane, with Condition 1's line Re = -mu/2."""
    fig, axes2 = new_figure(1, 2, figsize=(11, 5.0))
    axes = axes2[0]
    mu = np.asarray(history["mu"])
    for ax, ch, n in ((axes[0], "x", 4), (axes[1], "z", 2)):
        for k in range(1, n + 1):
            re = np.asarray(history[f"{ch}{k}_re"])
            im = np.asarray(history[f"{ch}{k}_im"])
            color = f"C{k - 1}"
            ax.plot(re, im, "-", lw=1.2, color=color, label=f"λ_{k}")
            ax.plot(re[0], im[0], "o", color=color, mfc="none")
            ax.plot(re[-1], im[-1], "*", color=color, ms=10)
        ax.plot([], [], "o", color="k", mfc="none", label="start")
        ax.plot([], [], "*", color="k", ms=10, label="end")
        ax.axvline(-mu[-1] / 2, color="r", ls="--", lw=1.2,
                   label=f"Condition 1: Re λ = -μ/2 = {-mu[-1] / 2:.3g} 1/s (at the end)")
        if mu[0] != mu[-1]:
            ax.axvline(-mu[0] / 2, color="r", ls=":", lw=1, label="Condition 1 at the start")
        lo = min(float(np.min([history[f"{ch}{k}_re"] for k in range(1, n + 1)])), -mu[-1])
        ax.axvspan(-mu[-1] / 2, max(0.0, -mu[-1] / 2) + 0.05 * abs(lo), color="r", alpha=0.08,
                   label="forbidden by Condition 1")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("Re λ (1/s)")
        ax.set_ylabel("Im λ (1/s)")
        ax.set_title(f"{ch}-subsystem eigenvalues", fontsize="medium")
        ax.grid(True, alpha=0.3)
    fig.suptitle("Paths of the designed closed-loop eigenvalues during the tuning")
    figure_legend(fig, list(axes))
    return fig


def baseline_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float],
                                             Sequence[float]]]) -> Any:
    """Best training merit so far against the rollouts spent (left) and the wall time
    (right), one curve per method: ``curves[name] = (rollouts, seconds, merit)``."""
    fig, axes2 = new_figure(1, 2, figsize=(11, 4.8), sharey=True)
    axes = axes2[0]
    for i, (name, (rollouts, seconds, values)) in enumerate(curves.items()):
        best = np.minimum.accumulate(np.asarray(values, float))
        axes[0].semilogy(rollouts, best, label=name, **dict(line_style(i), lw=1.8))
        axes[1].semilogy(seconds, best, label=name, **dict(line_style(i), lw=1.8))
    axes[0].set_xlabel("trajectory rollouts (count; a gradient at its measured cost)")
    axes[1].set_xlabel("wall time (s)")
    axes[0].set_ylabel("best training merit so far (loss + penalty, 1)")
    for ax in axes:
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Gradient descent against derivative-free search, same budget")
    figure_legend(fig, [axes[0]])
    return fig


def make_figures(history: Mapping[str, Sequence[float]],
                 curves: Mapping[str, tuple[Sequence[float], Sequence[float],
                                            Sequence[float]]] | None) -> dict[str, Any]:
    """Every figure of a tuning run, file name -> Figure (baseline.png with ``curves``)."""
    figs = {"loss.png": loss_figure(history), "eigenvalues.png": eigenvalue_figure(history)}
    if curves:
        figs["baseline.png"] = baseline_figure(curves)
    return figs


def save_all(out: pathlib.Path, history: Mapping[str, Sequence[float]],
             curves: Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[float]]]
             | None) -> list[str]:
    """Write loss.png, eigenvalues.png (and baseline.png) atomically; returns the names."""
    names = []
    for name, fig in make_figures(history, curves).items():
        save_png(fig, pathlib.Path(out) / name, DPI)
        names.append(name)
    return names
