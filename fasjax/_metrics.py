"""Per-trajectory metrics, reduced chunk by chunk inside the rollout (no trajectory kept).

Each RK4 step emits a compact record (state, commanded input, alive flag, lumped
disturbances, true derivatives), which the rollout folds into running accumulators at once
(:func:`accumulate`, which also takes several instants at a time): no record is buffered and
no trajectory is kept.

Theorem 1 (with the bound corrected, ``docs/paper-notes.md`` item 5): with ``V = e^T P e / 2`` and
``V' <= -mu V + eps``, the comparison lemma gives the envelope of eq. (34),
``V(t) <= V(0) e^{-mu t} + (eps/mu)(1 - e^{-mu t})``, and the ultimate bound ``V -> eps/mu``,
i.e. ``e^T P e <= 2 eps/mu`` (the paper prints ``eps/mu``).
"""

from __future__ import annotations

from typing import NamedTuple, cast

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

#: every metric the rollout reports, with its meaning and unit
METRIC_DOCS: dict[str, str] = {
    "max_abs_ex": "max |x - x*| over the horizon (m)",
    "max_abs_ez": "max |z - z*| over the horizon (m)",
    "rms_ex": "RMS of x - x* over the horizon (m)",
    "rms_ez": "RMS of z - z* over the horizon (m)",
    "max_abs_ex_tail": "max |x - x*| over the tail of the horizon (m; the tail is the second "
                       "half unless Options.tail_start says otherwise)",
    "max_abs_ez_tail": "max |z - z*| over the tail of the horizon (m)",
    "rms_ex_tail": "RMS of x - x* over the tail of the horizon (m)",
    "rms_ez_tail": "RMS of z - z* over the tail of the horizon (m)",
    "max_abs_theta": "max |theta| over the horizon (rad); a trajectory fails at theta_limit",
    "peak_u1": "max |u1| commanded (m/s^2)",
    "peak_u2": "max |u2| commanded (rad/s^2)",
    "max_bound_excess": "max over time of max(|u1|-u1_max, |u2|-u2_max, 0) (SI units)",
    "bound_violation": "whether |u1| or |u2| ever exceeded its bound (Assumption 2)",
    "violation_fraction": "fraction of samples with an input beyond its bound",
    "min_thrust": "smallest rotor thrust min(f1, f2) applied (N); < 0 is not physical",
    "failed": "trajectory failed (|theta| >= theta_limit, singular law, non-finite or diverged)",
    "t_fail": "time of the failure (s); inf if the trajectory did not fail",
    "V_z_max": "max of V_z = e_z^T P_z e_z / 2 along the trajectory",
    "V_z_final": "V_z at the final time",
    "V_z_tail_max": "max of V_z over the second half of the horizon",
    "theorem1_ratio_z": "max_t V_z(t) / envelope_z(t) of eq. (34); <= 1 means Theorem 1 held",
    "psi_z_max": "max |d2|, Assumption 2's z-channel term (m/s^2)",
    "V_x_max": "max of V_x = e_x^T P_x e_x / 2 (true derivatives) along the trajectory",
    "V_x_final": "V_x at the final time",
    "V_x_tail_max": "max of V_x over the second half of the horizon",
    "theorem1_ratio_x": "max_t V_x(t) / envelope_x(t) of eq. (34); <= 1 means Theorem 1 held",
    "psi_x_max": "max |d1'' + (R1/cos^2 theta) d3|, Assumption 2's x-channel term (m/s^4)",
    "phi_x_max": "max |phi_x| with phi_x = x'''' + K_x Delta x^(0~3) - x*'''' on true "
                 "derivatives: the lumped disturbance the closed loop really sees (m/s^4)",
}

DIAGNOSTICS: tuple[str, ...] = ("basic", "lyapunov", "full")
_BASIC = ("max_abs_ex", "max_abs_ez", "rms_ex", "rms_ez", "max_abs_ex_tail", "max_abs_ez_tail",
          "rms_ex_tail", "rms_ez_tail", "peak_u1", "peak_u2", "max_bound_excess",
          "bound_violation", "violation_fraction", "min_thrust", "max_abs_theta", "failed",
          "t_fail", "V_z_max", "V_z_final", "V_z_tail_max", "theorem1_ratio_z", "psi_z_max")
