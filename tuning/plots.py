"""Figures of a tuning run: the loss, the eigenvalue paths, gradient against derivative-free.

Each function takes the data it draws (the history columns of ``history.csv``) and returns a
matplotlib Figure; :func:`save_all` writes the PNGs.
"""

from __future__ import annotations

import io
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fasjax._io import atomic_write_bytes


def _plt() -> Any:
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def loss_figure(history: Mapping[str, Sequence[float]]) -> Any:
    """Training loss and its weighted terms against the iteration (log scale)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    it = np.asarray(history["iteration"])
    ax.semilogy(it, history["loss"], "k-", lw=2, label="loss")
    loss = np.asarray(history["loss"], float)
    for k in history:
        v = np.asarray(history[k], float)
        if k.startswith("term_") and np.any(v > 0):
            ax.semilogy(it, np.where(v > 0, v, np.nan), lw=1, label=k[5:])  # 0: not drawn
    finite = loss[np.isfinite(loss) & (loss > 0)]
    if finite.size:
        ax.set_ylim(bottom=1e-3 * float(np.min(finite)))
    ax.set_xlabel("iteration")
    ax.set_ylabel("training loss")
    ax.set_title("Gradient-based tuning: training loss")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def eigenvalue_figure(history: Mapping[str, Sequence[float]]) -> Any:
    """Paths of the F eigenvalues in the complex plane, with Condition 1's line Re = -mu/2."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    mu = np.asarray(history["mu"])
    for ax, ch, n in ((axes[0], "x", 4), (axes[1], "z", 2)):
        for k in range(1, n + 1):
            re = np.asarray(history[f"{ch}{k}_re"])
            im = np.asarray(history[f"{ch}{k}_im"])
            (line,) = ax.plot(re, im, "-", lw=1.2, label=f"lambda_{k}")
            ax.plot(re[0], im[0], "o", color=line.get_color(), mfc="none")
            ax.plot(re[-1], im[-1], "*", color=line.get_color(), ms=10)
        ax.axvline(-mu[-1] / 2, color="r", ls="--", lw=1.2,
                   label=f"Condition 1: Re = -mu/2 = {-mu[-1] / 2:.3g}")
        if mu[0] != mu[-1]:
            ax.axvline(-mu[0] / 2, color="r", ls=":", lw=1, label="(at the start)")
        lo = min(float(np.min([history[f"{ch}{k}_re"] for k in range(1, n + 1)])), -mu[-1])
        ax.axvspan(-mu[-1] / 2, max(0.0, -mu[-1] / 2) + 0.05 * abs(lo), color="r", alpha=0.08)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("Re(lambda) (1/s)")
        ax.set_ylabel("Im(lambda) (1/s)")
        ax.set_title(f"{ch}-subsystem eigenvalues (o start, * end)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def baseline_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float],
                                             Sequence[float]]]) -> Any:
    """Best training merit so far against the rollouts spent (left) and the wall time
    (right), one curve per method: ``curves[name] = (rollouts, seconds, merit)``."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0), sharey=True)
    for name, (rollouts, seconds, values) in curves.items():
        best = np.minimum.accumulate(np.asarray(values, float))
        axes[0].semilogy(rollouts, best, lw=1.8, label=name)
        axes[1].semilogy(seconds, best, lw=1.8, label=name)
    axes[0].set_xlabel("trajectory rollouts (a gradient counted at its measured cost)")
    axes[1].set_xlabel("wall time (s)")
    axes[0].set_ylabel("best training merit so far (loss + penalty)")
    for ax in axes:
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].legend(loc="upper right", fontsize=8)
    fig.suptitle("Gradient descent against derivative-free search, same budget")
    fig.tight_layout()
    return fig


def save_all(out: pathlib.Path, history: Mapping[str, Sequence[float]],
             curves: Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[float]]]
             | None) -> list[str]:
    """Write loss.png, eigenvalues.png (and baseline.png); returns the file names."""
    plt = _plt()
    names = []
    figs = [("loss.png", loss_figure(history)), ("eigenvalues.png", eigenvalue_figure(history))]
    if curves:
        figs.append(("baseline.png", baseline_figure(curves)))
    for name, fig in figs:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        atomic_write_bytes(out / name, buf.getvalue())  # a full disk: one ResultsFolderError
        names.append(name)
    return names
