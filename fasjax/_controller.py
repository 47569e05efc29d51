"""The FAS trajectory-tracking controller of Section 4, one function per equation.

Notation (``docs/paper-notes.md``): ``Delta = actual - reference``; the controller uses the nominal
model (d = 0) to compute the higher derivatives it needs, so no observer is involved.
``K_z = A^z + (rho2^2/4 eps) P_Lz^T`` and ``K_x = A^x + (rho1^2/4 eps) P_Lx^T`` are the
effective feedback rows (the compensator's part dropped when it is off, see ``_gains``).

Reference array layout: ``ref`` has shape (2, 5); ``ref[0, k]`` is the k-th derivative of x*,
``ref[1, k]`` that of z* (m/s^k). The one-equation functions are elementwise: their signals
are scalars, or arrays of one common (batch) shape, and so are their results.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple, Protocol, TypeAlias, cast, runtime_checkable

import jax
import jax.core
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._config import EQ19_VARIANTS, Config
from ._gains import FASGains, design
from ._math import _computed_once, sincos
from ._pytree import pytree_dataclass, static
from ._reference import reference_derivatives
from .errors import ConfigError

#: a short vector the law only indexes: an array, or a tuple of its components (the state's
#: six rows, the gains split into scalars, an error and its derivatives)
Components: TypeAlias = "Array | tuple[Array, ...]"


class ControlOutput(NamedTuple):
    """What a controller returns at one instant.

    Attributes:
        u: commanded inputs (u1 in m/s^2, u2 in rad/s^2), before any saturation: an array
            (2,), or from ``reverse_step`` also the pair ``(u1, u2)``.
        dstate: time derivative of the controller's own state (same pytree as its state).
        valid: False where the law is singular (the rollout then marks the trajectory failed).
    """

    u: Array | tuple[Array, Array]
    dstate: Any
    valid: Array


@runtime_checkable
class Controller(Protocol):
    """The interface every controller offers to the rollout, sweeps and tuner.

    A controller is a pytree. ``init`` gives its internal state (``()`` if it has none) and
    ``step`` its output and the state's time derivative; the rollout integrates that state
    with the plant (continuous time) or by Euler steps of the control period (sampled).

    Three optional hooks speed up ``Options(adjoint="stages")``: ``takes_rows = True`` says
    that ``step`` only indexes ``y[i]`` (it may receive the state's six rows unstacked);
    ``split_gains()`` returns the same controller with its gain vectors as tuples of scalars
    (for a law that only indexes them), whose cotangents then accumulate per trajectory; and
    ``reverse_step`` (the signature and values of ``step``; it may return the inputs as the
    pair ``(u1, u2)``, which spares the backward pass the padded copies that transposing a
    stacked pair makes) is what the adjoint's backward pass differentiates, so it may carry a
    hand-written reverse mode (``jax.custom_vjp``).
    """

    def init(self, y0: Array, t0: Array) -> Any: ...

    def step(self, cstate: Any, y: Array, t: Array, ref: Array) -> ControlOutput: ...


# --------------------------------------------------------------------------------------
# Subsystem I (z): eqs. (6), (7), (17)
# --------------------------------------------------------------------------------------

def r1_eq7(gravity: Array, z_ref: Array, ez: Components, Kz: Components) -> Array:
    """R1 = g + z*'' - K_z (Delta z, Delta z'), eq. (7), in m/s^2 (the vertical thrust demand).

    ``z_ref``: (5,) z* and its derivatives; ``ez``: (Delta z, Delta z'); ``Kz``: (2,).
    """
    return gravity + z_ref[2] - (Kz[0] * ez[0] + Kz[1] * ez[1])


def u1_eq6(R1: Array, cos_theta: Array) -> Array:
    """u1 = R1 / cos(theta), eq. (6): normalised total thrust in m/s^2."""
    return R1 / cos_theta


def r1_derivatives_eq17(gravity: Array, z_ref: Array, ez_dot: Array, R1: Array,
                        Kz: Components) -> tuple[Array, Array]:
    """(R1', R1''), eq. (17), from the nominal model: ``Delta z'' = R1 - g - z*''``,
    ``R1' = z*''' - K_z (Delta z', Delta z'')``, ``Delta z''' = R1' - z*'''``,
    ``R1'' = z*'''' - K_z (Delta z'', Delta z''')`` (m/s^3, m/s^4); ``z_ref`` (5,), ``Kz`` (2,)."""
    ez_ddot = R1 - gravity - z_ref[2]
    R1_dot = z_ref[3] - (Kz[0] * ez_dot + Kz[1] * ez_ddot)
    ez_dddot = R1_dot - z_ref[3]
    R1_ddot = z_ref[4] - (Kz[0] * ez_ddot + Kz[1] * ez_dddot)
    return R1_dot, R1_ddot


# --------------------------------------------------------------------------------------
# Subsystem II (x): eqs. (10)-(19)
# --------------------------------------------------------------------------------------

def u1_dot_eq14(R1: Array, R1_dot: Array, sin_t: Array, cos_t: Array,
                theta_dot: Array) -> Array:
    """u1' = (R1' cos(theta) + R1 theta' sin(theta)) / cos^2(theta), eq. (14), m/s^3."""
    return (R1_dot * cos_t + R1 * theta_dot * sin_t) / (cos_t * cos_t)


def x_ddot_eq10(u1: Array, sin_t: ArrayLike) -> Array:
    """Nominal x'' = u1 sin(theta), eq. (10) with d1 = 0 (m/s^2)."""
    return u1 * sin_t


def x_dddot_eq11(u1: Array, u1_dot: Array, sin_t: ArrayLike, cos_t: ArrayLike,
                 theta_dot: ArrayLike) -> Array:
    """Nominal x''' = u1' sin(theta) + u1 theta' cos(theta), eq. (11) with d1' = 0 (m/s^3)."""
    return u1_dot * sin_t + u1 * theta_dot * cos_t


def r2_eq13(u1: Array, u1_dot: Array, sin_t: Array, cos_t: Array, theta_dot: Array) -> Array:
    """R2 = 2 u1' theta' cos(theta) - theta'^2 u1 sin(theta), eq. (13), m/s^4."""
    return 2.0 * u1_dot * theta_dot * cos_t - theta_dot * theta_dot * u1 * sin_t


def u1_ddot_drift_eq15(R1: Array, R1_dot: Array, R1_ddot: Array, sin_t: Array, cos_t: Array,
                       theta_dot: Array) -> tuple[Array, Array]:
    """The two theta''-free parts (W1, W2) of u1'' in eq. (15)/(16), m/s^4:

    ``W1 = (R1'' cos + R1 theta'^2 cos)/cos^2``,
    ``W2 = 2 theta' sin (R1' cos + R1 theta' sin)/cos^3``,
    so that ``u1'' = W1 + W2 + R1 sin(theta) theta'' / cos^2(theta)``.
    """
    c2 = cos_t * cos_t
    W1 = (R1_ddot * cos_t + R1 * theta_dot * theta_dot * cos_t) / c2
    W2 = 2.0 * theta_dot * sin_t * (R1_dot * cos_t + R1 * theta_dot * sin_t) / (c2 * cos_t)
    return W1, W2


def u1_ddot_eq16(W1: Array, W2: Array, R1: Array, sin_t: Array, cos_t: Array,
                 theta_ddot: Array) -> Array:
    """u1'' = W1 + W2 + R1 sin(theta) theta''/cos^2(theta), eq. (16) with theta'' = u2 + d3."""
    return W1 + W2 + R1 * sin_t * theta_ddot / (cos_t * cos_t)


def u2_eq18_corrected(v: Array, R2: Array, W1: Array, W2: Array, R1: Array, sin_t: Array,
                      cos_t: Array) -> Array:
    """u2 from eq. (18) with eq. (19) corrected (rad/s^2).

    ``x'''' = sin(theta) u1'' + R2 + u2 u1 cos(theta)`` (eq. 12) with eq. (16) gives
    ``x'''' = sin(theta)(W1 + W2) + R2 + u2 R1/cos^2(theta)``; setting it to the designed
    ``v = x*'''' - K_x Delta x^(0~3)`` yields ``u2 = (v - R2 - sin(theta)(W1+W2)) cos^2/R1``.
    The denominator ``-R1 tan^2 - u1 cos`` of eq. (18) equals ``-R1/cos^2``.
    """
    return (v - R2 - sin_t * (W1 + W2)) * (cos_t * cos_t) / R1


def u2_eq18_19_printed(v: Array, R2: Array, W1: Array, W2: Array, R1: Array, u1: Array,
                       sin_t: Array, cos_t: Array) -> Array:
    """u2 = R3 / (-R1 tan^2(theta) - u1 cos(theta)), eqs. (18)-(19) exactly as printed.

    The printed R3 = R2 - v + W1 sin(theta) + W2 multiplies only W1 by sin(theta); the
    derivation needs sin(theta)(W1 + W2) (``docs/paper-notes.md`` item 2).
    """
    tan_t = sin_t / cos_t
    R3 = R2 - v + W1 * sin_t + W2
    return R3 / (-R1 * tan_t * tan_t - u1 * cos_t)


class FASTerms(NamedTuple):
    """Intermediate signals of the FAS law at one instant (SI units)."""

    R1: Array
    R1_dot: Array
    R1_ddot: Array
    u1: Array
    u1_dot: Array
    v: Array
    u2: Array
    valid: Array


class _LawPoint(NamedTuple):
    """Every intermediate of the FAS law at one instant (what its adjoint reads), SI units."""

    sin_t: Array
    cos_t: Array
    cos_s: Array  # cos(theta), 1 where the law is singular in cos
    ok_cos: Array
    ok_r1: Array
    R1_s: Array  # R1, 1 where |R1| <= r1_min
    #: Delta z and its first three derivatives on the nominal model
    ez: tuple[Array, Array, Array, Array]
    #: Delta x and its first three derivatives on the nominal model
    ex: tuple[Array, Array, Array, Array]
    R1: Array
    R1_dot: Array
    R1_ddot: Array
    u1: Array
    u1_dot: Array
    v: Array
    R2: Array
    W1: Array
    W2: Array


def _law_point(y: Components, ref: Array, Kx: Components, Kz: Components, gravity: Array,
               cos_min: float, r1_min: float) -> _LawPoint:
    """Eqs. (6), (7), (10)-(17) at state ``y`` (the six components, stacked or as a tuple):
    everything eq. (18) needs, with the singular denominators replaced by 1 (double
    ``where``)."""
    x, z, theta, x_dot, z_dot, theta_dot = (y[i] for i in range(6))
    x_ref, z_ref = ref[0], ref[1]
    sin_t, cos_t = sincos(theta)
    ez = (z - z_ref[0], z_dot - z_ref[1])
    R1 = r1_eq7(gravity, z_ref, ez, Kz)
    ok_cos = cos_t > cos_min
    ok_r1 = jnp.abs(R1) > r1_min
    cos_s = jnp.where(ok_cos, cos_t, 1.0)
    R1_s = jnp.where(ok_r1, R1, 1.0)
    u1 = u1_eq6(R1, cos_s)
    R1_dot, R1_ddot = r1_derivatives_eq17(gravity, z_ref, ez[1], R1, Kz)
    u1_dot = u1_dot_eq14(R1, R1_dot, sin_t, cos_s, theta_dot)
    ex = (x - x_ref[0], x_dot - x_ref[1], x_ddot_eq10(u1, sin_t) - x_ref[2],
          x_dddot_eq11(u1, u1_dot, sin_t, cos_s, theta_dot) - x_ref[3])
    v = x_ref[4] - (Kx[0] * ex[0] + Kx[1] * ex[1] + Kx[2] * ex[2] + Kx[3] * ex[3])
    R2 = r2_eq13(u1, u1_dot, sin_t, cos_s, theta_dot)
    W1, W2 = u1_ddot_drift_eq15(R1, R1_dot, R1_ddot, sin_t, cos_s, theta_dot)
    # the second and third derivatives of Delta z as eq. (17) forms them
    ez = ez + (R1 - gravity - z_ref[2], R1_dot - z_ref[3])
    return _LawPoint(sin_t, cos_t, cos_s, ok_cos, ok_r1, R1_s, ez, ex, R1, R1_dot, R1_ddot,
                     u1, u1_dot, v, R2, W1, W2)


def fas_law(y: Array, ref: Array, Kx: Array, Kz: Array, gravity: Array, *,
            eq19: str = "corrected", cos_min: float = 0.0, r1_min: float = 0.0) -> FASTerms:
    """Evaluate the FAS control law (eqs. 6, 7, 13-18) at state ``y`` (6,) and reference
    ``ref`` (2, 5), with the feedback rows ``Kx`` (4,) and ``Kz`` (2,).

    Where the law is singular (cos(theta) <= cos_min or |R1| <= r1_min) ``valid`` is False and
    the divisions use a harmless denominator, so values and gradients stay finite
    (the double-``where`` pattern).
    """
    p = _law_point(y, ref, Kx, Kz, gravity, cos_min, r1_min)
    if eq19 == "corrected":
        u2 = u2_eq18_corrected(p.v, p.R2, p.W1, p.W2, p.R1_s, p.sin_t, p.cos_s)
    elif eq19 == "printed":
        u1_s = u1_eq6(p.R1_s, p.cos_s)
        u2 = u2_eq18_19_printed(p.v, p.R2, p.W1, p.W2, p.R1_s, u1_s, p.sin_t, p.cos_s)
    else:
        raise ConfigError(f"eq19 must be one of {EQ19_VARIANTS}, got {eq19!r}")
    return FASTerms(p.R1, p.R1_dot, p.R1_ddot, p.u1, p.u1_dot, p.v, u2, p.ok_cos & p.ok_r1)


# --------------------------------------------------------------------------------------
# The corrected law's inputs with a hand-written reverse mode (for adjoint="stages")
# --------------------------------------------------------------------------------------

@functools.partial(jax.custom_vjp, nondiff_argnums=(5, 6))
def fas_inputs(y: Components, ref: Array, Kx: Components, Kz: Components, gravity: Array,
               cos_min: float = 0.0, r1_min: float = 0.0) -> tuple[Array, Array]:
    """(u1, u2) of the corrected FAS law (eqs. 6, 7, 13-18, eq. 19 corrected): the values of
    :func:`fas_law`, with the adjoint of those equations written out by hand as its reverse
    mode (a ``jax.custom_vjp``: reverse mode only, ``jax.jvp`` raises).

    ``y`` may be the six state components stacked (6,) or as a tuple, and ``Kx``, ``Kz``
    arrays (4,), (2,) or tuples of scalars; their cotangents come back in the same form.
    ``ref`` is (2, 5).

    Why by hand: JAX's reverse mode of the law is exact, but XLA's CPU compiler fuses each of
    the twelve cotangent rows (state and gains) into its own loop, each recomputing the shared
    part of the backward sweep. Here the sweep multiplies by the reciprocals of cos(theta) and
    R1, and the cotangents that most rows read (of eq. 18's numerator, of eq. 14's numerator
    and of R1) are divided by one so that XLA computes them once (``_computed_once``).
    ``adjoint="stages"`` calls it through :meth:`FASController.reverse_step`.
    """
    p = _law_point(y, ref, Kx, Kz, gravity, cos_min, r1_min)
    return p.u1, u2_eq18_corrected(p.v, p.R2, p.W1, p.W2, p.R1_s, p.sin_t, p.cos_s)


def _fas_inputs_fwd(y: Components, ref: Array, Kx: Components, Kz: Components,
                    gravity: Array, cos_min: float, r1_min: float
                    ) -> tuple[tuple[Array, Array], tuple]:
    return fas_inputs(y, ref, Kx, Kz, gravity, cos_min, r1_min), (y, ref, Kx, Kz, gravity)


def _fas_inputs_bwd(cos_min: float, r1_min: float, res: tuple, ct: tuple) -> tuple:
    """The adjoint of eqs. (6), (7), (10)-(18): cotangents of (u1, u2) -> cotangents of the
    state, the reference, the gains and the nominal g. The law's intermediates are recomputed
    here (by the same equation functions), not stored."""
    y, ref, Kx, Kz, gravity = res
    l_u1, l_u2 = ct
    p = _law_point(y, ref, Kx, Kz, gravity, cos_min, r1_min)
    S, C, Cs, thd = p.sin_t, p.cos_t, p.cos_s, y[5]
    R1, R1d, u1, u1d = p.R1, p.R1_dot, p.u1, p.u1_dot
    kx = tuple(Kx[i] for i in range(4))
    kz = tuple(Kz[i] for i in range(2))
    iC = 1.0 / Cs
    iR = 1.0 / p.R1_s
    u2 = u2_eq18_corrected(p.v, p.R2, p.W1, p.W2, p.R1_s, S, Cs)
    # eq. (18): u2 = P cos^2 / R1 with P = v - R2 - sin (W1 + W2)
    l_P = _computed_once(l_u2 * Cs * Cs * iR, l_u2)
    l_Cs = 2.0 * l_u2 * u2 * iC
    l_R1 = jnp.where(p.ok_r1, -l_u2 * u2 * iR, 0.0)
    l_S = -l_P * (p.W1 + p.W2)
    l_W = -l_P * S  # the cotangent of W1 and of W2
    # v = x*'''' - K_x Delta x (the x-channel's designed fourth derivative)
    d_kx = tuple(-l_P * e for e in p.ex)
    l_ex = tuple(-l_P * k for k in kx)
    # Delta x'' = u1 sin (eq. 10), Delta x''' = u1' sin + u1 theta' cos (eq. 11), and
    # R2 = 2 u1' theta' cos - theta'^2 u1 sin (eq. 13), whose cotangent is -l_P
    l_u1 = l_u1 + l_ex[2] * S + l_ex[3] * thd * Cs + l_P * thd * thd * S
    l_S = l_S + l_ex[2] * u1 + l_ex[3] * u1d + l_P * thd * thd * u1
    l_u1d = l_ex[3] * S - l_P * 2.0 * thd * Cs
    l_thd = l_ex[3] * u1 * Cs - l_P * (2.0 * u1d * Cs - 2.0 * thd * u1 * S)
    l_Cs = l_Cs + l_ex[3] * u1 * thd - l_P * 2.0 * u1d * thd
    # eq. (15): W1 = (R1'' + R1 theta'^2) / cos and W2 = 2 theta' sin N / cos^3, where
    # N = R1' cos + R1 theta' sin is eq. (14)'s numerator (u1' = N / cos^2)
    N = R1d * Cs + R1 * thd * S
    c3 = 2.0 * iC * iC * iC
    l_R1dd = l_W * iC
    l_R1 = l_R1 + l_W * thd * thd * iC
    l_thd = l_thd + l_W * (2.0 * R1 * thd * iC + S * N * c3)
    l_S = l_S + l_W * thd * N * c3
    l_N = _computed_once(l_W * thd * S * c3 + l_u1d * iC * iC, l_W)
    l_Cs = l_Cs - (l_W * (p.W1 + 3.0 * p.W2) + 2.0 * l_u1d * u1d) * iC
    l_R1d = l_N * Cs
    l_Cs = l_Cs + l_N * R1d - l_u1 * u1 * iC
    l_R1 = l_R1 + l_N * thd * S + l_u1 * iC  # with u1 = R1 / cos (eq. 6)
    l_thd = l_thd + l_N * R1 * S
    l_S = l_S + l_N * R1 * thd
    # eq. (17) backwards: R1'' = z*'''' - K_z (Dz'', Dz'''), Dz''' = R1' - z*''',
    # R1' = z*''' - K_z (Dz', Dz''), Dz'' = R1 - g - z*'', then eq. (7): R1 = g + z*'' - K_z Dz
    ez0, ez1, ez2, ez3 = p.ez
    l_ez3 = -l_R1dd * kz[1]
    l_R1d = l_R1d + l_ez3
    l_ez2 = -l_R1dd * kz[0] - l_R1d * kz[1]
    l_R1 = _computed_once(l_R1 + l_ez2, l_R1)
    l_ez1 = -l_R1d * kz[0] - l_R1 * kz[1]
    l_ez0 = -l_R1 * kz[0]
    d_kz = (-(l_R1dd * ez2 + l_R1d * ez1 + l_R1 * ez0),
            -(l_R1dd * ez3 + l_R1d * ez2 + l_R1 * ez1))
    l_C = jnp.where(p.ok_cos, l_Cs, 0.0)
    l_y = (l_ex[0], l_ez0, l_S * C - l_C * S, l_ex[1], l_ez1, l_thd)
    l_g = l_R1 - l_ez2  # g and z*'' enter R1 with +1 and Dz'' with -1
    l_ref = jnp.stack([jnp.stack([-l_ex[0], -l_ex[1], -l_ex[2], -l_ex[3], l_P]),
                       jnp.stack([-l_ez0, -l_ez1, l_g, l_R1d - l_ez3, l_R1dd])])
    return (_like(l_y, y), l_ref.astype(jnp.result_type(ref)), _like(d_kx, Kx),
            _like(d_kz, Kz),
            jnp.reshape(l_g, jnp.shape(gravity)).astype(jnp.result_type(gravity)))


def _like(rows: tuple, template: Any) -> Any:
    """``rows`` as a tuple if ``template`` is one, else stacked."""
    return tuple(rows) if isinstance(template, tuple) else jnp.stack(rows)


fas_inputs.defvjp(_fas_inputs_fwd, _fas_inputs_bwd)


@pytree_dataclass
class FASController:
    """The robust FAS controller as a pytree (gains are leaves, so it is differentiable).

    Attributes:
        Kx: effective x-channel feedback row (4,), see :func:`fasjax.design_gains`.
        Kz: effective z-channel feedback row (2,).
        gravity: the controller's nominal g in m/s^2.
        reference: the reference it tracks (used only by the stand-alone ``__call__``).
        eq19: "corrected" (default) or "printed".
        cos_min, r1_min: singularity thresholds on cos(theta) and |R1| (m/s^2).
    """

    Kx: Array
    Kz: Array
    gravity: Array
    reference: Any
    eq19: str = static(default="corrected")
    #: ``step`` only indexes ``y[i]``: the rollout may pass the state's six rows unstacked
    takes_rows = True
    cos_min: float = static(default=0.0)
    r1_min: float = static(default=0.0)

    def split_gains(self) -> FASController:
        """The same law with Kx, Kz as tuples of scalars (the law only indexes them):
        ``adjoint="stages"`` then accumulates their cotangents per trajectory."""
        return dataclasses.replace(self, Kx=tuple(self.Kx[i] for i in range(4)),
                                   Kz=tuple(self.Kz[i] for i in range(2)))

    def init(self, y0: Array, t0: Array) -> tuple:
        """The FAS law is static: it has no internal state."""
        return ()

    def reverse_step(self, cstate: tuple, y: Array, t: Array, ref: Array) -> ControlOutput:
        """:meth:`step` with the law's adjoint written by hand (:func:`fas_inputs`) and the
        inputs as the pair (u1, u2): what ``adjoint="stages"`` differentiates in its backward
        pass (reverse mode only). The printed eq. (19) variant falls back to :meth:`step`."""
        if self.eq19 != "corrected":
            return self.step(cstate, y, t, ref)
        # ``jax.custom_vjp``'s untyped constructor hides the wrapped function's return type
        u1, u2 = cast("tuple[Array, Array]",
                      fas_inputs(y, ref, self.Kx, self.Kz, self.gravity, self.cos_min,
                                 self.r1_min))
        valid = fas_law(y, ref, self.Kx, self.Kz, self.gravity, cos_min=self.cos_min,
                        r1_min=self.r1_min).valid
        return ControlOutput((u1, u2), (), valid)

    def step(self, cstate: tuple, y: Array, t: Array, ref: Array) -> ControlOutput:
        """Inputs (u1, u2), stacked (2,), for measured state ``y`` (6,) at time ``t`` (s) and
        reference ``ref`` (2, 5)."""
        terms = fas_law(y, ref, self.Kx, self.Kz, self.gravity, eq19=self.eq19,
                        cos_min=self.cos_min, r1_min=self.r1_min)
        return ControlOutput(jnp.stack([terms.u1, terms.u2]), (), terms.valid)

    def terms(self, y: Array, t: Array) -> FASTerms:
        """All intermediate signals (R1, R1', R1'', u1, u1', v, u2), scalars, at state ``y``
    (6,) and time ``t`` (s)."""
        ref = reference_derivatives(self.reference, t).astype(jnp.result_type(y))
        return fas_law(jnp.asarray(y), ref, self.Kx, self.Kz, self.gravity, eq19=self.eq19,
                       cos_min=self.cos_min, r1_min=self.r1_min)

    def __call__(self, state: Any, t: Any) -> Any:
        """Stand-alone control law ``(state[6], t) -> [u1, u2]`` (shape (2,); batched under
        ``vmap``).

        Works under ``jit``/``vmap``/``grad``; given NumPy input it returns a NumPy array.
        """
        if isinstance(state, np.ndarray | float | int | list | tuple) and not isinstance(
                t, jax.core.Tracer):
            out = _call_jit(self, jnp.asarray(state), jnp.asarray(t))
            return np.asarray(out)
        return _call(self, jnp.asarray(state), jnp.asarray(t))


def _call(ctrl: FASController, state: Array, t: Array) -> Array:
    ref = reference_derivatives(ctrl.reference, t.astype(state.dtype)).astype(state.dtype)
    return cast(Array, ctrl.step((), state, t, ref).u)  # ``step`` stacks (u1, u2)


_call_jit = jax.jit(_call)


def controller_from_gains(cfg: Config, gains: FASGains) -> FASController:
    """The FAS controller for ``cfg``'s model and reference with the designed ``gains``."""
    # NumPy leaves: building a controller does not start JAX (the traced law sees arrays)
    return FASController(Kx=gains.x.K, Kz=gains.z.K,
                         gravity=cast(Array, np.asarray(cfg.gravity)),
                         reference=cfg.reference, eq19=cfg.eq19,
                         cos_min=math.cos(cfg.theta_limit), r1_min=cfg.r1_min)


def make_controller(cfg: Config) -> FASController:
    """The FAS controller of ``cfg``: callable as ``ctrl(state[6], t) -> [u1, u2]``."""
    return controller_from_gains(cfg, design(cfg))
