"""Per-trajectory metrics accumulated inside the rollout (no trajectory needs to be kept).

Theorem 1 (with the bound corrected, ``paper-notes.md`` item 5): with ``V = e^T P e / 2`` and
``V' <= -mu V + eps``, the comparison lemma gives the envelope of eq. (34),
``V(t) <= V(0) e^{-mu t} + (eps/mu)(1 - e^{-mu t})``, and the ultimate bound ``V -> eps/mu``,
i.e. ``e^T P e <= 2 eps/mu`` (the paper prints ``eps/mu``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

#: every metric the rollout reports, with its meaning and unit
METRIC_DOCS: dict[str, str] = {
    "max_abs_ex": "max |x - x*| over the horizon (m)",
    "max_abs_ez": "max |z - z*| over the horizon (m)",
    "rms_ex": "RMS of x - x* over the horizon (m)",
    "rms_ez": "RMS of z - z* over the horizon (m)",
    "max_abs_ex_tail": "max |x - x*| over the second half of the horizon (m)",
    "max_abs_ez_tail": "max |z - z*| over the second half of the horizon (m)",
    "rms_ex_tail": "RMS of x - x* over the second half of the horizon (m)",
    "rms_ez_tail": "RMS of z - z* over the second half of the horizon (m)",
    "peak_u1": "max |u1| commanded (m/s^2)",
    "peak_u2": "max |u2| commanded (rad/s^2)",
    "max_bound_excess": "max over time of max(|u1|-u1_max, |u2|-u2_max, 0) (SI units)",
    "bound_violation": "whether |u1| or |u2| ever exceeded its bound (Assumption 2)",
    "violation_fraction": "fraction of samples with an input beyond its bound",
    "min_thrust": "smallest rotor thrust min(f1, f2) applied (N); < 0 is not physical",
    "failed": "trajectory failed (|theta| >= theta_limit, singular law, non-finite or diverged)",
    "t_fail": "time of the failure (s); inf if the trajectory did not fail",
    "V_z_max": "max of V_z = e_z^T P_z e_z / 2 along the trajectory",
    "V_x_max": "max of V_x = e_x^T P_x e_x / 2 (true derivatives) along the trajectory",
    "V_z_final": "V_z at the final time",
    "V_x_final": "V_x at the final time",
    "V_z_tail_max": "max of V_z over the second half of the horizon",
    "V_x_tail_max": "max of V_x over the second half of the horizon",
    "theorem1_ratio_z": "max_t V_z(t) / envelope_z(t) of eq. (34); <= 1 means Theorem 1 held",
    "theorem1_ratio_x": "max_t V_x(t) / envelope_x(t) of eq. (34); <= 1 means Theorem 1 held",
    "psi_x_max": "max |d1'' + (R1/cos^2 theta) d3|, Assumption 2's x-channel term",
    "psi_z_max": "max |d2|, Assumption 2's z-channel term (m/s^2)",
    "phi_x_max": "max |phi_x| with phi_x = x'''' + K_x Delta x^(0~3) - x*'''' on true "
                 "derivatives: the lumped disturbance the closed loop really sees",
}

LYAPUNOV_METRICS = ("V_z_max", "V_x_max", "V_z_final", "V_x_final", "V_z_tail_max",
                    "V_x_tail_max", "theorem1_ratio_z", "theorem1_ratio_x", "psi_x_max",
                    "psi_z_max")
FULL_METRICS = ("phi_x_max",)
DIAGNOSTICS: tuple[str, ...] = ("basic", "lyapunov", "full")


class Sample(NamedTuple):
    """Signals of one trajectory at one instant, as the metrics need them.

    ``e_x`` holds (Delta x, Delta x', Delta x'', Delta x''') on true derivatives and ``e_z``
    (Delta z, Delta z'); ``psi_x``, ``psi_z``, ``phi_x`` are the lumped disturbances (NaN-free
    zeros when the diagnostics level does not compute them).
    """

    e_x: Array
    e_z: Array
    u_raw: Array
    thrust_min: Array
    psi_x: Array
    psi_z: Array
    phi_x: Array


class Certificate(NamedTuple):
    """What Theorem 1's check needs: P_x (4x4), P_z (2x2), mu (1/s), eps."""

    P_x: Array
    P_z: Array
    mu: Array
    epsilon: Array


def lyapunov_value(P: Array, e: Array) -> Array:
    """V = e^T P e / 2, eqs. (31)-(32)."""
    return 0.5 * jnp.dot(e, P @ e)


def theorem1_envelope(V0: Array, t: Array, mu: Array, epsilon: Array) -> Array:
    """The comparison bound of eq. (34): V0 e^{-mu t} + (eps/mu)(1 - e^{-mu t})."""
    decay = jnp.exp(-mu * t)
    return V0 * decay + (epsilon / mu) * (1.0 - decay)


def init_accumulators(dtype: jnp.dtype) -> dict[str, Array]:
    """Zeroed accumulators for one trajectory."""
    z = jnp.zeros((), dtype)
    acc = {k: z for k in ("max_abs_ex", "max_abs_ez", "sse_ex", "sse_ez", "n",
                          "max_abs_ex_tail", "max_abs_ez_tail", "sse_ex_tail", "sse_ez_tail",
                          "n_tail", "peak_u1", "peak_u2", "max_bound_excess", "n_violation",
                          "V_z_max", "V_x_max", "V_z_final", "V_x_final", "V_z_tail_max",
                          "V_x_tail_max", "theorem1_ratio_z", "theorem1_ratio_x", "psi_x_max",
                          "psi_z_max", "phi_x_max")}
    acc["min_thrust"] = jnp.full((), jnp.inf, dtype)
    return acc