_LYAPUNOV = ("V_x_max", "V_x_final", "V_x_tail_max", "theorem1_ratio_x", "psi_x_max")
_FULL = ("phi_x_max",)


_SMOOTH = ("smooth_max_abs_ex_tail", "smooth_max_abs_ez_tail", "smooth_peak_u1",
           "smooth_peak_u2")
#: whether each smooth maximum counts the tail only (else the whole horizon)
_SMOOTH_OF = {"smooth_max_abs_ex_tail": True, "smooth_max_abs_ez_tail": True,
              "smooth_peak_u1": False, "smooth_peak_u2": False}


def metric_names(diagnostics: str, smooth: bool = False) -> tuple[str, ...]:
    """The metrics a diagnostics level reports (``smooth``: with the smooth maxima)."""
    names = _BASIC
    if diagnostics in ("lyapunov", "full"):
        names += _LYAPUNOV
    if diagnostics == "full":
        names += _FULL
    if smooth:
        names += _SMOOTH
    return names


class Certificate(NamedTuple):
    """What Theorem 1's check needs: P_x (4x4), P_z (2x2), mu (1/s), each channel's eps."""

    P_x: Array
    P_z: Array
    mu: Array
    epsilon_x: Array
    epsilon_z: Array


def lyapunov_value(P: Array, e: Array) -> Array:
    """V = e^T P e / 2, eqs. (31)-(32), of shape ``e.shape[1:]``: ``P`` is (n, n) and ``e``
    (n, ...) has the error coordinates on its first axis.

    Written as an explicit sum (n <= 4) so that, batched, it fuses with its neighbours
    instead of becoming a separate matrix product.
    """
    n = e.shape[0]
    total = P[0, 0] * e[0] * e[0]
    for i in range(n):
        for j in range(n):
            if i or j:
                total = total + P[i, j] * e[i] * e[j]
    return 0.5 * total


def theorem1_envelope(V0: ArrayLike, t: ArrayLike, mu: ArrayLike, epsilon: ArrayLike) -> Array:
    """The comparison bound of eq. (34): V0 e^{-mu t} + (eps/mu)(1 - e^{-mu t}), of the
    broadcast shape of the arguments (e.g. ``t`` of shape (L,), the others scalars).

    JAX arrays, NumPy arrays or Python numbers; the result is a JAX array.
    """
    # the casts only type the operands: NumPy's stubs call ``-np.bool_`` an error and a
    # NumPy operand times a JAX array an ndarray, where JAX's ``__array_priority__`` wins
    decay = jnp.exp(-cast(Array, mu) * cast(Array, t))
    return cast(Array, V0 * decay + (epsilon / mu) * (1.0 - decay))


class Chunk(NamedTuple):
    """The samples of one trajectory over a chunk of L instants (leading axis L).

    e_x: (4, L) Delta x and its first three derivatives (true where computed, else zeros).
    e_z: (2, L) Delta z, Delta z'. theta: (L,) pitch in rad. u_raw: (2, L) commanded inputs.
    thrust_min: (L,) min(f1, f2) in N. psi_x, psi_z, phi_x: (L,) lumped disturbances.
    alive: (L,) bool, False after a failure. diag: (L,) bool, where the lyapunov/full
    diagnostics were computed. t: (L,) times in s. tail: (L,) bool.
    """

    e_x: Array
    e_z: Array
    theta: Array
    u_raw: Array
    thrust_min: Array
    psi_x: Array
    psi_z: Array
    phi_x: Array
    alive: Array
    diag: Array
    t: Array
    tail: Array


ACCUMULATORS: tuple[str, ...] = (
    "max_abs_ex", "max_abs_ez", "sse_ex", "sse_ez", "n", "max_abs_ex_tail", "max_abs_ez_tail",
    "sse_ex_tail", "sse_ez_tail", "n_tail", "peak_u1", "peak_u2", "max_bound_excess",
    "n_violation", "min_thrust", "V_z_max", "V_z_final", "V_z_tail_max", "theorem1_ratio_z",
    "psi_z_max", "V_x_max", "V_x_final", "V_x_tail_max", "theorem1_ratio_x", "psi_x_max",
    "phi_x_max", "V0_x", "V0_z", "max_abs_theta")
