"""paper_audit.md from the audit record of :func:`run_audit` (no number is typed here)."""

from __future__ import annotations

from typing import Any

from .. import __version__
from ._report import _table, fmt
from ._settings import INITIAL_STATE_DOCS


def _holds(ok: bool) -> str:
    return "holds" if ok else "does not hold"


def _range(lo: float, hi: float) -> str:
    return fmt(lo, 3) if fmt(lo, 3) == fmt(hi, 3) else f"{fmt(lo, 3)}–{fmt(hi, 3)}"


def _pct(v: float | None) -> str:
    return "diverged" if v is None else f"{v:.1f} %"


def _starts_table(starts: list[str], rows: list[tuple[str, list[Any]]],
                  f: Any = fmt) -> str:
    return _table(["quantity"] + starts, [[lab] + [f(v) for v in vals] for lab, vals in rows])


def _powers_of_ten(rat: dict[str, list[float]]) -> bool:
    return all(abs(v / 10.0 ** (len(vals) - k) - 1) < 1e-9
               for vals in rat.values() for k, v in enumerate(vals))


def _item1(it: dict[str, Any]) -> list[str]:
    p, st, pd = it["paper_printed"], it["stated_F"], it["printed_poles_design"]
    rat = it["ratio_stated_over_printed"]
    rows = [[f"A^x_{i}", fmt(p["A_x"][i], 6), fmt(pd["A_x"][i], 6), fmt(st["A_x"][i], 6),
             fmt(rat["A_x"][i], 6)] for i in range(4)]
    rows += [[f"A^z_{i}", fmt(p["A_z"][i], 6), fmt(pd["A_z"][i], 6), fmt(st["A_z"][i], 6),
              fmt(rat["A_z"][i], 6)] for i in range(2)]
    ev = it["eigenvalues_of_printed"]
    runs, starts = it["runs"], it["starts"]
    out = ["## 1. The printed gains are those of F/10", "",
           _table(["gain", "printed in the paper", "Lemma 2, eigenvalues {-1,-1.5,-2,-2.5}, "
                   "{-1,-1.5}", "Lemma 2, F as stated", "stated / printed"], rows), "",
           f"The roots of the printed characteristic polynomials are "
           f"{[round(v, 9) for v in ev['x']]} and {[round(v, 9) for v in ev['z']]}; Lemma 2 "
           f"with those eigenvalues reproduces the printed gains to "
           f"{fmt(it['max_abs_diff_printed'], 2)}. F as stated gives gains "
           + ("10^(n−k) times larger" if _powers_of_ten(rat) else "not simply scaled ones")
           + f". Z does not change the gains (r = 1): over Z = {it['Z_rows']} the "
           f"gains differ from the characteristic-polynomial coefficients by at most "
           f"{fmt(it['Z_relative_spread'], 2)} (relative).", "",
           "Both sets run (horizon and step below, paper disturbance):", ""]
    keys = [("max_abs_ex", "max \\|e_x\\| [m]"), ("max_abs_ez", "max \\|e_z\\| [m]"),
            ("peak_u2", "peak \\|u2\\| [rad/s²]"), ("failed", "failed (1 = yes)")]
    rows2 = [(f"{run}: {lab}", runs[run][k]) for run in runs for k, lab in keys]
    out += [_starts_table(starts, rows2), ""]
    return out


