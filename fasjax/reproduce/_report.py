"""summary.json and report.md: the results as machine-readable data and as readable tables.

Data flow: cases + sensitivity record (lower layers) -> :func:`build_summary` (a plain dict
following ``SUMMARY_SCHEMA``) -> :func:`render_report` (Markdown from the summary only).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import __version__
from .._config import Config
from .._gains import design
from .._jsonable import jsonable as _plain
from ._cases import Case, reduction_percent
from ._claims import check_claims
from ._figures import FIGURES
from ._schema import SUMMARY_FORMAT
from ._settings import (
    INITIAL_STATE_DOCS,
    JUSTIFICATIONS,
    PAPER_REDUCTIONS,
    ReproduceSettings,
    base_config,
    chosen_x0,
)


def jsonable(obj: Any) -> Any:
    """Plain JSON types; non-finite floats become None, pytrees their parameters."""
    return _plain(obj)


def config_record(cfg: Config) -> dict[str, Any]:
    """Every field of a :class:`fasjax.Config` as plain JSON (the reference, disturbance and
    plant as their class and parameters), plus its gains variant."""
    out = {f.name: jsonable(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    out["gains_variant"] = cfg.gains_variant
    return out


def _reductions(case: dict[str, Any], nominal: dict[str, Any]) -> dict[str, Any]:
    out = {}
    diverged = case["failed"] or nominal["failed"]
    for k, paper in PAPER_REDUCTIONS.items():
        r = float("nan") if diverged else reduction_percent(case[k], nominal[k])
        out[k] = {"measured_percent": r, "paper_percent": paper, "difference_pp": r - paper}
    return out


def settings_record(settings: ReproduceSettings) -> dict[str, Any]:
    """Every setting used by the main runs, with the reasons for the unstated ones."""
    cfg = base_config(settings)
    name = settings.initial_state
    return dict(
        initial_state=dict(name=name, value=chosen_x0(settings).tolist(),
                           description=INITIAL_STATE_DOCS.get(name, "given with --x0")),
        t_final=settings.t_final, dt=settings.dt, save_every=settings.save_every,
        integrator="rk4 (classical, fixed step)",
        control="continuous time (the law is evaluated in every RK4 stage)",
        mu=cfg.mu, p_method=cfg.p_method, lyapunov_q=cfg.lyapunov_q,
        Q=f"{cfg.lyapunov_q:g} I" if cfg.p_method == "lyapunov" else "unused (P = V^-T V^-1)",
        gains_variant=cfg.gains_variant, eq19=cfg.eq19, epsilon=cfg.epsilon,
        rho=list(cfg.rho), x_poles=jsonable(cfg.x_poles), z_poles=jsonable(cfg.z_poles),
        u_max=list(cfg.u_max), saturate=cfg.saturate, precision=settings.precision,
        disturbance=jsonable(cfg.disturbance), reference=jsonable(cfg.reference),
        mass=cfg.mass, inertia=cfg.inertia, gravity=cfg.gravity,
        gains_file=settings.gains_file, compare=settings.compare,
        sensitivity=settings.sensitivity, full=settings.full,
        justifications=dict(JUSTIFICATIONS), config=config_record(cfg))


def build_summary(settings: ReproduceSettings, cases: Sequence[Case],
                  sensitivity: dict[str, Any] | None, files: list[str],
                  timing: dict[str, float], command: str) -> dict[str, Any]:
    """The content of summary.json (validated by the tests against ``SUMMARY_SCHEMA``)."""
    cfg = base_config(settings)
    g = design(cfg)
    metrics = {c.name: dict(c.metrics(), label=c.label, controller=c.controller) for c in cases}
    nominal = metrics["nominal"]
    others = {n: _reductions(m, nominal) for n, m in metrics.items()
              if n not in ("nominal", "robust")}
    baselines = [c.name for c in cases if c.controller is not None]
    if not settings.compare:
        note = "not requested (pass --compare to add the registered baseline controllers)"
    elif baselines:
        note = f"baselines compared: {', '.join(baselines)}"
    else:
        note = ("no baseline controllers are registered in fasjax.controllers besides "
                "fas/fas_nominal, so there is nothing to compare")
    return jsonable(dict(
        format=SUMMARY_FORMAT, fasjax_version=__version__, command=command,
        paper=dict(reductions_percent=dict(PAPER_REDUCTIONS), u_max=list(cfg.u_max),
                   rho=list(cfg.rho), epsilon=cfg.epsilon),
        settings=settings_record(settings),
        gains=dict(A_x=g.x.A, A_z=g.z.A, K_x=g.x.K, K_z=g.z.K, P_x=g.x.P, P_z=g.z.P,
                   bound_V=float(g.bound)),
        cases=metrics, reductions=_reductions(metrics["robust"], nominal),
        other_reductions=others, sensitivity=sensitivity,
        findings=dict(reproduced=_reproduced(metrics["robust"], nominal, settings),
                      tolerance_pp=settings.tolerance_pp,
                      sensitivity_reproduces=None if sensitivity is None else
                      bool(sensitivity["reproduces_paper"]),
                      claims=check_claims(cases)),
        compare=dict(requested=settings.compare, baselines=baselines, note=note),
        files=files, timing_s=timing))


def _reproduced(robust: dict[str, Any], nominal: dict[str, Any],
                settings: ReproduceSettings) -> bool:
    """Whether this run's reductions both lie within the tolerance of the paper's."""
    red = _reductions(robust, nominal)
    return all(v["difference_pp"] is not None and math.isfinite(v["difference_pp"])
               and abs(v["difference_pp"]) <= settings.tolerance_pp for v in red.values())


# --------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------

def fmt(v: Any, digits: int = 4) -> str:
    """A number for a table: 4 significant digits, '—' for null."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:.{digits}g}"
    return str(v)


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{v:.1f} %"


