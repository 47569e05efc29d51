"""The paper audit: every item of ``docs/paper-notes.md`` measured by the project itself.

:func:`run_audit` returns a JSON-friendly record; ``_audit_report.render_audit`` turns it
into ``paper_audit.md``. Nothing here is typed from the notes: the paper's printed numbers
(its gains, 40.9 %, rho, the input bound) are inputs, every other number is computed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import expm
from jax.typing import ArrayLike

from .. import _budget
from .._config import STATED_X_POLES, STATED_Z_POLES, Config, paper_setup
from .._controller import controller_from_gains, make_controller, x_dddot_eq11, x_ddot_eq10
from .._derivatives import time_derivatives
from .._disturbance import paper_disturbance
from .._gains import characteristic_coefficients, companion, design, lemma2_gains
from .._reference import reference_derivatives
from .._simulate import simulate, simulate_batch
from ..errors import ConfigError
from ._cases import reduction_percent
from ._sensitivity import MU_FRACTIONS, mu_limit
from ._settings import INITIAL_STATES, PAPER_REDUCTIONS, initial_state

#: the gains exactly as printed in Section 5 (inputs of the audit, not results)
PAPER_PRINTED_GAINS: dict[str, list[float]] = {"A_x": [7.5, 19.25, 17.75, 7.0],
                                               "A_z": [1.5, 2.5]}
#: where RK4's stability region meets the negative real axis (|lambda dt| beyond it diverges)
RK4_REAL_LIMIT = 2.785293563
_BATCH_METRICS = ("max_abs_ex", "max_abs_ez", "peak_u1", "peak_u2", "max_bound_excess",
                  "violation_fraction", "bound_violation", "failed", "theorem1_ratio_x",
                  "theorem1_ratio_z", "V_x_tail_max", "V_z_tail_max", "psi_x_max",
                  "psi_z_max", "phi_x_max", "min_thrust")


@dataclasses.dataclass(frozen=True)
class AuditSettings:
    """Horizon (s) and RK4 step (s) of the audit runs; the stiff check's own step and horizon."""

    t_final: float = 10.0
    dt: float = 1e-3
    stiff_dt: float = 2e-5
    stiff_t_final: float = 1.0

    def __post_init__(self) -> None:
        for name in ("t_final", "dt", "stiff_dt", "stiff_t_final"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{name} must be a finite number > 0, got {v!r}")
        if self.dt >= self.t_final / 4 or self.stiff_dt >= self.stiff_t_final / 4:
            raise ConfigError("the audit needs at least 4 steps per horizon")
        _budget.check(self.estimate())

    def estimate(self) -> _budget.Estimate:
        """What the audit costs: about 16 trajectories over the horizon kept at every step,
        4 of them at dt / 2, and the stiffness check's runs."""
        n = _budget.steps(self.t_final, self.dt)
        stiff = _budget.steps(self.stiff_t_final, self.stiff_dt)
        c = _budget.count_text
        return _budget.estimate(
            "reproduce --audit", [(16, n, 1.0), (4, 2 * n, 1.0), (4, stiff, 1.0)],
            peak_bytes=_budget.RUNTIME_BYTES + 4 * 2 * n * _budget.SAMPLE_BYTES,
            detail=f"about 24 trajectories of up to {c(2 * n)} steps, kept at every step",
            counts=[("steps per trajectory", 2 * n), ("steps per stiff trajectory", stiff)])


def _starts(cfg: Config) -> np.ndarray:
    return np.stack([initial_state(n, cfg) for n in INITIAL_STATES])


def _batch(cfg: Config, s: AuditSettings, x0s: np.ndarray | None = None,
           t_final: float | None = None, dt: float | None = None) -> dict[str, list]:
    out = simulate_batch(cfg, _starts(cfg) if x0s is None else x0s,
                         t_final=s.t_final if t_final is None else t_final,
                         dt=s.dt if dt is None else dt, diagnostics="full", dtype=np.float64)
    return {k: np.asarray(out.metrics[k], dtype=float).tolist() for k in _BATCH_METRICS}


def audit_gains(s: AuditSettings) -> dict[str, Any]:
    """Item 1: Lemma 2 with F as stated against the printed gains; Z does not matter."""
    printed, stated = design(paper_setup("printed")), design(paper_setup("stated"))
    F = np.diag(np.asarray(STATED_X_POLES))
    zs = [(1.0, 1.0, 1.0, 1.0), (1.0, 2.0, 3.0, 4.0), (0.3, -1.7, 2.2, 5.0)]
    a_poly = np.asarray(characteristic_coefficients(np.asarray(STATED_X_POLES)))
    z_spread = max(float(np.max(np.abs(np.asarray(lemma2_gains(np.asarray(z), F)) - a_poly)
                                / np.abs(a_poly))) for z in zs)
    roots_x = np.sort(np.roots([1.0] + PAPER_PRINTED_GAINS["A_x"][::-1]).real)
    roots_z = np.sort(np.roots([1.0] + PAPER_PRINTED_GAINS["A_z"][::-1]).real)
    runs = {}
    for gains in ("printed", "stated"):
        for robust in (False, True):
            runs[f"{gains}/{'robust' if robust else 'nominal'}"] = _batch(
                paper_setup(gains, robust=robust), s)
    return dict(
        paper_printed=PAPER_PRINTED_GAINS,
        stated_F=dict(x_poles=list(STATED_X_POLES), z_poles=list(STATED_Z_POLES),
                      A_x=stated.x.A.tolist(), A_z=stated.z.A.tolist()),
        printed_poles_design=dict(A_x=printed.x.A.tolist(), A_z=printed.z.A.tolist()),
        max_abs_diff_printed=float(max(
            np.max(np.abs(np.asarray(printed.x.A) - np.asarray(PAPER_PRINTED_GAINS["A_x"]))),
            np.max(np.abs(np.asarray(printed.z.A) - np.asarray(PAPER_PRINTED_GAINS["A_z"]))))),
        ratio_stated_over_printed=dict(
            A_x=(stated.x.A / np.asarray(PAPER_PRINTED_GAINS["A_x"])).tolist(),
            A_z=(stated.z.A / np.asarray(PAPER_PRINTED_GAINS["A_z"])).tolist()),
        eigenvalues_of_printed=dict(x=roots_x.tolist(), z=roots_z.tolist()),
        Z_rows=[list(z) for z in zs], Z_relative_spread=z_spread,
        runs=runs, starts=list(INITIAL_STATES))


def _true_initial_error(cfg: Config, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Delta x, x', x'', x''') and (Delta z, z') at t = 0 with d = 0, from eqs. (10)-(11)."""
    ctrl = controller_from_gains(cfg, design(cfg))
    terms = ctrl.terms(jnp.asarray(x0), jnp.asarray(0.0))
    ref = np.asarray(reference_derivatives(cfg.reference, jnp.asarray(0.0)))
    st, ct = math.sin(x0[2]), math.cos(x0[2])
    xdd = float(x_ddot_eq10(terms.u1, st))
    xddd = float(x_dddot_eq11(terms.u1, terms.u1_dot, st, ct, x0[5]))
    ex = np.array([x0[0] - ref[0, 0], x0[3] - ref[0, 1], xdd - ref[0, 2], xddd - ref[0, 3]])
    ez = np.array([x0[1] - ref[1, 0], x0[4] - ref[1, 1]])
    return ex, ez


def _linear_prediction(K: ArrayLike, e0: ArrayLike, time: ArrayLike) -> np.ndarray:
    """First entry of expm(Phi(K) t) e0: the designed linear error dynamics, at ``time``."""
    Phi = jnp.asarray(companion(jnp.asarray(K)))
    traj = jax.jit(jax.vmap(lambda t: expm(Phi * t) @ jnp.asarray(e0)))(jnp.asarray(time))
    return np.asarray(traj[:, 0])


def eq19_variants(s: AuditSettings) -> list[tuple[str, bool, float]]:
    """(eq. 19 form, compensator on, dt) of item 2: both forms, with and without the
    compensator, and with it again at dt/2 (RK4's error falls 16-fold, the law's does not)."""
    return [(eq19, robust, dt) for eq19 in ("corrected", "printed") for robust in (False, True)
            for dt in ((s.dt, s.dt / 2) if robust else (s.dt,))]


def audit_eq19(s: AuditSettings,
               variants: list[tuple[str, bool, float]] | None = None) -> dict[str, Any]:
    """Item 2: with d = 0, how far Delta x strays from the designed linear error dynamics."""
    cfg0 = paper_setup(disturbance=paper_disturbance(0.0))
    x0 = initial_state("perturbed", cfg0)
    out: dict[str, Any] = dict(x0=x0.tolist(), t_final=s.t_final, dt=s.dt, runs={})
    for eq19, robust, dt in eq19_variants(s) if variants is None else variants:
        cfg = cfg0.replace(eq19=eq19, robust=robust)
        res = simulate(cfg, x0, t_final=s.t_final, dt=dt, save_every=1,
                       diagnostics="basic", dtype=np.float64)
        g = design(cfg)
        ex0, ez0 = _true_initial_error(cfg, x0)
        lin_x = _linear_prediction(g.x.K, ex0, res.time)
        lin_z = _linear_prediction(g.z.K, ez0, res.time)
        key = f"{eq19}/{'robust' if robust else 'nominal'}/dt={dt:g}"
        out["runs"][key] = dict(
            eq19=eq19, robust=robust, dt=dt, failed=res.failed,
            max_abs_theta=float(np.max(np.abs(res["theta"]))),
            max_dev_x=float(np.max(np.abs(res["e_x"] - lin_x))),
            max_dev_z=float(np.max(np.abs(res["e_z"] - lin_z))),
            max_abs_ex=float(np.max(np.abs(res["e_x"]))))
    return out


def _paper_trajectory(s: AuditSettings) -> tuple[Config, Any]:
    cfg = paper_setup()
    res = simulate(cfg, initial_state("perturbed", cfg), t_final=s.t_final, dt=s.dt,
                   save_every=1, diagnostics="lyapunov", dtype=np.float64)
    return cfg, res


def _terms_along(cfg: Config, res: Any) -> Any:
    ctrl = make_controller(cfg)
    return jax.jit(jax.vmap(ctrl.terms))(jnp.asarray(res.states), jnp.asarray(res.time))


def audit_denominators(cfg: Config, res: Any) -> dict[str, Any]:
    """Items 3 and 4 along the paper's scenario (robust, perturbed start): the denominator of
    (18) and the d3 coefficient of (21) as printed against R1/cos^2(theta)."""
    terms = _terms_along(cfg, res)
    R1, u1 = np.asarray(terms.R1), np.asarray(terms.u1)
    th = np.asarray(res["theta"])
    tan2, c = np.tan(th) ** 2, np.cos(th)
    simple = R1 / c**2
    den_printed = -R1 * tan2 - u1 * c
    coef_printed = -R1 * tan2 + u1 * c
    d = jax.jit(jax.vmap(lambda t: time_derivatives(cfg.disturbance, t, 2)))(
        jnp.asarray(res.time))
    d = np.asarray(d)  # (N, 3 channels, 3 orders)
    psi_correct = d[:, 0, 2] + simple * d[:, 2, 0]
    psi_printed = d[:, 0, 2] + coef_printed * d[:, 2, 0]
    return dict(
        start="perturbed", max_abs_theta=float(np.max(np.abs(th))),
        denominator_rel_diff=float(np.max(np.abs(den_printed + simple)) / np.max(np.abs(simple))),
        min_abs_R1=float(np.min(np.abs(R1))), max_abs_R1=float(np.max(np.abs(R1))),
        coef_rel_diff_max=float(np.max(np.abs(coef_printed - simple) / np.abs(simple))),
        psi_x_peak_correct=float(np.max(np.abs(psi_correct))),
        psi_x_peak_printed=float(np.max(np.abs(psi_printed))),
        psi_x_peak_rollout=float(res.metrics.get("psi_x_max", math.nan)))


def audit_theorem1(cfg: Config, res: Any, runs: dict[str, Any]) -> dict[str, Any]:
    """Item 5: the ultimate bound on trajectories (eps/mu against eps/(2 mu) for V), and the
    hypothesis V' <= -mu V + eps along the paper's scenario (central differences)."""
    g = design(cfg)
    eps, mu = float(g.epsilon), float(g.mu)
    hyp = {}
    for ch in ("V_z", "V_x"):
        V = np.asarray(res[ch])
        Vdot = np.gradient(V, res.time)
        hyp[ch] = float(np.max((Vdot[1:-1] + mu * V[1:-1]) / eps))
    per_case = {}
    for case in ("nominal", "robust"):
        m = runs[f"printed/{case}"]
        per_case[case] = {k: m[k] for k in ("V_x_tail_max", "V_z_tail_max", "theorem1_ratio_x",
                                            "theorem1_ratio_z")}
    return dict(epsilon=eps, mu=mu, bound_V_corrected=eps / mu, bound_V_printed=eps / (2 * mu),
                hypothesis_max_ratio=hyp, cases=per_case, starts=list(INITIAL_STATES))


def audit_assumption2(cfg: Config, runs: dict[str, Any]) -> dict[str, Any]:
    """Item 6: the paper's lumped x-term psi_x, the true lumped phi_x and d2 against rho."""
    return dict(rho=list(cfg.rho), starts=list(INITIAL_STATES),
                cases={c: {k: runs[f"printed/{c}"][k] for k in ("psi_x_max", "phi_x_max",
                                                                  "psi_z_max")}
                       for c in ("nominal", "robust")})


def _spectrum(cfg: Config, dt: float) -> dict[str, Any]:
    g = design(cfg)
    lam = [np.linalg.eigvals(np.asarray(companion(k))) for k in (g.x.K, g.z.K)]
    fastest = float(max(np.max(np.abs(v)) for v in lam))
    return dict(K_x=g.x.K.tolist(), K_z=g.z.K.tolist(), fastest_abs_eig=fastest,
                lambda_dt=fastest * dt, rk4_stable_predicted=fastest * dt < RK4_REAL_LIMIT,
                slowest_real=float(max(np.max(v.real) for v in lam)))


def audit_p_mu(s: AuditSettings, nominal: dict[str, Any]) -> dict[str, Any]:
    """Item 7: the compensator's gains, stiffness and the reductions against P and mu."""
    rows = []
    for gains in ("printed", "stated"):
        limit = mu_limit(paper_setup(gains))
        for p_method in ("lyapunov", "eigvec"):
            for frac in MU_FRACTIONS:
                mu = float(f"{frac * limit:.6g}")
                cfg = paper_setup(gains, p_method=p_method, mu=mu)
                row: dict[str, Any] = dict(gains=gains, p_method=p_method, mu=mu,
                                           **_spectrum(cfg, s.dt))
                if gains == "printed" and p_method == "lyapunov":
                    m = _batch(cfg, s)
                    nom = nominal["printed/nominal"]
                    row["failed"] = m["failed"]
                    row["reductions"] = {
                        k: [None if (m["failed"][i] or nom["failed"][i])
                            else reduction_percent(m[k][i], nom[k][i])
                            for i in range(len(INITIAL_STATES))] for k in PAPER_REDUCTIONS}
                rows.append(row)
    stiff_cfg = paper_setup(p_method="eigvec")
    stiff = {}
    for dt, t_final in ((s.dt, s.t_final), (s.stiff_dt, s.stiff_t_final)):
        m = _batch(stiff_cfg, s, t_final=t_final, dt=dt)
        i = INITIAL_STATES.index("on_reference")
        stiff[f"dt={dt:g}"] = dict(dt=dt, t_final=t_final, failed=bool(m["failed"][i]),
                                   max_abs_ex=m["max_abs_ex"][i], peak_u2=m["peak_u2"][i],
                                   **_spectrum(stiff_cfg, dt))
    return dict(rows=rows, starts=list(INITIAL_STATES), rk4_real_limit=RK4_REAL_LIMIT,
                eigvec_printed_small_steps=stiff, stiff_t_final=s.stiff_t_final)


def audit_input_bounds(s: AuditSettings, runs: dict[str, Any]) -> dict[str, Any]:
    """Item 8: peaks of |u1|, |u2| against 50 per start, and the robust law with saturation."""
    cfg = paper_setup(saturate=True)
    sat = _batch(cfg, s)
    return dict(u_max=list(cfg.u_max), starts=list(INITIAL_STATES), t_final=s.t_final,
                cases={c: {k: runs[f"printed/{c}"][k] for k in
                           ("peak_u1", "peak_u2", "max_bound_excess", "violation_fraction",
                            "min_thrust")} for c in ("nominal", "robust")},
                saturated_robust={k: sat[k] for k in ("max_abs_ex", "max_abs_ez", "failed",
                                                      "peak_u2")})


def run_audit(settings: AuditSettings | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Measure every item of the paper notes (float64 throughout); JSON-friendly record."""
    s = settings or AuditSettings()
    say = progress or (lambda msg: None)
    with jax.enable_x64(True):
        say("item 1: gains as printed vs F as stated")
        gains = audit_gains(s)
        say("item 2: eq. (19) against the designed linear error dynamics")
        eq19 = audit_eq19(s)
        say("items 3-5: denominators, eq. (21), Theorem 1 along the paper's scenario")
        cfg, res = _paper_trajectory(s)
        dens = audit_denominators(cfg, res)
        thm = audit_theorem1(cfg, res, gains["runs"])
        say("item 6: Assumption 2's lumped disturbances")
        a2 = audit_assumption2(cfg, gains["runs"])
        say("item 7: P, mu and stiffness")
        pmu = audit_p_mu(s, gains["runs"])
        say("item 8: input bounds and saturation")
        bounds = audit_input_bounds(s, gains["runs"])
    return dict(format="fasjax-paper-audit/1", settings=dataclasses.asdict(s),
                paper_reductions=dict(PAPER_REDUCTIONS),
                items={"1_gains": gains, "2_eq19": eq19, "3_4_denominators": dens,
                       "5_theorem1": thm, "6_assumption2": a2, "7_p_mu": pmu,
                       "8_input_bounds": bounds})