def _item2(it: dict[str, Any]) -> list[str]:
    rows = [[r["eq19"], "on" if r["robust"] else "off", fmt(r["dt"]), fmt(r["max_dev_x"], 3),
             fmt(r["max_dev_z"], 3), fmt(r["max_abs_ex"], 3), fmt(r["max_abs_theta"], 3)]
            for r in it["runs"].values()]
    runs = it["runs"]
    c1 = runs[f"corrected/robust/dt={it['dt']:g}"]["max_dev_x"]
    c2 = runs[f"corrected/robust/dt={it['dt'] / 2:g}"]["max_dev_x"]
    pn = runs[f"printed/nominal/dt={it['dt']:g}"]["max_dev_x"]
    pr = runs[f"printed/robust/dt={it['dt']:g}"]["max_dev_x"]
    pr2 = runs[f"printed/robust/dt={it['dt'] / 2:g}"]["max_dev_x"]
    return ["## 2. Eq. (19) as printed leaves an error in the linearisation", "",
            f"With d = 0, from the perturbed start {[round(v, 4) for v in it['x0']]}, over "
            f"{fmt(it['t_final'])} s: the largest distance between the simulated Δx(t) and "
            "the designed linear error dynamics Δx⁽⁴⁾ + K_x·Δx⁽⁰~³⁾ = 0 (exp(Φ(K_x) t) "
            "e_x(0), e_x(0) from eqs. 10-11), and the same for z.", "",
            _table(["eq. 19", "compensator", "dt [s]", "max \\|Δx − linear\\| [m]",
                    "max \\|Δz − linear\\| [m]", "max \\|e_x\\| [m]", "max \\|θ\\| [rad]"],
                   rows), "",
            f"Corrected, the only error left is RK4's: halving dt divides it by "
            f"{fmt(c1 / c2, 3)} (2⁴ = 16 expected). As printed, the law leaves "
            f"{fmt(pn * 1e3, 3)} mm (no compensator) and {fmt(pr * 1e3, 3)} mm (with it), "
            f"and halving dt changes the latter only by a factor {pr / pr2:.4f}: an error "
            "of the law, not of the integrator. The z-channel, which eq. (19) does not touch, "
            "follows its linear dynamics in both.", ""]


def _item34(it: dict[str, Any]) -> list[str]:
    return ["## 3. The denominator of (18) is −R1/cos²θ", "",
            f"Along the paper's scenario (robust, perturbed start, max \\|θ\\| = "
            f"{fmt(it['max_abs_theta'], 3)} rad) max \\|(−R1 tan²θ − u1 cos θ) − (−R1/cos²θ)\\|"
            f" / max \\|R1/cos²θ\\| = {fmt(it['denominator_rel_diff'], 3)} (rounding), and "
            f"\\|R1\\| stays in [{fmt(it['min_abs_R1'])}, {fmt(it['max_abs_R1'])}] m/s², far "
            "from the singularity R1 = 0 of Assumption 2.", "",
            "## 4. The d3 coefficient of (21) is R1/cos²θ", "",
            f"The printed coefficient (−R1 tan²θ + u1 cos θ) differs from R1/cos²θ by up to "
            f"{fmt(100 * it['coef_rel_diff_max'], 3)} % on the same trajectory. The peak of "
            f"Assumption 2's term d̈1 + c·d3 is {fmt(it['psi_x_peak_correct'])} m/s⁴ with the "
            f"correct c ({fmt(it['psi_x_peak_rollout'])} as the rollout's metric) and "
            f"{fmt(it['psi_x_peak_printed'])} with the printed one"
            + (": both inside ρ1 = 0.2, so the slip does not matter for the paper's "
               "disturbance." if max(it["psi_x_peak_correct"], it["psi_x_peak_printed"]) < 0.2
               else "."), ""]