def _cell_text(text: str) -> str:
    """A table cell: every '|' not yet escaped is escaped."""
    return re.sub(r"(?<!\\)\|", r"\\|", str(text))


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(_cell_text(h) for h in header) + " |",
             "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell_text(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


_CASE_ROWS = (("max_abs_ex", "max \\|e_x\\| [m]"), ("max_abs_ez", "max \\|e_z\\| [m]"),
              ("rms_ex", "RMS e_x [m]"), ("rms_ez", "RMS e_z [m]"),
              ("max_abs_ex_tail", "max \\|e_x\\|, 2nd half [m]"),
              ("max_abs_ez_tail", "max \\|e_z\\|, 2nd half [m]"),
              ("peak_u1", "peak \\|u1\\| [m/s²]"), ("peak_u2", "peak \\|u2\\| [rad/s²]"),
              ("min_thrust", "smallest rotor thrust [N]"),
              ("bound_violation", "\\|u\\| > 50 at some time"),
              ("max_bound_excess", "largest excess over 50"),
              ("failed", "diverged / failed"),
              ("theorem1_ratio_z", "max V_z / envelope (≤ 1: Thm 1 holds)"),
              ("theorem1_ratio_x", "max V_x / envelope (≤ 1: Thm 1 holds)"),
              ("psi_x_max", "peak \\|ψ_x\\| (Assumption 2) [m/s⁴]"),
              ("phi_x_max", "peak \\|φ_x\\| (true lumped) [m/s⁴]"))


_ERR_LABEL = {"max_abs_ex": "max \\|e_x\\|", "max_abs_ez": "max \\|e_z\\|"}


def _cell(row: dict[str, Any]) -> str:
    if row["diverged"]:
        return "diverged †"
    txt = f"{row['reduction_ex_percent']:.1f} / {row['reduction_ez_percent']:.1f}"
    if row["bounds_broken"]:
        txt += " ‡"
    return f"**{txt}**" if row["reproduces"] else txt