#: running (maximum, sum of (|a|/maximum)^p) of each smooth maximum
SMOOTH_ACCUMULATORS: tuple[str, ...] = tuple(
    f"{name}_{part}" for name in _SMOOTH for part in ("m", "s"))


def init_accumulators(dtype: jnp.dtype, smooth: bool = False) -> dict[str, Array]:
    """Zeroed accumulators (scalars) for one trajectory (``smooth``: with the smooth
    maxima's)."""
    names = ACCUMULATORS + (SMOOTH_ACCUMULATORS if smooth else ())
    acc = {k: jnp.zeros((), dtype) for k in names}
    acc["min_thrust"] = jnp.full((), jnp.inf, dtype)
    return acc


def smooth_max_update(m: Array, s: Array, values: Array, mask: Array,
                      p: float) -> tuple[Array, Array]:
    """Fold ``values`` (>= 0, where ``mask``) into a running power mean of exponent ``p``:
    ``m`` is the maximum so far and ``s`` the sum of ``(v/m)^p``, so that nothing overflows
    whatever the values' scale (the ratios are <= 1). A power is only ever taken of a
    positive ratio (a zero counts as nothing), so that no derivative of ``0^p`` is formed:
    under the rollout's fast-math options XLA may write it as ``p x^p / x``."""
    zero = jnp.zeros((), values.dtype)
    one = jnp.ones((), values.dtype)
    pos = mask & (values > 0)
    v = jnp.where(pos, values, zero)
    m_new = jnp.maximum(m, jnp.max(v))
    safe = jnp.maximum(m_new, jnp.finfo(values.dtype).tiny)
    rm = jnp.where(m > 0, m / safe, one)
    scale = jnp.where(m > 0, rm ** p, zero)
    r = jnp.where(pos, v / safe, one)
    s_new = s * scale + jnp.sum(jnp.where(pos, r ** p, zero))
    return m_new, s_new


def smooth_max_value(m: Array, s: Array, n: Array, p: float) -> Array:
    """The power mean ``m (s/n)^(1/p) = (mean v^p)^(1/p)`` of the values folded so far: below
    their maximum, equal to it when all are equal, and tending to it as ``p`` grows."""
    mean = jnp.where(s > 0, s / jnp.maximum(n, jnp.ones_like(n)), jnp.ones_like(s))
    return jnp.where(s > 0, m * mean ** (1.0 / p), jnp.zeros_like(m))


