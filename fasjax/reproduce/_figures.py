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
from .._plotting import figure_legend, legend_beside, new_figure, short_label
from .._reference import reference_derivatives
from ._cases import Case
from ._claims import delta_f_settles, delta_f_windows
from ._settings import PAPER_REDUCTIONS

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


#: a deviation is drawn at the error scale in these units (factor from SI, unit)
_ERROR_SCALE: dict[str, tuple[float, str]] = {"m": (1e3, "mm"), "rad": (1e3, "mrad")}


def _is_case(cases: Sequence[Case]) -> Any:
    """A predicate: whether a legend label is one of the cases' (shortened) labels."""
    labels = {short_label(c.label) for c in cases} | {c.label for c in cases}
    return lambda lab: lab in labels


def _paper_pair(cases: Sequence[Case]) -> tuple[Case, Case] | None:
    """The paper's two cases (without, with the compensator) if both are present."""
    by = {c.name: c for c in cases}
    return (by["nominal"], by["robust"]) if "nominal" in by and "robust" in by else None


def _error_panel(ax: Any, t: np.ndarray, deviations: Sequence[tuple[Case, int, np.ndarray]],
                 si_unit: str, name: str) -> Any:
    """A panel beside ``ax`` (a child axes, right of it) with each case's deviation from
    the reference at the error scale (mm or mrad), the reference (0) dashed on top."""
    factor, unit = _ERROR_SCALE[si_unit]
    side = ax.inset_axes((1.22, 0.0, 0.62, 1.0))
    for c, i, dev in deviations:
        side.plot(t, factor * dev, label=c.label, **style(c, i))
    side.axhline(0.0, label=REFERENCE_LABEL, zorder=3, **REF_STYLE)
    side.set_ylabel(f"{name} − {name}* ({unit})")
    side.grid(True, alpha=0.3)
    return side


REFERENCE_LABEL = "reference x* = sin t, z* = cos t, θ*"