def accumulate(acc: dict[str, Array], s: Sample, t: Array, weight: Array, tail: Array,
               u_max: Array, cert: Certificate, V0: tuple[Array, Array],
               diagnostics: str) -> dict[str, Array]:
    """Fold one sample at time ``t`` into the accumulators; ``weight`` (bool) masks samples
    after a failure, ``tail`` (bool) marks the second half of the horizon."""
    w = weight
    wt = weight & tail
    zero = jnp.zeros((), acc["n"].dtype)
    ex, ez = s.e_x[0], s.e_z[0]
    aex, aez = jnp.abs(ex), jnp.abs(ez)

    def mx(name: str, value: Array, mask: Array = w) -> Array:
        return jnp.maximum(acc[name], jnp.where(mask, value, zero))

    out = dict(acc)
    out["max_abs_ex"] = mx("max_abs_ex", aex)
    out["max_abs_ez"] = mx("max_abs_ez", aez)
    out["sse_ex"] = acc["sse_ex"] + jnp.where(w, ex * ex, zero)
    out["sse_ez"] = acc["sse_ez"] + jnp.where(w, ez * ez, zero)
    out["n"] = acc["n"] + jnp.where(w, 1.0, zero)
    out["max_abs_ex_tail"] = mx("max_abs_ex_tail", aex, wt)
    out["max_abs_ez_tail"] = mx("max_abs_ez_tail", aez, wt)
    out["sse_ex_tail"] = acc["sse_ex_tail"] + jnp.where(wt, ex * ex, zero)
    out["sse_ez_tail"] = acc["sse_ez_tail"] + jnp.where(wt, ez * ez, zero)
    out["n_tail"] = acc["n_tail"] + jnp.where(wt, 1.0, zero)
    au = jnp.abs(s.u_raw)
    out["peak_u1"] = mx("peak_u1", au[0])
    out["peak_u2"] = mx("peak_u2", au[1])
    excess = jnp.maximum(jnp.max(au - u_max), zero)
    out["max_bound_excess"] = mx("max_bound_excess", excess)
    out["n_violation"] = acc["n_violation"] + jnp.where(w & (excess > 0), 1.0, zero)
    out["min_thrust"] = jnp.minimum(acc["min_thrust"], jnp.where(w, s.thrust_min, jnp.inf))
    V_z = lyapunov_value(cert.P_z, s.e_z)
    out["V_z_max"] = mx("V_z_max", V_z)
    out["V_z_final"] = jnp.where(w, V_z, acc["V_z_final"])
    out["V_z_tail_max"] = mx("V_z_tail_max", V_z, wt)
    env_floor = jnp.finfo(acc["n"].dtype).tiny
    env_z = jnp.maximum(theorem1_envelope(V0[1], t, cert.mu, cert.epsilon), env_floor)
    out["theorem1_ratio_z"] = mx("theorem1_ratio_z", V_z / env_z)
    out["psi_z_max"] = mx("psi_z_max", jnp.abs(s.psi_z))
    if diagnostics in ("lyapunov", "full"):
        V_x = lyapunov_value(cert.P_x, s.e_x)
        out["V_x_max"] = mx("V_x_max", V_x)
        out["V_x_final"] = jnp.where(w, V_x, acc["V_x_final"])
        out["V_x_tail_max"] = mx("V_x_tail_max", V_x, wt)
        env_x = jnp.maximum(theorem1_envelope(V0[0], t, cert.mu, cert.epsilon), env_floor)
        out["theorem1_ratio_x"] = mx("theorem1_ratio_x", V_x / env_x)
        out["psi_x_max"] = mx("psi_x_max", jnp.abs(s.psi_x))
    if diagnostics == "full":
        out["phi_x_max"] = mx("phi_x_max", jnp.abs(s.phi_x))
    return out


def finalize(acc: dict[str, Array], failed: Array, t_fail: Array,
             diagnostics: str) -> dict[str, Array]:
    """Turn accumulators into the metrics of :data:`METRIC_DOCS` (those the level computes)."""
    one = jnp.ones((), acc["n"].dtype)
    n = jnp.maximum(acc["n"], one)
    nt = jnp.maximum(acc["n_tail"], one)
    m = {
        "max_abs_ex": acc["max_abs_ex"], "max_abs_ez": acc["max_abs_ez"],
        "rms_ex": jnp.sqrt(acc["sse_ex"] / n), "rms_ez": jnp.sqrt(acc["sse_ez"] / n),
        "max_abs_ex_tail": acc["max_abs_ex_tail"], "max_abs_ez_tail": acc["max_abs_ez_tail"],
        "rms_ex_tail": jnp.sqrt(acc["sse_ex_tail"] / nt),
        "rms_ez_tail": jnp.sqrt(acc["sse_ez_tail"] / nt),
        "peak_u1": acc["peak_u1"], "peak_u2": acc["peak_u2"],
        "max_bound_excess": acc["max_bound_excess"],
        "bound_violation": acc["n_violation"] > 0,
        "violation_fraction": acc["n_violation"] / n,
        "min_thrust": acc["min_thrust"],
        "failed": failed, "t_fail": t_fail,
        "V_z_max": acc["V_z_max"], "V_z_final": acc["V_z_final"],
        "V_z_tail_max": acc["V_z_tail_max"], "theorem1_ratio_z": acc["theorem1_ratio_z"],
        "psi_z_max": acc["psi_z_max"],
    }
    if diagnostics in ("lyapunov", "full"):
        for k in ("V_x_max", "V_x_final", "V_x_tail_max", "theorem1_ratio_x", "psi_x_max"):
            m[k] = acc[k]
    if diagnostics == "full":
        m["phi_x_max"] = acc["phi_x_max"]
    return m
