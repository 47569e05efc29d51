"""The FAS law with its input derivatives and lumped disturbances estimated by extended state
observers: the observer-based design the paper contrasts itself with (its ref. [3]).

Same structure as :func:`fasjax.fas_law` (eqs. 6, 7, 13-18, one core function per equation),
with three changes:

* **Input derivatives** (``derivatives``): "u1": a tracking-differentiator chain on the
  commanded u1 estimates ``(u1', u1'')``, and eq. (12) is solved for theta'' with that estimate
  (:func:`theta_ddot_eq12`); "r1": the chain runs on R1 and estimates ``(R1', R1'')``, which
  replace eq. (17) in eqs. (14)-(18); "model": eq. (17) as in the FAS law.
* **Lumped disturbances**, one ESO per channel, driven by the measured velocity (one
  differentiation fewer than from the position, so less noise) and the law's own prediction:
  z: ``z'' = u1 cos(theta) - g + sigma_z`` (order 2: z', sigma_z = d2); x: ``x'''' = b_x +
  sigma_x`` (order 4: x', x'', x''', sigma_x), where ``b_x`` is the x'''' the law predicts
  from eq. (12) (or (16)) and sigma_x lumps d1'', the d3 term of eq. (21) and every model or
  estimation error. The law uses them: ``R1 = (eq. 7) - sigma_z``, ``Delta x'', Delta x'''``
  from the x-ESO (so d1 and d1' enter, unlike the model-based FAS law,
  ``docs/paper-notes.md`` item 6), and the designed ``v`` minus ``sigma_x``.
* **No compensator by default**: the observers take the robust term's place, so the FAS rows
  are the Lemma 2 gains A (``use_compensator=True`` keeps the compensated rows K).

With ``derivatives="model"`` and ``estimate_disturbance=False`` the law is exactly the FAS law.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple, cast

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._config import Config
from .._controller import (
    ControlOutput,
    r1_derivatives_eq17,
    r1_eq7,
    r2_eq13,
    u1_ddot_drift_eq15,
    u1_dot_eq14,
    u1_eq6,
    u2_eq18_corrected,
    x_dddot_eq11,
    x_ddot_eq10,
)
from .._gains import FASGains, design
from .._pytree import pytree_dataclass, static
from .._reference import reference_derivatives
from ..errors import ConfigError, ConfigTypeError
from ._linearise import check_hover_stability
from ._observer import bandwidth_gains, check_bandwidth, eso

DERIVATIVE_SOURCES: tuple[str, ...] = ("u1", "r1", "model")
#: default bandwidths (rad/s): 40x the printed design's fastest pole (2.5 rad/s), 4x the
#: stated one's (25 rad/s); the derivative chain twice as fast
DEFAULT_BANDWIDTH = 100.0
DEFAULT_DERIVATIVE_BANDWIDTH = 200.0


def theta_ddot_eq12(v: Array, R2: Array, u1_ddot: Array, R1: Array, sin_t: Array) -> Array:
    """Eq. (12) solved for the pitch acceleration with u1'' given (rad/s^2), elementwise.

    ``x'''' = sin(theta) u1'' + R2 + theta'' u1 cos(theta)`` (d = 0) set to ``v``, with
    ``u1 cos(theta) = R1`` (eq. 6): ``theta'' = (v - R2 - sin(theta) u1'') / R1``. Unlike eq.
    (18), u1'' is not expanded by eq. (16): its theta'' part is whatever the estimate holds.
    """
    return (v - R2 - sin_t * u1_ddot) / R1


@dataclasses.dataclass(frozen=True)
class EsoFasParams:
    """Settings of the ESO-based FAS controller.

    Attributes:
        bandwidth: disturbance-observer bandwidth (rad/s; every pole of the x and z ESOs).
        derivative_bandwidth: bandwidth of the input-derivative chain (rad/s).
        derivatives: "u1", "r1" or "model" (see the module docstring).
        estimate_disturbance: use the disturbance ESOs (False: the model-based FAS law).
        use_compensator: keep the robust compensator in the FAS rows (default: plain A).
    """

    bandwidth: float = DEFAULT_BANDWIDTH
    derivative_bandwidth: float = DEFAULT_DERIVATIVE_BANDWIDTH
    derivatives: str = "u1"
    estimate_disturbance: bool = True
    use_compensator: bool = False

    def __post_init__(self) -> None:
        for name in ("bandwidth", "derivative_bandwidth"):
            object.__setattr__(self, name, check_bandwidth(name, getattr(self, name)))
        if self.derivatives not in DERIVATIVE_SOURCES:
            raise ConfigError(f"derivatives must be one of {DERIVATIVE_SOURCES}, got "
                              f"{self.derivatives!r}")
        for name in ("estimate_disturbance", "use_compensator"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigTypeError(f"{name} must be True or False, got {getattr(self, name)!r}")

    def replace(self, **changes: Any) -> EsoFasParams:
        """A validated copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)


class EsoState(NamedTuple):
    """Observer states. x: (x', x'', x''', sigma_x) in m/s .. m/s^3, m/s^4. z: (z', sigma_z)
    in m/s, m/s^2. chain: (s, s', s'') with s = u1 or R1 (m/s^2 .. m/s^4); (0,) for "model"."""

    x: Array
    z: Array
    chain: Array


@pytree_dataclass
class EsoFasController:
    """The ESO-based FAS controller as a pytree (build it with :func:`eso_fas_controller`).

    Attributes:
        Kx, Kz: FAS feedback rows (4,), (2,). gravity: nominal g (m/s^2).
        reference: the reference (``init`` evaluates it at t0).
        l_x, l_z, l_chain: ESO gains (4,), (2,), (3,).
        derivatives, estimate_disturbance: see :class:`EsoFasParams`.
        cos_min, r1_min: singularity thresholds, as for :class:`fasjax.FASController`.
    """

    Kx: Array
    Kz: Array
    gravity: Array
    reference: Any
    l_x: Array
    l_z: Array
    l_chain: Array
    derivatives: str = static(default="u1")
    estimate_disturbance: bool = static(default=True)
    cos_min: float = static(default=0.0)
    r1_min: float = static(default=0.0)

    def init(self, y0: Array, t0: Array) -> EsoState:
        """Velocities from the measurement ``y0`` (6,), x'' and x''' from the nominal model
        with u1' = 0, zero disturbance estimates, the chain at the law's u1 (or R1) with zero
        rates: x (4,), z (2,), chain (3,) or (0,)."""
        dtype = jnp.result_type(y0)
        zr = reference_derivatives(self.reference, jnp.asarray(t0, dtype)).astype(dtype)[1]
        R1 = r1_eq7(self.gravity, zr, (y0[1] - zr[0], y0[4] - zr[1]), self.Kz)
        sin_t, cos_t = jnp.sin(y0[2]), jnp.cos(y0[2])
        cos_s = jnp.where(cos_t > self.cos_min, cos_t, 1.0)
        u1 = u1_eq6(R1, cos_s)
        zero = jnp.zeros((), dtype)
        x = jnp.stack([y0[3], x_ddot_eq10(u1, sin_t),
                       x_dddot_eq11(u1, zero, sin_t, cos_s, y0[5]), zero])
        chain = jnp.zeros(0, dtype) if self.derivatives == "model" else jnp.stack(
            [u1 if self.derivatives == "u1" else R1, zero, zero])
        return EsoState(x=x, z=jnp.stack([y0[4], zero]), chain=chain)

    def hover_state(self) -> EsoState:
        """Observer states at hover on a zero reference (u1 = R1 = g), as NumPy arrays
        (typed as the JAX arrays they become once traced): x (4,), z (2,), chain (3,) or
        (0,)."""
        chain = np.zeros(0) if self.derivatives == "model" else \
            np.array([float(self.gravity), 0.0, 0.0])
        return EsoState(x=cast(Array, np.zeros(4)), z=cast(Array, np.zeros(2)),
                        chain=cast(Array, chain))

    def estimates(self, cstate: EsoState) -> dict[str, Array]:
        """The observers' estimates by name (SI units), each a scalar per trajectory."""
        out = {"x_ddot": cstate.x[1], "x_dddot": cstate.x[2], "sigma_x": cstate.x[3],
               "sigma_z": cstate.z[1]}
        if self.derivatives != "model":
            s = "u1" if self.derivatives == "u1" else "R1"
            out.update({s: cstate.chain[0], f"{s}_dot": cstate.chain[1],
                        f"{s}_ddot": cstate.chain[2]})
        return out

    def step(self, cstate: EsoState, y: Array, t: Array, ref: Array) -> ControlOutput:
        """Inputs (u1 m/s^2, u2 rad/s^2), stacked (2,), and the observers' rates at measured
        state ``y`` (6,), time ``t`` and reference ``ref`` (2, 5)."""
        x, z, th, xd, zd, thd = (y[i] for i in range(6))
        xr, zr = ref[0], ref[1]
        g = self.gravity
        sin_t, cos_t = jnp.sin(th), jnp.cos(th)
        on = self.estimate_disturbance
        sigma_z = cstate.z[1] if on else jnp.zeros_like(z)
        ez = (z - zr[0], zd - zr[1])
        R1 = r1_eq7(g, zr, ez, self.Kz) - sigma_z
        ok_cos = cos_t > self.cos_min
        ok_r1 = jnp.abs(R1) > self.r1_min
        cos_s = jnp.where(ok_cos, cos_t, 1.0)
        R1_s = jnp.where(ok_r1, R1, 1.0)
        u1 = u1_eq6(R1, cos_s)
        if self.derivatives == "u1":
            u1_dot, u1_ddot = cstate.chain[1], cstate.chain[2]
        else:
            if self.derivatives == "r1":
                R1_dot, R1_ddot = cstate.chain[1], cstate.chain[2]
            else:  # eq. (17) on the model, the compensated sigma_z held constant
                R1_dot, R1_ddot = r1_derivatives_eq17(g, zr, ez[1], R1 + sigma_z, self.Kz)
            u1_dot = u1_dot_eq14(R1, R1_dot, sin_t, cos_s, thd)
        if on:
            x_dd, x_ddd, sigma_x = cstate.x[1], cstate.x[2], cstate.x[3]
        else:
            x_dd = x_ddot_eq10(u1, sin_t)
            x_ddd = x_dddot_eq11(u1, u1_dot, sin_t, cos_s, thd)
            sigma_x = jnp.zeros_like(x)
        Kx = self.Kx
        ex = (x - xr[0], xd - xr[1], x_dd - xr[2], x_ddd - xr[3])
        v = xr[4] - (Kx[0] * ex[0] + Kx[1] * ex[1] + Kx[2] * ex[2] + Kx[3] * ex[3]) - sigma_x
        R2 = r2_eq13(u1, u1_dot, sin_t, cos_s, thd)
        if self.derivatives == "u1":
            u2 = theta_ddot_eq12(v, R2, u1_ddot, R1_s, sin_t)
            b_x = sin_t * u1_ddot + R2 + u2 * R1  # eq. (12) with d = 0: x'''' the law expects
        else:
            W1, W2 = u1_ddot_drift_eq15(R1, R1_dot, R1_ddot, sin_t, cos_s, thd)
            u2 = u2_eq18_corrected(v, R2, W1, W2, R1_s, sin_t, cos_s)
            b_x = sin_t * (W1 + W2) + R2 + u2 * R1 / (cos_s * cos_s)  # eqs. (12) + (16)
        dstate = EsoState(
            x=eso(cstate.x, xd, b_x, self.l_x),
            z=eso(cstate.z, zd, u1 * cos_t - g, self.l_z),
            chain=(cstate.chain if self.derivatives == "model" else
                   eso(cstate.chain, u1 if self.derivatives == "u1" else R1, 0.0,
                       self.l_chain)))
        return ControlOutput(jnp.stack([u1, u2]), dstate, ok_cos & ok_r1)


def eso_fas_controller(cfg: Config, params: EsoFasParams | None = None, *,
                       gains: FASGains | None = None, check: bool = True,
                       **options: Any) -> EsoFasController:
    """The ESO-based FAS controller for ``cfg``'s model, reference and FAS design.

    Args:
        params: an :class:`EsoFasParams`, or None to build one from ``options`` (bandwidth,
            derivative_bandwidth, derivatives, estimate_disturbance, use_compensator).
        gains: FAS gains (default: :func:`fasjax.design` of ``cfg``, with the compensator
            only when ``use_compensator``); rows A, or K with the compensator.
        check: verify that the closed loop linearised about hover is asymptotically stable
            (and, with ``cfg.control_period``, the sampled loop); raises ValueError naming the
            offending eigenvalue.
    """
    if params is None:
        params = EsoFasParams(**options)
    elif options:
        raise ConfigTypeError(f"give either params or options, not both: {options}")
    if not isinstance(params, EsoFasParams):
        raise ConfigTypeError(f"params must be an EsoFasParams, got {type(params).__name__}")
    if gains is None:
        gains = design(cfg.replace(robust=params.use_compensator))
    Kx, Kz = (gains.x.K, gains.z.K) if params.use_compensator else (gains.x.A, gains.z.A)
    # NumPy leaves, typed as the JAX arrays they are inside the traced law
    ctrl = EsoFasController(
        Kx=cast(Array, np.asarray(Kx, float)), Kz=cast(Array, np.asarray(Kz, float)),
        gravity=cast(Array, np.asarray(cfg.gravity)), reference=cfg.reference,
        l_x=cast(Array, bandwidth_gains(params.bandwidth, 4)),
        l_z=cast(Array, bandwidth_gains(params.bandwidth, 2)),
        l_chain=cast(Array, bandwidth_gains(params.derivative_bandwidth, 3)),
        derivatives=params.derivatives, estimate_disturbance=params.estimate_disturbance,
        cos_min=math.cos(cfg.theta_limit), r1_min=cfg.r1_min)
    if check:
        check_hover_stability(
            f"ESO-FAS controller ({params})", ctrl, cfg.gravity, ctrl.hover_state(),
            control_period=cfg.control_period,
            hint=" Check the FAS rows (Kx, Kz must give Hurwitz polynomials) and, when sampled, "
                 "keep the observer bandwidths well below 1/control_period.")
    return ctrl