def sensitivity_markdown(sens: dict[str, Any]) -> str:
    """The table: one line per (gains, P, mu, eq. 19), one column per named start."""
    named = [s for s in sens["settings"]["initial_states"] if not s.startswith("random_")]
    named = [s for s in INITIAL_STATE_DOCS if s in named]
    has_random = any(s.startswith("random_") for s in sens["settings"]["initial_states"])
    groups: dict[tuple, dict[str, Any]] = {}
    for r in sens["rows"]:
        key = (r["gains"], r["p_method"], r["mu"], r["eq19"])
        groups.setdefault(key, {})[r["initial_state"]] = r
    header = ["gains", "P", "μ [1/s]", "eq. 19"] + named
    if has_random:
        header.append("16 random starts: median (min, max)")
    lines = []
    for (gains, pm, mu, eq19), by_start in groups.items():
        cells = [gains, "Lyapunov, Q = qI" if pm == "lyapunov" else "V⁻ᵀV⁻¹", fmt(mu), eq19]
        cells += [_cell(by_start[s]) if s in by_start else "" for s in named]
        if has_random:
            rs = [r for s, r in by_start.items() if s.startswith("random_")]
            ok = [r for r in rs if not r["diverged"]]
            if ok:
                ex = np.array([r["reduction_ex_percent"] for r in ok])
                ez = np.array([r["reduction_ez_percent"] for r in ok])
                cells.append(f"{np.median(ex):.1f} ({ex.min():.1f}, {ex.max():.1f}) / "
                             f"{np.median(ez):.1f} ({ez.min():.1f}, {ez.max():.1f})"
                             + (f", {len(rs) - len(ok)} diverged" if len(ok) < len(rs) else ""))
            else:
                cells.append("all diverged †")
        lines.append(cells)
    return _table(header, lines)


def ranges_markdown(sens: dict[str, Any]) -> str:
    """Per start: the range of both reductions over the combinations that did not diverge."""
    by: dict[str, list[dict[str, Any]]] = {}
    for r in sens["rows"]:
        start = "random (all)" if r["initial_state"].startswith("random_") else \
            r["initial_state"]
        by.setdefault(start, []).append(r)
    rows = []
    for start, rs in by.items():
        ok = [r for r in rs if not r["diverged"]]
        if not ok:
            rows.append([start, "all diverged", "", f"{len(rs)} / {len(rs)}"])
            continue
        ex = [r["reduction_ex_percent"] for r in ok]
        ez = [r["reduction_ez_percent"] for r in ok]
        rows.append([start, f"{min(ex):.1f} … {max(ex):.1f}", f"{min(ez):.1f} … {max(ez):.1f}",
                     f"{len(rs) - len(ok)} / {len(rs)}"])
    return _table(["start", "reduction of max \\|e_x\\| [%]", "reduction of max \\|e_z\\| [%]",
                   "diverged"], rows)


def verdict(sens: dict[str, Any]) -> str:
    """A plain sentence: does any combination reproduce 40.9 % / 53.0 %, and which."""
    tol = sens["settings"]["tolerance_pp"]
    p = PAPER_REDUCTIONS
    def name(r: dict[str, Any]) -> str:
        return (f"gains {r['gains']}, P {r['p_method']}, μ = {fmt(r['mu'])}, eq. 19 "
                f"{r['eq19']}, start {r['initial_state']}: {r['reduction_ex_percent']:.1f} % / "
                f"{r['reduction_ez_percent']:.1f} %"
                + (" (breaks the input bounds)" if r["bounds_broken"] else ""))
    if sens["matches"]:
        lst = "; ".join(name(r) for r in sens["matches"])
        return (f"**Yes**: {len(sens['matches'])} combination(s) reproduce "
                f"{p['max_abs_ex']} % / {p['max_abs_ez']} % within ±{tol:g} percentage points: "
                f"{lst}.")
    out = (f"**No**: none of the {sens['n_rows']} combinations reproduces "
           f"{p['max_abs_ex']} % / {p['max_abs_ez']} % (within ±{tol:g} percentage points on "
           "both).")
    if sens["closest"] is not None:
        c = sens["closest"]
        out += f" The closest is {name(c)} ({c['distance_pp']:.1f} pp away)."
    return out


def _vector(values: Sequence[Any], digits: int) -> str:
    """A vector of numbers as "[7.5, 19.25, 17.75, 7]"."""
    return "[" + ", ".join(fmt(v, digits) for v in values) + "]"