def _item5(it: dict[str, Any]) -> list[str]:
    b = it["bound_V_corrected"]
    rows = []
    for case in ("nominal", "robust"):
        c = it["cases"][case]
        rows += [(f"{case}: max V_z, 2nd half / (ε/μ)", [v / b for v in c["V_z_tail_max"]]),
                 (f"{case}: max V_x, 2nd half / (ε/μ)", [v / b for v in c["V_x_tail_max"]]),
                 (f"{case}: max_t V_z / envelope (34)", c["theorem1_ratio_z"]),
                 (f"{case}: max_t V_x / envelope (34)", c["theorem1_ratio_x"])]
    h = it["hypothesis_max_ratio"]
    rz = it["cases"]["robust"]["V_z_tail_max"]
    rx = it["cases"]["robust"]["V_x_tail_max"]
    return ["## 5. Theorem 1: eᵀPe ≤ 2ε/μ, not ε/μ", "",
            f"With V = ½eᵀPe and V̇ ≤ −μV + ε the comparison lemma gives V → ε/μ = {fmt(b)}, "
            f"i.e. eᵀPe ≤ 2ε/μ; the printed ellipsoid eᵀPe ≤ ε/μ is V ≤ ε/(2μ) = "
            f"{fmt(it['bound_V_printed'])}. On trajectories (V_x from the true derivatives; "
            "ratios ≤ 1 mean the bound held; ≤ 0.5 would also satisfy the printed one):", "",
            _starts_table(it["starts"], rows), "",
            f"The hypothesis itself, measured along the paper's scenario (robust, perturbed "
            f"start, V̇ by central differences): max_t (V̇ + μV)/ε = {fmt(h['V_z'])} for z "
            f"({_holds(h['V_z'] <= 1)}) and {fmt(h['V_x'])} for x ({_holds(h['V_x'] <= 1)}). "
            f"With the compensator the z-channel's second half stays below "
            f"{fmt(max(rz) / b, 3)}·ε/μ and the x-channel's reaches "
            f"{_range(min(rx) / b, max(rx) / b)}·ε/μ. "
            + ("Both z-values lie inside both ellipsoids, so these runs cannot tell ε/μ from "
               "2ε/μ: the derivation above does. " if max(rz) / b <= 0.5 else "")
            + ("The x-channel lies outside both: Theorem 1's x-claim fails in the paper's own "
               "scenario (item 6 says why)." if min(rx) / b > 1 else ""), ""]


def _item6(it: dict[str, Any]) -> list[str]:
    rho1, rho2 = it["rho"]
    rows = []
    for case in ("nominal", "robust"):
        c = it["cases"][case]
        rows += [(f"{case}: peak \\|ψ_x\\| = \\|d̈1 + (R1/cos²θ) d3\\| [m/s⁴]", c["psi_x_max"]),
                 (f"{case}: peak \\|φ_x\\| (true lumped) [m/s⁴]", c["phi_x_max"]),
                 (f"{case}: peak \\|ψ_z\\| = \\|d2\\| [m/s²]", c["psi_z_max"])]
    r = it["cases"]["robust"]
    return ["## 6. Assumption 2 against what the controller really sees", "",
            _starts_table(it["starts"], rows), "",
            f"The term the paper bounds stays below ρ1 = {fmt(rho1)} (peak "
            f"{fmt(max(r['psi_x_max']))}), but the closed loop really obeys Δx⁽⁴⁾ + "
            "K_x·Δx⁽⁰~³⁾ = φ_x, and because the controller computes ẍ, x⁽³⁾ from the "
            f"nominal model, φ_x carries K_x times d1, ḋ1: it peaks at "
            f"{fmt(max(r['phi_x_max']))} with the compensator's large gains, "
            f"{fmt(max(r['phi_x_max']) / rho1, 3)}× ρ1. ψ_z = d2 reaches ρ2 = {fmt(rho2)} "
            "exactly (the paper's bound is tight there).", ""]


def _item7(it: dict[str, Any]) -> list[str]:
    rows = []
    for r in it["rows"]:
        red = r.get("reductions")
        cell = "" if red is None else "; ".join(
            f"{s}: {_pct(a)} / {_pct(b)}" for s, a, b in
            zip(it["starts"], red["max_abs_ex"], red["max_abs_ez"], strict=True))
        rows.append([r["gains"], r["p_method"], fmt(r["mu"]),
                     "[" + ", ".join(fmt(k, 4) for k in r["K_x"]) + "]",
                     "[" + ", ".join(fmt(k, 4) for k in r["K_z"]) + "]",
                     fmt(r["fastest_abs_eig"]), fmt(r["lambda_dt"], 3),
                     "yes" if r["rk4_stable_predicted"] else "**no**", cell])
    st = it["eigvec_printed_small_steps"]
    first, last = list(st.values())[0], list(st.values())[-1]
    lines = [f"dt = {fmt(v['dt'])} s over {fmt(v['t_final'])} s: |λ|dt = "
             f"{fmt(v['lambda_dt'], 3)}, "
             f"{'fails' if v['failed'] else 'runs'}" +
             ("" if v["failed"] else f" (max \\|e_x\\| {fmt(v['max_abs_ex'])} m)")
             for v in st.values()]
    return ["## 7. P and μ are not given, and they decide the result", "",
            "K = A + (ρ²/4ε)·P_Lᵀ with P by the Lyapunov equation (Q = I) or P = V⁻ᵀV⁻¹; "
            "fastest closed-loop eigenvalue |λ| of Φ(K), and whether RK4 at the audit step "
            f"is stable for it (|λ|dt < {fmt(it['rk4_real_limit'], 4)}); for the printed "
            "gains with Lyapunov P, the reductions of max \\|e_x\\| / max \\|e_z\\| per start:",
            "", _table(["gains", "P", "μ", "K_x", "K_z", "max \\|λ\\| [1/s]", "\\|λ\\|dt",
                        "RK4 stable", "reductions (x / z)"], rows), "",
            "V⁻ᵀV⁻¹ with the printed gains at two steps (on-reference start): "
            + "; ".join(lines) + "."
            + (" The divergence at the audit step is RK4's (stiffness), not the closed "
               "loop's." if first["failed"] and not last["failed"] else ""), ""]


