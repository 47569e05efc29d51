"""Figures 2-5 of the paper and the Theorem 1 / Assumption 2 figure, from the simulated cases.

Every curve is drawn straight from a :class:`fasjax.SimulationResult` (no resampling), so the
data behind a figure equal what :func:`fasjax.simulate` returns.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import Any

import jax
import numpy as np

from .._metrics import theorem1_envelope
from .._reference import reference_derivatives
from ._cases import Case

FIGURES: tuple[str, ...] = ("fig2_states", "fig3_errors", "fig4_trajectory", "fig5_thrusts",
                            "fig_lyapunov")
_STYLE: dict[str, dict[str, Any]] = {
    "nominal": dict(color="tab:red", ls="-", lw=1.3),
    "robust": dict(color="tab:blue", ls="-", lw=1.3),
    "tuned": dict(color="tab:green", ls="-", lw=1.3),
}
_OTHER = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink", "tab:gray")
REF_STYLE: dict[str, Any] = dict(color="k", ls="--", lw=1.0)


def style(case: Case, index: int) -> dict[str, Any]:
    """Line style of a case (paper cases fixed, others cycled)."""
    return dict(_STYLE.get(case.name, dict(color=_OTHER[index % len(_OTHER)], ls="-.", lw=1.1)))


def reference_attitude(case: Case) -> np.ndarray:
    """theta*(t) (rad) implied by the reference: atan2(x*'', g + z*'') at the N sample times,
    shape (N,)."""
    with jax.enable_x64(True):
        r = np.asarray(jax.jit(jax.vmap(
            lambda t: reference_derivatives(case.cfg.reference, t)))(
            np.asarray(case.result.time, np.float64)))
    return np.arctan2(r[:, 0, 2], case.cfg.gravity + r[:, 1, 2])


#: legend entries longer than this lose their parenthesised description (a compared
#: controller's label carries its registry description, too long for a legend)
LEGEND_LABEL_MAX = 40


def _legend(ax: Any, **kw: Any) -> None:
    """Legend inside the axes; long labels are cut before their " (description)", and more
    than eight entries go in two columns of smaller type, so that the legend fits the axes."""
    handles, labels = ax.get_legend_handles_labels()
    labels = [lab.split(" (")[0] if len(lab) > LEGEND_LABEL_MAX else lab for lab in labels]
    many = len(labels) > 8
    kw.setdefault("ncol", 2 if many else 1)
    kw.setdefault("fontsize", "x-small" if many else "small")
    ax.legend(handles, labels, loc="best", framealpha=0.85, **kw)


def _finish_time_axes(fig: Any, axes: Sequence[Any], ylabels: Sequence[str],
                      title: str) -> Any:
    """Label, grid and legend a column of axes sharing the time axis (s); title on top."""
    for ax, lab in zip(axes, ylabels, strict=True):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        _legend(ax)
    axes[-1].set_xlabel("time t [s]")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


def fig2_states(cases: Sequence[Case]) -> Any:
    """Paper Fig. 2: x, z, theta against the reference, with and without the compensator."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7.5, 7.0))
    r0 = cases[0].result
    axes[0].plot(r0.time, r0["x_ref"], label="reference x* = sin t", **REF_STYLE)
    axes[1].plot(r0.time, r0["z_ref"], label="reference z* = cos t", **REF_STYLE)
    axes[2].plot(r0.time, reference_attitude(cases[0]), label="reference theta*", **REF_STYLE)
    for i, c in enumerate(cases):
        for ax, name in zip(axes, ("x", "z", "theta"), strict=True):
            ax.plot(c.result.time, c.result[name], label=c.label, **style(c, i))
    return _finish_time_axes(fig, axes, ("x [m]", "z [m]", "θ [rad]"),
                             "Reference and actual states (paper Fig. 2)")