def findings_markdown(summary: dict[str, Any]) -> list[str]:
    """The report's opening: what was reproduced and what not, with the measured numbers
    beside the paper's, why, and each qualitative claim of Section 5 checked."""
    red = summary["reductions"]
    f = summary["findings"]
    sens = summary["sensitivity"]
    tol = f["tolerance_pp"]
    nums = "; ".join(
        f"{_ERR_LABEL[k].replace(chr(92), '')} {_pct(v['measured_percent'])} lower with the "
        f"compensator (paper {v['paper_percent']} %, "
        f"{'—' if v['difference_pp'] is None else format(v['difference_pp'], '+.1f')} pp)"
        for k, v in red.items())
    out = ["## Findings", "",
           f"- **The paper's reductions of the maximum errors (Fig. 3) are "
           f"{'reproduced' if f['reproduced'] else 'not reproduced'}** at this run's "
           f"settings (within ±{fmt(tol)} percentage points counts): {nums}."]
    if sens is None:
        out.append("- No sensitivity study was run (--no-sensitivity): whether another of the "
                   "paper's unstated choices reproduces its numbers is not measured here.")
    else:
        out.append("- **Over the unstated choices**: " + verdict(sens).replace("**", "")
                   + f" ({sens['n_diverged']} of {sens['n_rows']} combinations diverge.)")
        ok = [r for r in sens["rows"] if not r["diverged"]]
        if ok:
            ex = [r["reduction_ex_percent"] for r in ok]
            ez = [r["reduction_ez_percent"] for r in ok]
            out.append(f"- **Why**: the paper states neither the initial state, nor μ, nor P, "
                       "and the compensator's gain (ρ²/4ε)·P_L scales with P: over the "
                       f"combinations that did not diverge the reduction of max |e_x| runs "
                       f"from {min(ex):.1f} % to {max(ex):.1f} % and that of max |e_z| from "
                       f"{min(ez):.1f} % to {max(ez):.1f} % (paper: 40.9 %, 53.0 %); from rest "
                       "at the origin, the 1 m initial z-error is every case's max |e_z|.")
    claims = f["claims"]
    if claims:
        out.append("- **The qualitative claims of Section 5**, measured on this run (the "
                   "criterion of each in brackets):")
        for c in claims:
            out.append(f"    - {c['paper']}: **{'holds' if c['holds'] else 'does not hold'}**"
                       f": {c['measured']} [{c['criterion']}].")
    return out + [""]