def _item8(it: dict[str, Any]) -> list[str]:
    rows = []
    for case in ("nominal", "robust"):
        c = it["cases"][case]
        rows += [(f"{case}: peak \\|u1\\| [m/s²]", c["peak_u1"]),
                 (f"{case}: peak \\|u2\\| [rad/s²]", c["peak_u2"]),
                 (f"{case}: largest excess over {fmt(it['u_max'][1])}", c["max_bound_excess"]),
                 (f"{case}: fraction of time beyond", c["violation_fraction"]),
                 (f"{case}: smallest rotor thrust [N]", c["min_thrust"])]
    s = it["saturated_robust"]
    rob = it["cases"]["robust"]
    worst_ms = 1e3 * max(rob["violation_fraction"]) * it["t_final"]
    sat_ok = not any(s["failed"])
    rows += [("robust, saturated at 50: max \\|e_x\\| [m]", s["max_abs_ex"]),
             ("robust, saturated at 50: max \\|e_z\\| [m]", s["max_abs_ez"]),
             ("robust, saturated at 50: failed (1 = yes)", s["failed"])]
    return ["## 8. Input bounds", "",
            _starts_table(it["starts"], rows), "",
            f"The compensated law exceeds Assumption 2's bound of {fmt(it['u_max'][1])} "
            f"rad/s² from {sum(v > 0 for v in rob['max_bound_excess'])} of "
            f"{len(it['starts'])} starts, for at most {fmt(worst_ms, 3)} ms; with saturation "
            "(`saturate=True`, `--saturate`) the loop "
            + ("still converges from every start." if sat_ok else "fails from some starts."),
            ""]


def render_audit(audit: dict[str, Any], command: str = "fasjax reproduce --audit") -> str:
    """The Markdown of ``paper_audit.md``."""
    s = audit["settings"]
    it = audit["items"]
    out = ["# Paper audit: every item of the paper notes, measured", "",
           f"Generated by `{command}` (fasjax {__version__}); every number below is computed "
           "by that command and is also in `paper_audit.json` beside this file. Do not edit "
           "by hand: rerun the command.", "",
           f"Runs: the paper's Section 5 (printed gains, ε = 1e-5, ρ = (0.2, 0.02), "
           f"d = 0.02 sin(πt)), μ = 1, P by the Lyapunov equation with Q = I unless a row "
           f"says otherwise; RK4 with dt = {fmt(s['dt'])} s over {fmt(s['t_final'])} s, "
           "float64, continuous-time control. Starts: "
           + "; ".join(f"**{k}**: {v}" for k, v in INITIAL_STATE_DOCS.items()) + ".", ""]
    out += _item1(it["1_gains"]) + _item2(it["2_eq19"]) + _item34(it["3_4_denominators"])
    out += _item5(it["5_theorem1"]) + _item6(it["6_assumption2"]) + _item7(it["7_p_mu"])
    out += _item8(it["8_input_bounds"])
    return "\n".join(out)
