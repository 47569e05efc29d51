"""A cascaded (hierarchical) position/attitude controller: the paper's "traditional" baseline.

Outer loop (position, PD or PID per axis), with ``e = reference - measured``:

    a_x = x*'' + kp_x e_x + kd_x e_x' + ki_x int e_x          (desired x acceleration, m/s^2)
    b   = g + z*'' + kp_z e_z + kd_z e_z' + ki_z int e_z      (desired vertical specific force)

The thrust points along the desired specific force ``(a_x, b)``: the pitch demand is
``theta_d = atan(a_x / b)`` (|theta_d| < pi/2) and the thrust ``u1 = sign(b) |(a_x, b)|``
("norm") or ``u1 = b / cos(theta)`` ("vertical", which keeps z exactly on its PID dynamics as
eq. 6 does); where ``b < 0`` the thrust reverses, as the FAS law's ``u1 = R1/cos(theta)`` does
for ``R1 < 0`` (the plant model allows it; ``min_thrust`` reports it), rather than the vehicle
flipping over. The demand is singular where ``b = 0`` (the FAS law's ``R1 = 0``).
Inner loop (attitude PD):

    u2 = [theta_d''] + kp_t (theta_d - theta) + kd_t (theta_d' - theta')

``theta_d'`` (and, with ``feedforward``, ``theta_d''``) follow from the derivatives of
``(a_x, b)`` along the nominal model (eq. 2 with d = 0), the same model information the FAS law
uses. The integrals ``int e_x``, ``int e_z`` are the controller's state, integrated by the
rollout. With ``feedforward`` the linearised loop about hover is block-triangular: its
eigenvalues are exactly the outer-loop poles and the inner-loop poles.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, cast

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._config import Config
from .._controller import ControlOutput, u1_dot_eq14, x_dddot_eq11, x_ddot_eq10
from .._gains import design
from .._pytree import pytree_dataclass, static
from ..errors import ConfigError, ConfigTypeError
from ._linearise import check_hover_stability

THRUST_MODES: tuple[str, ...] = ("norm", "vertical")


def _real(name: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigTypeError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and not v > 0):
        raise ConfigError(f"{name} must be finite{' and > 0' if positive else ''}, got {value!r}")
    return v


@dataclasses.dataclass(frozen=True)
class CascadedGains:
    """Gains of the cascaded controller (validated; stability is checked on construction of
    the controller, see :func:`cascaded_controller`).

    Attributes:
        kp_x, kd_x, ki_x: outer x loop: 1/s^2, 1/s, 1/s^3.
        kp_z, kd_z, ki_z: outer z loop, same units.
        kp_theta, kd_theta: inner pitch loop: 1/s^2, 1/s.
        integral: carry the integrals of e_x, e_z (PID); False is PD (ki must then be 0).
        thrust: "norm" (u1 = sign(b) |(a_x, b)|) or "vertical" (u1 = b / cos theta).
        feedforward: add theta_d'' to u2 (model-based, like the FAS law's derivatives).
    """

    kp_x: float
    kd_x: float
    kp_z: float
    kd_z: float
    kp_theta: float
    kd_theta: float
    ki_x: float = 0.0
    ki_z: float = 0.0
    integral: bool = True
    thrust: str = "norm"
    feedforward: bool = True

    def __post_init__(self) -> None:
        for f in ("kp_x", "kd_x", "ki_x", "kp_z", "kd_z", "ki_z", "kp_theta", "kd_theta"):
            object.__setattr__(self, f, _real(f, getattr(self, f)))
        for f in ("integral", "feedforward"):
            if not isinstance(getattr(self, f), bool | np.bool_):
                raise ConfigTypeError(f"{f} must be True or False, got {getattr(self, f)!r}")
        if self.thrust not in THRUST_MODES:
            raise ConfigError(f"thrust must be one of {THRUST_MODES}, got {self.thrust!r}")
        if not self.integral and (self.ki_x != 0 or self.ki_z != 0):
            raise ConfigError(f"ki_x = {self.ki_x}, ki_z = {self.ki_z} need integral=True "
                              "(a PD controller has no integrator state)")

    def replace(self, **changes: Any) -> CascadedGains:
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)


def dominant_poles(K: Any, m: int) -> np.ndarray:
    """The ``m`` dominant (largest real part) closed-loop poles, shape (m,) complex, of the
    chain with feedback row ``K`` (n,) (roots of ``s^n + K_{n-1} s^{n-1} + ... + K_0``),
    conjugate pairs kept together: a pair the cut would split is replaced by one real pole at
    its real part. If the chain has fewer than ``m`` poles, the most dominant real part is
    repeated."""
    k = np.asarray(K, dtype=float)
    poles = np.roots(np.concatenate([[1.0], k[::-1]])).astype(complex)
    poles = sorted(poles, key=lambda p: (-p.real, abs(p.imag)))
    out: list[complex] = []
    i = 0
    while len(out) < m and i < len(poles):
        p = poles[i]
        if abs(p.imag) > 1e-12 * abs(p):
            if len(out) + 2 <= m:
                out += [p, np.conj(p)]
            else:
                out.append(complex(p.real))
            i += 2
        else:
            out.append(complex(p.real))
            i += 1
    while len(out) < m:
        out.append(complex(out[0].real))
    return np.asarray(out)


def polynomial_gains(poles: Any) -> np.ndarray:
    """Coefficients ``(c_0, ..., c_{m-1})``, shape (m,), of ``prod (s - p)`` over the m
    ``poles`` (lowest order first, monic term dropped): for PD ``(kp, kd)``, for PID
    ``(ki, kp, kd)``."""
    c = np.real(np.poly(np.asarray(poles)))
    return c[1:][::-1].copy()


def design_cascaded(cfg: Config, *, integral: bool = True, inner_factor: float = 5.0,
                    thrust: str = "norm", feedforward: bool = True) -> CascadedGains:
    """Cascaded gains with the bandwidth of ``cfg``'s FAS design.

    Each outer loop (x, z) gets the dominant poles of the FAS channel's closed loop
    (``companion(K)`` with the effective rows of :func:`fasjax.design`, compensator included
    when ``cfg.robust``), 2 for PD, 3 for PID (see :func:`dominant_poles`). The pitch loop is a
    critically damped pair at ``-inner_factor * w``, ``w`` the largest outer x pole modulus.
    """
    inner_factor = _real("inner_factor", inner_factor, positive=True)
    g = design(cfg)
    m = 3 if integral else 2
    px = dominant_poles(g.x.K, m)
    pz = dominant_poles(g.z.K, m)
    cx, cz = polynomial_gains(px), polynomial_gains(pz)
    w = inner_factor * float(np.max(np.abs(px)))
    if integral:
        kx, kz = dict(ki_x=cx[0], kp_x=cx[1], kd_x=cx[2]), dict(ki_z=cz[0], kp_z=cz[1], kd_z=cz[2])
    else:
        kx, kz = dict(kp_x=cx[0], kd_x=cx[1]), dict(kp_z=cz[0], kd_z=cz[1])
    return CascadedGains(**{k: float(v) for k, v in {**kx, **kz}.items()},
                         kp_theta=w * w, kd_theta=2.0 * w, integral=integral, thrust=thrust,
                         feedforward=feedforward)


def atan2_derivatives(N: Array, D: Array, N1: Array, D1: Array, N2: Array,
                      D2: Array) -> tuple[Array, Array]:
    """First and second time derivatives of ``atan2(N, D)`` from those of N and D
    (elementwise: all of one shape)."""
    q = N * N + D * D
    c = D * N1 - N * D1
    first = c / q
    second = (D * N2 - N * D2) / q - 2.0 * c * (N * N1 + D * D1) / (q * q)
    return first, second


@pytree_dataclass
class CascadedController:
    """The cascaded controller as a pytree (build it with :func:`cascaded_controller`).

    Attributes:
        kx: (kp_x, kd_x, ki_x). kz: (kp_z, kd_z, ki_z). kt: (kp_theta, kd_theta).
        gravity: nominal g (m/s^2). reference: the reference (used by ``init`` only).
        integral, thrust, feedforward: see :class:`CascadedGains`.
        cos_min: "vertical" thrust is singular for cos(theta) <= cos_min.
        a_min: |b| (m/s^2) below which the pitch demand is singular.
    """

    kx: Array
    kz: Array
    kt: Array
    gravity: Array
    reference: Any
    integral: bool = static(default=True)
    thrust: str = static(default="norm")
    feedforward: bool = static(default=True)
    cos_min: float = static(default=0.0)
    a_min: float = static(default=1e-3)

    def init(self, y0: Array, t0: Array) -> Any:
        """Integrals of e_x, e_z start at zero (m s); a PD controller has no state."""
        return jnp.zeros(2, jnp.result_type(y0)) if self.integral else ()

    def hover_state(self) -> Any:
        """The controller state at hover on a zero reference."""
        return np.zeros(2) if self.integral else ()

    def step(self, cstate: Any, y: Array, t: Array, ref: Array) -> ControlOutput:
        """Inputs (u1 m/s^2, u2 rad/s^2), stacked (2,), and the integrators' rates (m), (2,)
        or ``()``, at state ``y`` (6,), time ``t`` and reference ``ref`` (2, 5)."""
        x, z, th, xd, zd, thd = (y[i] for i in range(6))
        xr, zr = ref[0], ref[1]
        g = self.gravity
        sin_t, cos_t = jnp.sin(th), jnp.cos(th)
        (kpx, kdx, kix), (kpz, kdz, kiz), (kpt, kdt) = self.kx, self.kz, self.kt
        ex, exd, ez, ezd = xr[0] - x, xr[1] - xd, zr[0] - z, zr[1] - zd
        ix, iz = (cstate[0], cstate[1]) if self.integral else (0.0, 0.0)
        ax = xr[2] + kpx * ex + kdx * exd + kix * ix
        b = g + zr[2] + kpz * ez + kdz * ezd + kiz * iz
        # the thrust axis is +-(a_x, b) with |theta_d| < pi/2: for b < 0 the thrust reverses
        # (as the FAS law's u1 = R1/cos does for R1 < 0) instead of the vehicle flipping over
        sgn = jnp.where(b >= 0.0, 1.0, -1.0)
        ok = jnp.abs(b) > self.a_min
        norm_s = jnp.where(ok, jnp.sqrt(ax * ax + b * b), 1.0)
        if self.thrust == "norm":
            u1 = sgn * norm_s
            cos_s = cos_t
        else:
            ok_cos = cos_t > self.cos_min
            ok = ok & ok_cos
            cos_s = jnp.where(ok_cos, cos_t, 1.0)
            u1 = b / cos_s
        # derivatives of the demand along the nominal model (eq. 2, d = 0)
        exdd = xr[2] - x_ddot_eq10(u1, sin_t)
        ezdd = zr[2] - (u1 * cos_t - g)
        ax1 = xr[3] + kpx * exd + kdx * exdd + kix * ex
        b1 = zr[3] + kpz * ezd + kdz * ezdd + kiz * ez
        if self.feedforward:
            if self.thrust == "norm":
                u1d = sgn * (ax * ax1 + b * b1) / norm_s
            else:
                u1d = u1_dot_eq14(b, b1, sin_t, cos_s, thd)
            exddd = xr[3] - x_dddot_eq11(u1, u1d, sin_t, cos_s, thd)
            ezddd = zr[3] - (u1d * cos_t - u1 * thd * sin_t)
            ax2 = xr[4] + kpx * exdd + kdx * exddd + kix * exd
            b2 = zr[4] + kpz * ezdd + kdz * ezddd + kiz * ezd
        else:
            ax2 = b2 = jnp.zeros_like(ax)
        N, D = jnp.where(ok, sgn * ax, 0.0), jnp.where(ok, sgn * b, 1.0)
        th_d = jnp.arctan2(N, D)
        th_d1, th_d2 = atan2_derivatives(N, D, sgn * ax1, sgn * b1, sgn * ax2, sgn * b2)
        u2 = kpt * (th_d - th) + kdt * (th_d1 - thd)
        if self.feedforward:
            u2 = u2 + th_d2
        dstate = jnp.stack([ex, ez]) if self.integral else ()
        return ControlOutput(jnp.stack([u1, u2]), dstate, ok)


def cascaded_controller(cfg: Config, gains: CascadedGains | None = None, *,
                        check: bool = True, **design_options: Any) -> CascadedController:
    """The cascaded controller for ``cfg``'s model and reference.

    Args:
        gains: explicit gains, or None to design them with :func:`design_cascaded`
            (``design_options``: integral, inner_factor, thrust, feedforward).
        check: verify that the closed loop linearised about hover is asymptotically stable
            (and, with ``cfg.control_period``, the sampled loop too); raises ValueError
            naming the offending eigenvalue.
    """
    if gains is None:
        gains = design_cascaded(cfg, **design_options)
    elif design_options:
        raise ConfigTypeError(f"give either gains or design options, not both: {design_options}")
    if not isinstance(gains, CascadedGains):
        raise ConfigTypeError(f"gains must be a CascadedGains, got {type(gains).__name__}")
    # NumPy leaves, typed as the JAX arrays they are inside the traced law
    ctrl = CascadedController(
        kx=cast(Array, np.array([gains.kp_x, gains.kd_x, gains.ki_x])),
        kz=cast(Array, np.array([gains.kp_z, gains.kd_z, gains.ki_z])),
        kt=cast(Array, np.array([gains.kp_theta, gains.kd_theta])),
        gravity=cast(Array, np.asarray(cfg.gravity)),
        reference=cfg.reference, integral=gains.integral, thrust=gains.thrust,
        feedforward=gains.feedforward, cos_min=math.cos(cfg.theta_limit), a_min=cfg.r1_min)
    if check:
        check_hover_stability(
            f"cascaded controller with {gains}", ctrl, cfg.gravity, ctrl.hover_state(),
            control_period=cfg.control_period,
            hint=" Choose gains whose outer and inner loops are Hurwitz (all > 0) and an inner "
                 "loop faster than the outer one, or use design_cascaded(cfg).")
    return ctrl