def render_report(summary: dict[str, Any]) -> str:
    """report.md, from the summary alone."""
    s = summary["settings"]
    cases = summary["cases"]
    red = summary["reductions"]
    out = ["# Reproduction of Section 5 of the FAS quadrotor paper", "",
           f"Produced by `{summary['command']}` (fasjax {summary['fasjax_version']}). "
           "Every number below comes from this run; the same data are in `summary.json` "
           "(schema: `docs/reproduce_schema.json`) and the figure data in `figure_data.npz`.",
           "", *findings_markdown(summary), "## What this run did", ""]
    sens = summary["sensitivity"]
    srun = ("no sensitivity study (--no-sensitivity)" if sens is None else
            f"the sensitivity table ({sens['n_rows']} combinations, horizon "
            f"{fmt(sens['settings']['t_final'])} s"
            f"{', --full' if sens['settings']['full'] else ''})")
    default_note = ("" if sens is None or sens["settings"]["full"] else
                    " (`--full` adds 11 μ values, eq. 19 as printed and 16 random starts)")
    out += [f"The paper's scenario (m = {fmt(s['mass'])} kg, J = {fmt(s['inertia'])} kg·m², "
            f"g = {fmt(s['gravity'])} m/s², d1 = d2 = d3 = 0.02 sin(πt), x* = sin t, "
            f"z* = cos t, ε = {fmt(s['epsilon'])}, ρ = {s['rho']}) over {fmt(s['t_final'])} s "
            f"with and without the robust compensator, then {srun}{default_note}.", "",
            "## Settings (the paper states none of the starred ones)", "",
            _table(["setting", "value", "why"], [
                ["initial state *", f"{s['initial_state']['name']}: "
                 f"{[round(v, 6) + 0.0 for v in s['initial_state']['value']]}",
                 s["initial_state"]["description"]],
                ["horizon *", f"{fmt(s['t_final'])} s", s["justifications"]["t_final"]],
                ["step *", f"{fmt(s['dt'])} s", s["justifications"]["dt"]],
                ["integrator *", s["integrator"] + "; " + s["control"],
                 s["justifications"]["integrator"]],
                ["μ *", f"{fmt(s['mu'])} 1/s", s["justifications"]["mu"]],
                ["P *", f"{s['p_method']}, Q = {s['Q']}", s["justifications"]["p_method"]],
                ["gains", s["gains_variant"], s["justifications"]["gains"]],
                ["eq. (19)", s["eq19"], s["justifications"]["eq19"]],
                ["precision *", s["precision"], s["justifications"]["precision"]],
                ["input saturation", "on" if s["saturate"] else "off (bounds only measured)",
                 "Assumption 2 bounds |u1|, |u2| ≤ 50"],
                ["initial-state choice", "", s["justifications"]["initial_state"]]]), ""]
    g = summary["gains"]
    out += ["## Gains", "",
            f"A^x = {_vector(g['A_x'], 6)}, A^z = {_vector(g['A_z'], 6)}; "
            f"with the compensator K^x = {_vector(g['K_x'], 5)}, "
            f"K^z = {_vector(g['K_z'], 5)}; Theorem 1 bound on V: ε/μ = "
            f"{fmt(g['bound_V'])}.", "", "## Results", ""]
    names = list(cases)
    out += [_table(["metric"] + [cases[n]["label"] for n in names],
                   [[lab] + [fmt(cases[n][k]) for n in names] for k, lab in _CASE_ROWS]), ""]
    out += ["Reduction of the maximum errors by the compensator (100·(1 − with/without)):", "",
            _table(["", "measured", "paper", "difference"],
                   [[_ERR_LABEL[k], _pct(v["measured_percent"]),
                     f"{v['paper_percent']} %", fmt(v["difference_pp"], 3) + " pp"]
                    for k, v in red.items()]), ""]
    for n, r in summary["other_reductions"].items():
        out += [f"Case `{n}` against the nominal case: max |e_x| "
                f"{_pct(r['max_abs_ex']['measured_percent'])}, max |e_z| "
                f"{_pct(r['max_abs_ez']['measured_percent'])}.", ""]
    out += ["## Figures", ""]
    captions = {
        "fig2_states": "x, z, θ against the reference (paper Fig. 2)",
        "fig3_errors": "tracking errors e_x, e_z (paper Fig. 3)",
        "fig4_trajectory": "path in the x–z plane (paper Fig. 4)",
        "fig5_thrusts": "rotor thrusts f1, f2 and Δf = f1 − f2 (paper Fig. 5)",
        "fig_lyapunov": "V_z, V_x against Theorem 1's envelope and bound; lumped disturbances "
                        "against ρ1, ρ2",
    }
    for f in FIGURES:
        out += [f"![{captions[f]}]({f}.png)", "", f"*{captions[f]}* ([PDF]({f}.pdf))", ""]
    out += ["## Sensitivity to the unstated choices", ""]
    if sens is None:
        out += ["Not run (--no-sensitivity).", ""]
    else:
        st = sens["settings"]
        out += [f"Each cell: reduction of max |e_x| / max |e_z| in percent (horizon "
                f"{fmt(st['t_final'])} s, dt {fmt(st['dt'])} s, RK4, {st['precision']}). μ runs "
                f"over the fractions {st['mu_fractions']} of the largest value Condition 1 "
                "allows (2 min|Re λ|); the nominal runs do not depend on P or μ. "
                "† = a run diverged or failed (|θ| ≥ 1.5 rad, singular law or blow-up), "
                "‡ = |u1| or |u2| exceeded 50 in either run, **bold** = within "
                f"±{fmt(st['tolerance_pp'])} pp of both of the paper's numbers. "
                "V⁻ᵀV⁻¹ does not depend on μ, so its rows repeat.", "",
                "Starts: " + "; ".join(f"**{k}**: {v}" for k, v in INITIAL_STATE_DOCS.items())
                + (f"; **random**: {st['random_starts']}" if st.get("random_starts") else "")
                + ".", "", sensitivity_markdown(sens), "",
                f"{sens['n_diverged']} of {sens['n_rows']} combinations diverge; "
                f"{sens['n_bounds_broken']} break the input bounds (diverged ones included).", "",
                "Range of the reductions over the combinations that did not diverge:", "",
                ranges_markdown(sens), "",
                "**Does any combination reproduce the paper?** " + verdict(sens), ""]
    out += ["## Baselines (--compare)", "", summary["compare"]["note"] + ".", "",
            "## Paper audit", "",
            "Every item of the notes on the paper's mathematics, measured: `fasjax reproduce "
            "--audit --out DIR` writes `paper_audit.md`; the fasjax repository's "
            "`docs/paper_audit.md` is that output.", "",
            "## Timing", "",
            ", ".join(f"{k}: {v:.1f} s" for k, v in summary["timing_s"].items()), ""]
    return "\n".join(out)