def fig3_errors(cases: Sequence[Case]) -> Any:
    """Paper Fig. 3: e_x = x - x*, e_z = z - z*, with and without the compensator."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7.5, 5.5))
    for i, c in enumerate(cases):
        for ax, name in zip(axes, ("e_x", "e_z"), strict=True):
            ax.plot(c.result.time, c.result[name], label=c.label, **style(c, i))
    for ax in axes:
        ax.axhline(0.0, color="k", lw=0.6)
    return _finish_time_axes(fig, axes, ("e_x = x − x* [m]", "e_z = z − z* [m]"),
                             "Tracking errors (paper Fig. 3)")


def fig4_trajectory(cases: Sequence[Case]) -> Any:
    """Paper Fig. 4: the x-z path against the reference circle, and the distance to the
    reference point |(e_x, e_z)| against time (the deviations are too small to see on the
    path itself)."""
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12.0, 5.6),
                                  gridspec_kw=dict(width_ratios=(1.0, 1.25)))
    r0 = cases[0].result
    ax.plot(r0["x_ref"], r0["z_ref"], label="reference (x*, z*)", **REF_STYLE)
    for i, c in enumerate(cases):
        st = style(c, i)
        ax.plot(c.result["x"], c.result["z"], label=c.label, **st)
        ax.plot(c.result["x"][:1], c.result["z"][:1], "o", color=st["color"], ms=5)
        dist = np.hypot(c.result["e_x"], c.result["e_z"])
        ax2.semilogy(c.result.time, np.maximum(dist, 1e-12), label=c.label, **st)
    ax.plot([], [], "ko", ms=5, label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Trajectory in the x-z plane (paper Fig. 4)")
    ax2.set_xlabel("time t [s]")
    ax2.set_ylabel("distance to the reference point √(e_x² + e_z²) [m]")
    ax2.set_title("Deviation from the reference")
    ax2.set_ylim(bottom=max(1e-12, 1e-3 * max(float(np.max(np.hypot(c.result["e_x"],
                 c.result["e_z"]))) for c in cases)))
    for a in (ax, ax2):
        a.grid(True, alpha=0.3)
        _legend(a)
    fig.tight_layout()
    return fig


def fig5_thrusts(cases: Sequence[Case]) -> Any:
    """Paper Fig. 5: rotor thrusts f1, f2 and their difference Δf = f1 − f2."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7.5, 7.0))
    for i, c in enumerate(cases):
        st = style(c, i)
        axes[0].plot(c.result.time, c.result["f1"], label=c.label, **st)
        axes[1].plot(c.result.time, c.result["f2"], label=c.label, **st)
        axes[2].plot(c.result.time, c.result["f1"] - c.result["f2"], label=c.label, **st)
    return _finish_time_axes(fig, axes, ("f1 [N]", "f2 [N]", "Δf = f1 − f2 [N]"),
                             "Rotor thrusts (paper Fig. 5)")