def fig2_states(cases: Sequence[Case]) -> Any:
    """Paper Fig. 2: x, z, theta against the reference, with and without the compensator;
    beside each state its deviation from the reference at the error scale (mm, mrad), where
    the cases differ by far more than a line's width. The reference is drawn last, on top."""
    fig, ax2 = new_figure(3, 1, figsize=(11.0, 8.2), sharex=True, layout=None)
    axes = ax2[:, 0]
    r0 = cases[0].result
    t = r0.time
    refs = (r0["x_ref"], r0["z_ref"], reference_attitude(cases[0]))
    for ax, ref in zip(axes, refs, strict=True):
        ax.plot(t, ref, label=REFERENCE_LABEL, zorder=3, **REF_STYLE)
    sides = []
    for ax, name, ref, unit in zip(axes, ("x", "z", "theta"), refs, ("m", "m", "rad"),
                                   strict=True):
        devs = []
        for i, c in enumerate(cases):
            ax.plot(c.result.time, c.result[name], label=c.label, **style(c, i))
            devs.append((c, i, c.result[name] - (ref if c.result.time.shape == t.shape
                                                  else np.interp(c.result.time, t, ref))))
        sides.append(_error_panel(ax, t, devs, unit, "θ" if name == "theta" else name))
    for side in sides[1:]:
        side.sharex(sides[0])
    for side in sides[:-1]:
        side.tick_params(labelbottom=False)
    sides[-1].set_xlabel("time (s)")
    sides[0].set_title("deviation from the reference (error scale)", fontsize="medium")
    for ax, lab in zip(axes, ("x (m)", "z (m)", "θ (rad)"), strict=True):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("states and the reference (dashed, drawn on top)", fontsize="medium")
    axes[-1].set_xlabel("time (s)")
    # the side panels are children of the left column (placed by hand: the left column
    # takes 48 % of the width, its side panels 30 %), the legend below both
    handles, labels = axes[0].get_legend_handles_labels()
    rows = -(-len(labels) // 2)
    bottom = (0.75 + 0.2 * rows) / fig.get_figheight()
    fig.subplots_adjust(left=0.08, right=0.56, bottom=bottom, top=0.9, hspace=0.12)
    fig.legend(handles, [short_label(lab) for lab in labels], loc="lower center",
               bbox_to_anchor=(0.5, 0.0), ncol=2, fontsize="small", frameon=False)
    fig.suptitle("Reference and actual states with and without the robust compensator "
                 "(paper Fig. 2)")
    return fig


def _reduction_note(cases: Sequence[Case], metric: str, label: str) -> str:
    """ "max |e_x|: 12.0 mm without, 6.62 mm with the compensator (44.7 % less; paper
    40.9 %)" for the paper's two cases, "" without them."""
    pair = _paper_pair(cases)
    if pair is None:
        return ""
    a, b = (float(c.result.metrics[metric]) for c in pair)
    red = 100.0 * (1.0 - b / a) if a > 0 else float("nan")
    return (f"{label}: {1e3 * a:.3g} mm without, {1e3 * b:.3g} mm with the compensator "
            f"({red:.1f} % less; paper {PAPER_REDUCTIONS[metric]} %)")


def fig3_errors(cases: Sequence[Case]) -> Any:
    """Paper Fig. 3: e_x = x - x*, e_z = z - z*, with and without the compensator; each
    panel's title gives the measured reduction of the maximum beside the paper's."""
    fig, ax2 = new_figure(2, 1, figsize=(9.0, 6.4), sharex=True)
    axes = ax2[:, 0]
    for i, c in enumerate(cases):
        for ax, name in zip(axes, ("e_x", "e_z"), strict=True):
            ax.plot(c.result.time, c.result[name], label=c.label, **style(c, i))
    for ax, lab, metric, short in zip(axes, ("e_x = x − x* (m)", "e_z = z − z* (m)"),
                                      ("max_abs_ex", "max_abs_ez"),
                                      ("max |e_x|", "max |e_z|"), strict=True):
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.set_title(_reduction_note(cases, metric, short), fontsize="small")
    axes[-1].set_xlabel("time (s)")
    figure_legend(fig, [axes[0]], ncol=2)
    fig.suptitle("Tracking errors with and without the robust compensator (paper Fig. 3)")
    return fig


def _magnification(largest: float, room: float = 0.25) -> float:
    """A round factor (1, 2 or 5 times a power of ten, at least 1) that draws a deviation
    of ``largest`` m as at most ``room`` m."""
    if not np.isfinite(largest) or largest <= 0 or largest >= room:
        return 1.0
    k = room / largest
    p = 10.0 ** np.floor(np.log10(k))
    return float(max(1.0, max(m * p for m in (1.0, 2.0, 5.0) if m * p <= k)))


def fig4_trajectory(cases: Sequence[Case]) -> Any:
    """Paper Fig. 4: the x-z path against the reference circle (left); the same paths with
    their deviation from the reference point magnified by a stated round factor, where the
    cases part (right); and the distance to the reference point |(e_x, e_z)| against time
    (below)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 9.6), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 2, height_ratios=(1.25, 1.0))
    ax = fig.add_subplot(gs[0, 0])
    ax_mag = fig.add_subplot(gs[0, 1])
    ax2 = fig.add_subplot(gs[1, :])
    r0 = cases[0].result
    largest = max(float(np.nanmax(np.hypot(c.result["e_x"], c.result["e_z"])))
                  for c in cases)
    k = _magnification(largest)
    loop = r0.time <= r0.time[0] + 2 * np.pi  # one period of the reference circle
    for a in (ax, ax_mag):
        a.plot(r0["x_ref"][loop], r0["z_ref"][loop], label="reference (x*, z*)", zorder=3,
               **REF_STYLE)
    starts = set()
    for i, c in enumerate(cases):
        st = style(c, i)
        r = c.result
        ax.plot(r["x"], r["z"], label=c.label, **st)
        ax_mag.plot(r["x_ref"] + k * r["e_x"], r["z_ref"] + k * r["e_z"], label=c.label, **st)
        starts.add((round(float(r["x"][0]), 9), round(float(r["z"][0]), 9)))
    for n, (x0, z0) in enumerate(sorted(starts)):
        for a in (ax, ax_mag):
            a.plot([x0], [z0], "o", mfc="w", mec="k", ms=7, zorder=4,
                   label="start" if n == 0 else None)
    ax.set_title("path in the x–z plane (as in the paper)", fontsize="medium")
    ax_mag.set_title(f"deviation from the reference point magnified ×{k:g}",
                     fontsize="medium")
    for a in (ax, ax_mag):
        a.set_xlabel("x (m)")
        a.set_ylabel("z (m)")
        a.set_aspect("equal", adjustable="datalim")
        a.grid(True, alpha=0.3)
    ax_mag.set_ylabel(f"z* + {k:g} (z − z*) (m)")
    ax_mag.set_xlabel(f"x* + {k:g} (x − x*) (m)")
    for i, c in enumerate(cases):
        dist = np.hypot(c.result["e_x"], c.result["e_z"])
        ax2.semilogy(c.result.time, np.maximum(dist, 1e-12), label=c.label, **style(c, i))
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("√(e_x² + e_z²) (m)")
    ax2.set_title("distance to the reference point", fontsize="medium")
    ax2.set_ylim(bottom=max(1e-12, 1e-3 * largest))
    ax2.grid(True, which="both", alpha=0.3)
    figure_legend(fig, [ax], ncol=3)
    fig.suptitle("Trajectory with and without the robust compensator (paper Fig. 4)")
    return fig


def fig5_thrusts(cases: Sequence[Case]) -> Any:
    """Paper Fig. 5: rotor thrusts f1, f2 (on one scale: they differ by milli-newtons) and
    their difference Δf = f1 − f2 in mN, the informative part, with its size over the
    second half of the run against the paper's claim that it settles to zero."""
    from matplotlib.ticker import FuncFormatter

    fig, ax2 = new_figure(3, 1, figsize=(9.0, 8.6), sharex=True,
                          gridspec_kw=dict(height_ratios=(1.0, 1.0, 1.6)))
    axes = ax2[:, 0]
    axes[1].sharey(axes[0])
    for i, c in enumerate(cases):
        st = style(c, i)
        axes[0].plot(c.result.time, c.result["f1"], label=c.label, **st)
        axes[1].plot(c.result.time, c.result["f2"], label=c.label, **st)
        axes[2].plot(c.result.time, c.result["f1"] - c.result["f2"], label=c.label, **st)
    largest = max(float(np.max(np.abs(c.result["f1"] - c.result["f2"]))) for c in cases)
    axes[0].set_title(f"f1 and f2 look alike: they differ by at most {1e3 * largest:.3g} mN "
                      "(their difference Δf below)", fontsize="small")
    t_end = float(cases[0].result.time[-1])
    robust = next((c for c in cases if c.name == "robust"), cases[0])
    first, tail = delta_f_windows(robust)
    axes[2].axvspan(0.5 * t_end, t_end, color="0.92", zorder=0,
                    label=f"second half: |Δf| ≤ {1e3 * tail:.3g} mN with the compensator")
    axes[2].axhline(0.0, color="k", lw=0.6)
    axes[2].set_title("paper: Δf “quickly stabilizes to zero”; measured with the compensator:\n"
                      f"max |Δf| {1e3 * first:.3g} mN over the first quarter, "
                      f"{1e3 * tail:.3g} mN over the second half "
                      f"({'holds' if delta_f_settles(robust) else 'does not hold'})",
                      fontsize="small")
    axes[2].yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{1e3 * v:g}"))
    for ax, lab in zip(axes, ("f1 (N)", "f2 (N)", "Δf = f1 − f2 (mN)"), strict=True):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    figure_legend(fig, [axes[2]], ncol=2)
    fig.suptitle("Rotor thrusts and their difference (paper Fig. 5)")
    return fig


def fig_lyapunov(cases: Sequence[Case]) -> Any:
    """V_z(t), V_x(t) against Theorem 1's envelope (eq. 34) and bound, and the lumped
    disturbances psi_x, phi_x, psi_z = d2 against rho1, rho2. Colour: the case (legend
    below); each panel's bounds and line styles in a legend beside it."""
    fig, axes = new_figure(2, 2, figsize=(14.0, 8.6), sharex=True)
    robust = next((c for c in cases if c.name == "robust"), cases[0])
    mu = robust.cfg.mu
    eps_of = {"V_z": robust.cfg.epsilon_z, "V_x": robust.cfg.epsilon_x}  # per channel
    rho1, rho2 = robust.cfg.rho
    floor = 1e-14
    for i, c in enumerate(cases):
        st = style(c, i)
        t = c.result.time
        for ax, name in ((axes[0, 0], "V_z"), (axes[0, 1], "V_x")):
            ax.semilogy(t, np.maximum(c.result[name], floor), label=c.label, **st)
        axes[1, 0].semilogy(t, np.maximum(np.abs(c.result["phi_x"]), floor), label=c.label,
                            **st)
        axes[1, 0].semilogy(t, np.maximum(np.abs(c.result["psi_x"]), floor), alpha=0.6,
                            **dict(st, ls=":"))
    t = robust.result.time
    for ax, name in ((axes[0, 0], "V_z"), (axes[0, 1], "V_x")):
        eps = eps_of[name]
        env = np.asarray(theorem1_envelope(robust.result[name][0], t, mu, eps))
        ax.semilogy(t, np.maximum(env, floor), color="k", lw=1.0,
                    label="Theorem 1 envelope, eq. (34)")
        ax.axhline(eps / mu, color="k", ls="--", lw=1.0, label="ε/μ (corrected bound on V)")
        ax.axhline(eps / (2 * mu), color="0.5", ls=":", lw=1.0,
                   label="ε/(2μ) (bound as printed)")
        ax.set_ylabel(f"{name} = ½ eᵀPe (1)")
        ax.set_ylim(bottom=1e-3 * eps / mu)
    axes[0, 0].set_title(f"z-channel Lyapunov function (μ = {mu:g} 1/s, ε = "
                         f"{eps_of['V_z']:g})", fontsize="medium")
    axes[0, 1].set_title(f"x-channel Lyapunov function (true derivatives, ε = "
                         f"{eps_of['V_x']:g})", fontsize="medium")
    axes[1, 0].plot([], [], color="k", ls="-", label="|φ_x|: true lumped (what the loop sees)")
    axes[1, 0].plot([], [], color="k", ls=":", label="|ψ_x|: Assumption 2's term")
    axes[1, 0].axhline(rho1, color="k", ls="--", lw=1.0, label=f"ρ1 = {rho1:g}")
    axes[1, 0].set_ylim(bottom=1e-3 * rho1)
    axes[1, 0].set_ylabel("x-channel lumped disturbance (m/s⁴)")
    axes[1, 0].set_title("Assumption 2, x-channel: ψ_x against what the loop sees (φ_x)",
                         fontsize="medium")
    r = robust.result
    axes[1, 1].plot(t, r["psi_z"], color="tab:blue", lw=1.2, label="ψ_z = d2(t)")
    axes[1, 1].axhline(rho2, color="k", ls="--", lw=1.0, label=f"±ρ2 = ±{rho2:g}")
    axes[1, 1].axhline(-rho2, color="k", ls="--", lw=1.0)
    axes[1, 1].set_ylabel("z-channel lumped disturbance (m/s²)")
    axes[1, 1].set_title("Assumption 2, z-channel", fontsize="medium")
    is_case = _is_case(cases)
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
        legend_beside(ax, only=lambda lab: not is_case(lab), fontsize="x-small")
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    figure_legend(fig, [axes[0, 0]], ncol=3, only=is_case)
    fig.suptitle("Theorem 1 and Assumption 2 along the simulated trajectories")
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

    from .._io import atomic_write_bytes
    from .._plotting import png_bytes

    out = pathlib.Path(out)
    names = []
    for name, fig in figures.items():
        atomic_write_bytes(out / f"{name}.png", png_bytes(fig, dpi))
        buf = io.BytesIO()
        fig.savefig(buf, format="pdf", metadata={"Creator": None, "Producer": None,
                                                 "CreationDate": None})
        atomic_write_bytes(out / f"{name}.pdf", buf.getvalue())
        names += [f"{name}.png", f"{name}.pdf"]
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