def accumulate(acc: dict[str, Array], ch: Chunk, u_max: Array, cert: Certificate,
               diagnostics: str, smooth_p: float = 0.0, x_only: bool = False,
               first: Array | None = None) -> dict[str, Array]:
    """Fold a chunk of samples into the accumulators (scalars); ``u_max`` is (2,).

    The first chunk starts at t = 0 and sets V(0) for the envelope of eq. (34), computed by
    the same operations as every later V, so that the ratio at t = 0 is exactly 1.
    ``smooth_p > 0`` also folds the smooth maxima (power means of exponent ``smooth_p``).
    ``first`` says whether this is the first chunk (default: no sample folded yet).
    ``x_only``: fold only the x-channel diagnostics' accumulators (of "lyapunov"/"full"),
    for instants where they are computed apart from the others.
    """
    dtype = acc["n"].dtype
    first = acc["n"] == 0 if first is None else first
    zero = jnp.zeros((), dtype)
    w = ch.alive
    wt = w & ch.tail
    ex, ez = ch.e_x[0], ch.e_z[0]
    aex, aez = jnp.abs(ex), jnp.abs(ez)
    out = dict(acc)

    def mx(name: str, value: Array, mask: Array = w) -> None:
        out[name] = jnp.maximum(acc[name], jnp.max(jnp.where(mask, value, zero)))

    def add(name: str, value: Array, mask: Array = w) -> None:
        out[name] = acc[name] + jnp.sum(jnp.where(mask, value, zero))

    def last(name: str, value: Array, mask: Array = w) -> None:
        idx = jnp.max(jnp.where(mask, jnp.arange(mask.shape[0]), -1))
        out[name] = jnp.where(idx >= 0, value[jnp.maximum(idx, 0)], acc[name])

    floor = jnp.finfo(dtype).tiny
    if not x_only:
        mx("max_abs_ex", aex)
        mx("max_abs_ez", aez)
        add("sse_ex", ex * ex)
        add("sse_ez", ez * ez)
        add("n", jnp.ones_like(ex))
        mx("max_abs_ex_tail", aex, wt)
        mx("max_abs_ez_tail", aez, wt)
        add("sse_ex_tail", ex * ex, wt)
        add("sse_ez_tail", ez * ez, wt)
        add("n_tail", jnp.ones_like(ex), wt)
        au = jnp.abs(ch.u_raw)
        mx("peak_u1", au[0])
        mx("peak_u2", au[1])
        mx("max_abs_theta", jnp.abs(ch.theta))
        if smooth_p > 0:
            for name, values, mask in (("smooth_max_abs_ex_tail", aex, wt),
                                       ("smooth_max_abs_ez_tail", aez, wt),
                                       ("smooth_peak_u1", au[0], w),
                                       ("smooth_peak_u2", au[1], w)):
                out[f"{name}_m"], out[f"{name}_s"] = smooth_max_update(
                    acc[f"{name}_m"], acc[f"{name}_s"], values, mask, smooth_p)
        excess = jnp.maximum(jnp.maximum(au[0] - u_max[0], au[1] - u_max[1]), zero)
        mx("max_bound_excess", excess)
        add("n_violation", (excess > 0).astype(dtype))
        out["min_thrust"] = jnp.minimum(acc["min_thrust"],
                                        jnp.min(jnp.where(w, ch.thrust_min, jnp.inf)))
        V_z = lyapunov_value(cert.P_z, ch.e_z)
        out["V0_z"] = V0_z = jnp.where(first, V_z[0], acc["V0_z"])
        mx("V_z_max", V_z)
        last("V_z_final", V_z)
        mx("V_z_tail_max", V_z, wt)
        env_z = jnp.maximum(theorem1_envelope(V0_z, ch.t, cert.mu, cert.epsilon_z), floor)
        mx("theorem1_ratio_z", V_z / env_z)
        mx("psi_z_max", jnp.abs(ch.psi_z))
    if diagnostics in ("lyapunov", "full"):
        wd = w & ch.diag
        V_x = lyapunov_value(cert.P_x, ch.e_x)
        out["V0_x"] = V0_x = jnp.where(first, V_x[0], acc["V0_x"])
        mx("V_x_max", V_x, wd)
        last("V_x_final", V_x, wd)
        mx("V_x_tail_max", V_x, wd & ch.tail)
        env_x = jnp.maximum(theorem1_envelope(V0_x, ch.t, cert.mu, cert.epsilon_x), floor)
        mx("theorem1_ratio_x", V_x / env_x, wd)
        mx("psi_x_max", jnp.abs(ch.psi_x), wd)
    if diagnostics == "full":
        mx("phi_x_max", jnp.abs(ch.phi_x), w & ch.diag)
    return out


def finalize(acc: dict[str, Array], failed: Array, t_fail: Array, diagnostics: str,
             smooth_p: float = 0.0) -> dict[str, Array]:
    """Turn accumulators into the metrics of :data:`METRIC_DOCS` (those the level computes),
    scalars like ``failed`` and ``t_fail``."""
    one = jnp.ones((), acc["n"].dtype)
    n = jnp.maximum(acc["n"], one)
    nt = jnp.maximum(acc["n_tail"], one)
    derived = {
        "rms_ex": jnp.sqrt(acc["sse_ex"] / n), "rms_ez": jnp.sqrt(acc["sse_ez"] / n),
        "rms_ex_tail": jnp.sqrt(acc["sse_ex_tail"] / nt),
        "rms_ez_tail": jnp.sqrt(acc["sse_ez_tail"] / nt),
        "bound_violation": acc["n_violation"] > 0,
        "violation_fraction": acc["n_violation"] / n,
        "failed": failed, "t_fail": t_fail,
    }
    if smooth_p > 0:
        for name, tail in _SMOOTH_OF.items():
            derived[name] = smooth_max_value(acc[f"{name}_m"], acc[f"{name}_s"],
                                             nt if tail else n, smooth_p)
    return {k: derived[k] if k in derived else acc[k]
            for k in metric_names(diagnostics, smooth_p > 0)}