def fig_lyapunov(cases: Sequence[Case]) -> Any:
    """V_z(t), V_x(t) against Theorem 1's envelope (eq. 34) and bound, and the lumped
    disturbances psi_x, phi_x, psi_z = d2 against rho1, rho2."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, sharex=True, figsize=(11.0, 7.5))
    robust = next((c for c in cases if c.name == "robust"), cases[0])
    eps, mu = robust.cfg.epsilon_z, robust.cfg.mu
    rho1, rho2 = robust.cfg.rho
    floor = 1e-14
    for i, c in enumerate(cases):
        st = style(c, i)
        t = c.result.time
        for ax, name in ((axes[0, 0], "V_z"), (axes[0, 1], "V_x")):
            ax.semilogy(t, np.maximum(c.result[name], floor), label=f"{name}, {c.label}", **st)
        axes[1, 0].semilogy(t, np.maximum(np.abs(c.result["phi_x"]), floor),
                            label=f"|φ_x| true lumped, {c.label}", **st)
        axes[1, 0].semilogy(t, np.maximum(np.abs(c.result["psi_x"]), floor), alpha=0.6,
                            label=f"|ψ_x| Assumption 2, {c.label}",
                            **dict(st, ls=":"))
    t = robust.result.time
    for ax, name in ((axes[0, 0], "V_z"), (axes[0, 1], "V_x")):
        env = np.asarray(theorem1_envelope(robust.result[name][0], t, mu, eps))
        ax.semilogy(t, np.maximum(env, floor), color="k", lw=1.0,
                    label="Theorem 1 envelope, eq. (34)")
        ax.axhline(eps / mu, color="k", ls="--", lw=1.0, label="ε/μ (corrected bound on V)")
        ax.axhline(eps / (2 * mu), color="0.5", ls=":", lw=1.0,
                   label="ε/(2μ) (bound as printed: eᵀPe ≤ ε/μ)")
        ax.set_ylabel(f"{name} = ½ eᵀPe [-]")
        ax.set_ylim(bottom=1e-3 * eps / mu)
    axes[0, 0].set_title(f"z-channel Lyapunov function (μ = {mu:g} 1/s, ε = {eps:g})")
    axes[0, 1].set_title("x-channel Lyapunov function (true derivatives)")
    axes[1, 0].axhline(rho1, color="k", ls="--", lw=1.0, label=f"ρ1 = {rho1:g}")
    axes[1, 0].set_ylim(bottom=1e-3 * rho1)
    axes[1, 0].set_ylabel("x-channel lumped disturbance [m/s⁴]")
    axes[1, 0].set_title("Assumption 2, x-channel: ψ_x vs what the loop sees (φ_x)")
    r = robust.result
    axes[1, 1].plot(t, r["psi_z"], color="tab:blue", lw=1.2, label="ψ_z = d2(t)")
    axes[1, 1].axhline(rho2, color="k", ls="--", lw=1.0, label=f"±ρ2 = ±{rho2:g}")
    axes[1, 1].axhline(-rho2, color="k", ls="--", lw=1.0)
    axes[1, 1].set_ylabel("z-channel lumped disturbance [m/s²]")
    axes[1, 1].set_title("Assumption 2, z-channel")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        _legend(ax)
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    fig.tight_layout()
    return fig


BUILDERS = {"fig2_states": fig2_states, "fig3_errors": fig3_errors,
            "fig4_trajectory": fig4_trajectory, "fig5_thrusts": fig5_thrusts,
            "fig_lyapunov": fig_lyapunov}


def make_figures(cases: Sequence[Case]) -> dict[str, Any]:
    """Every figure of :data:`FIGURES` as a matplotlib Figure."""
    return {name: BUILDERS[name](cases) for name in FIGURES}


def save_figures(figures: dict[str, Any], out: str | pathlib.Path, dpi: int) -> list[str]:
    """Save each figure as PNG (``dpi``) and PDF into ``out`` (atomically); returns the names."""
    import io

    import matplotlib.pyplot as plt

    from .._io import atomic_write_bytes

    out = pathlib.Path(out)
    names = []
    for name, fig in figures.items():
        for ext in ("png", "pdf"):
            buf = io.BytesIO()
            fig.savefig(buf, format=ext, dpi=dpi)
            atomic_write_bytes(out / f"{name}.{ext}", buf.getvalue())
            names.append(f"{name}.{ext}")
        plt.close(fig)
    return names


def figure_arrays(cases: Sequence[Case]) -> dict[str, np.ndarray]:
    """The data behind the figures, per case (``<case>/<signal>``), for ``figure_data.npz``:
    the saved arrays of each case's result, leading axis the N sample times."""
    out: dict[str, np.ndarray] = {}
    for c in cases:
        r = c.result
        out[f"{c.name}/time"] = r.time
        out[f"{c.name}/states"] = r.states
        out[f"{c.name}/inputs"] = r.inputs
        out[f"{c.name}/inputs_raw"] = r.inputs_raw
        out[f"{c.name}/reference"] = r.reference
        for s in ("f1", "f2", "V_x", "V_z", "psi_x", "psi_z", "phi_x"):
            out[f"{c.name}/{s}"] = r[s]
    return out
