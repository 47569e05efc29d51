"""The paper's qualitative claims of Section 5, each measured on the simulated cases.

Section 5 says, besides its two numbers: Fig. 2, the compensator "achieves significantly
better tracking of the reference trajectories"; Fig. 4, it "significantly reduces the
deviations of the desired trajectory, particularly during transient phases"; Fig. 5, the
thrust difference "exhibits a brief transient fluctuation at the initial stage but quickly
stabilizes to zero"; the abstract, the inputs stay "physically realizable"; Theorem 1, the
errors converge into an ellipsoid about the origin. Each claim becomes a measurement and a
stated criterion (:data:`CRITERIA`), checked on the paper's two cases (without and with the
compensator); the result is plain JSON for ``summary.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._cases import Case

#: a "significant" reduction: at least this many percent
SIGNIFICANT_PERCENT = 10.0
#: Δf "stabilizes to zero" if its largest magnitude over the second half is at most this
#: share of its largest magnitude over the first quarter (the initial stage)
SETTLED_SHARE = 0.1
#: Theorem 1 holds on a channel if V stays below the envelope up to this relative tolerance
THEOREM1_TOL = 1e-3

CRITERIA: dict[str, str] = {
    "fig2_tracking": f"the compensator lowers the RMS tracking error of both x and z by at "
                     f"least {SIGNIFICANT_PERCENT:g} %",
    "fig4_transient": f"the compensator lowers the largest distance to the reference point by "
                      f"at least {SIGNIFICANT_PERCENT:g} % over the first quarter of the run "
                      "(the transient), and by more there than over the second half",
    "fig5_delta_f": f"with the compensator, max |Δf| over the second half of the run is at "
                    f"most {SETTLED_SHARE:g} times max |Δf| over its first quarter",
    "inputs_realizable": "with the compensator, |u1| and |u2| stay within the bounds of "
                         "Assumption 2 and both rotor thrusts stay positive",
    "theorem1_z": f"with the compensator, V_z stays below Theorem 1's envelope (eq. 34) "
                  f"within {THEOREM1_TOL:g} relative",
    "theorem1_x": f"with the compensator, V_x stays below Theorem 1's envelope (eq. 34) "
                  f"within {THEOREM1_TOL:g} relative",
}

#: the paper's words for each claim (where it makes it)
PAPER_WORDS: dict[str, str] = {
    "fig2_tracking": "Fig. 2: \"the proposed method achieves significantly better tracking "
                     "of the reference trajectories in the presence of disturbances\"",
    "fig4_transient": "Fig. 4: \"the robust compensator significantly reduces the deviations "
                      "of the desired trajectory, particularly during transient phases\"",
    "fig5_delta_f": "Fig. 5: \"Δf exhibits a brief transient fluctuation at the initial stage "
                    "but quickly stabilizes to zero\"",
    "inputs_realizable": "Abstract: the method maintains \"physically realizable control "
                         "inputs while handling bounded disturbances\"",
    "theorem1_z": "Theorem 1 (z-channel): the tracking errors converge into an ellipsoid "
                  "about the origin",
    "theorem1_x": "Theorem 1 (x-channel): the tracking errors converge into an ellipsoid "
                  "about the origin",
}


def _percent(without: float, with_: float) -> float | None:
    """100 (1 - with/without), None when ``without`` is not a positive finite number."""
    if not np.isfinite(without) or without <= 0 or not np.isfinite(with_):
        return None
    return 100.0 * (1.0 - with_ / without)


def _window_max(case: Case, signal: np.ndarray, lo: float, hi: float) -> float:
    """max |signal| over lo <= t / t_final <= hi (fractions of the run)."""
    t = case.result.time
    t_end = float(t[-1])
    sel = (t >= lo * t_end) & (t <= hi * t_end)
    return float(np.max(np.abs(signal[sel]))) if np.any(sel) else float("nan")


def delta_f_windows(case: Case) -> tuple[float, float]:
    """(max |Δf| over the first quarter, over the second half) of a case, in N."""
    d = case.result["f1"] - case.result["f2"]
    return _window_max(case, d, 0.0, 0.25), _window_max(case, d, 0.5, 1.0)


def delta_f_settles(case: Case) -> bool:
    """Whether Δf "stabilizes to zero" by the criterion of :data:`CRITERIA`."""
    first, tail = delta_f_windows(case)
    return bool(np.isfinite(tail) and tail <= SETTLED_SHARE * first)


def _claim(name: str, holds: bool, measured: str, values: dict[str, Any]) -> dict[str, Any]:
    return {"claim": name, "paper": PAPER_WORDS[name], "criterion": CRITERIA[name],
            "holds": bool(holds), "measured": measured, "values": values}


def check_claims(cases: Sequence[Case]) -> list[dict[str, Any]]:
    """Every claim of :data:`CRITERIA`, measured on the cases "nominal" (without the
    compensator) and "robust" (with it); an empty list without both."""
    by = {c.name: c for c in cases}
    if "nominal" not in by or "robust" not in by:
        return []
    nom, rob = by["nominal"], by["robust"]
    mn, mr = nom.result.metrics, rob.result.metrics
    out = []
    rms = {ch: (float(mn[f"rms_e{ch}"]), float(mr[f"rms_e{ch}"])) for ch in ("x", "z")}
    red = {ch: _percent(*rms[ch]) for ch in rms}
    holds = all(r is not None and r >= SIGNIFICANT_PERCENT for r in red.values())
    out.append(_claim("fig2_tracking", holds,
                      "; ".join(f"RMS e_{ch}: {1e3 * a:.3g} mm without, {1e3 * b:.3g} mm with "
                                f"({_pct(red[ch])} lower)" for ch, (a, b) in rms.items()),
                      {"rms_ex_m": list(rms["x"]), "rms_ez_m": list(rms["z"]),
                       "reduction_ex_percent": red["x"], "reduction_ez_percent": red["z"]}))

    def dist(c: Case) -> np.ndarray:
        return np.hypot(c.result["e_x"], c.result["e_z"])

    early = (_window_max(nom, dist(nom), 0.0, 0.25), _window_max(rob, dist(rob), 0.0, 0.25))
    late = (_window_max(nom, dist(nom), 0.5, 1.0), _window_max(rob, dist(rob), 0.5, 1.0))
    r_early, r_late = _percent(*early), _percent(*late)
    holds = (r_early is not None and r_early >= SIGNIFICANT_PERCENT
             and (r_late is None or r_early > r_late))
    out.append(_claim("fig4_transient", holds,
                      f"largest distance to the reference point over the first quarter: "
                      f"{1e3 * early[0]:.3g} mm without, {1e3 * early[1]:.3g} mm with "
                      f"({_pct(r_early)} lower); over the second half: {1e3 * late[0]:.3g} mm "
                      f"without, {1e3 * late[1]:.3g} mm with ({_pct(r_late)} lower)",
                      {"first_quarter_m": list(early), "second_half_m": list(late),
                       "reduction_first_quarter_percent": r_early,
                       "reduction_second_half_percent": r_late}))
    first, tail = delta_f_windows(rob)
    out.append(_claim("fig5_delta_f", delta_f_settles(rob),
                      f"max |Δf| with the compensator: {1e3 * first:.3g} mN over the first "
                      f"quarter, {1e3 * tail:.3g} mN over the second half "
                      f"({tail / first if first > 0 else float('nan'):.2g} of it; without the "
                      f"compensator {1e3 * delta_f_windows(nom)[1]:.3g} mN)",
                      {"first_quarter_N": first, "second_half_N": tail,
                       "second_half_without_N": delta_f_windows(nom)[1]}))
    u_max = tuple(float(u) for u in rob.cfg.u_max)
    pu1, pu2, fmin = float(mr["peak_u1"]), float(mr["peak_u2"]), float(mr["min_thrust"])
    holds = pu1 <= u_max[0] and pu2 <= u_max[1] and fmin > 0
    out.append(_claim("inputs_realizable", holds,
                      f"peak |u1| = {pu1:.3g} m/s² (bound {u_max[0]:g}), peak |u2| = "
                      f"{pu2:.3g} rad/s² (bound {u_max[1]:g}), smallest rotor thrust "
                      f"{fmin:.3g} N",
                      {"peak_u1": pu1, "peak_u2": pu2, "u_max": list(u_max),
                       "min_thrust_N": fmin}))
    for ch, rho_i, psi in (("z", 1, "psi_z_max"), ("x", 0, "phi_x_max")):
        ratio = float(mr[f"theorem1_ratio_{ch}"])
        rho = float(rob.cfg.rho[rho_i])
        lumped = float(mr[psi])
        word = "ψ_z = d2" if ch == "z" else "the lumped disturbance φ_x the loop sees"
        out.append(_claim(f"theorem1_{ch}", bool(ratio <= 1.0 + THEOREM1_TOL),
                          f"max V_{ch} / envelope = {ratio:.3g}; {word} peaks at {lumped:.3g} "
                          f"against ρ{rho_i + 1} = {rho:g} (Assumption 2 "
                          f"{'holds' if lumped <= rho else 'broken'})",
                          {"max_ratio": ratio, "lumped_peak": lumped, "rho": rho}))
    return out


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{v:.1f} %"
