"""The tuned parameters: an unconstrained vector that maps onto gains satisfying Condition 1.

The optimiser moves a flat real vector ``theta``; :class:`PoleMap` turns it into the F
eigenvalues of both subsystems, eps and mu such that, at every iterate,

* Condition 1 holds by construction: with ``g > 0`` the gap function (``softplus`` or
  ``exp``) and ``s_k`` the starting gaps (so that every parameter starts at the same scale),
  the real parts are ``r_1 = -mu/2 - margin - s_1 g(w_1)`` and
  ``r_k = r_{k-1} - min_gap - s_k g(w_k)``: strictly left of the line Re = -mu/2;
* the eigenvalues are distinct (Lemma 2's V of eq. 24 stays invertible): successive real parts
  differ by more than ``min_gap``, and a complex pair ``r +- i omega`` has
  ``omega = min_gap/2 + s g(v) > 0``;
* eps = exp(log eps) > 0 and, when tuned, mu = exp(log mu) > 0.

Units: eigenvalues, margin, min_gap and mu in 1/s; eps in the units of V (see Theorem 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from fasjax._simulate import _finite_positive  # the same check and message as the core
from fasjax.errors import SpecError

FORMS: tuple[str, ...] = ("real", "complex")
GAP_MAPS: tuple[str, ...] = ("softplus", "log")


def _gap(w: Array, kind: str) -> Array:
    return jnp.exp(w) if kind == "log" else jnp.logaddexp(w, 0.0)


def _gap_inverse(y: float, kind: str) -> float:
    return math.log(y) if kind == "log" else math.log(math.expm1(y))


def _unit_gap(kind: str) -> float:
    """The parameter value whose gap equals its scale (every parameter starts there)."""
    return _gap_inverse(1.0, kind)


@dataclasses.dataclass(frozen=True)
class PoleMap:
    """Static description of the parameter vector (hashable: usable as a jit static arg).

    Attributes:
        x_form, z_form: "real" (x: 4 real eigenvalues, z: 2) or "complex" (x: two conjugate
            pairs, z: one pair).
        gap_map: "softplus" or "log" (the gap function g).
        margin: 1/s kept between the rightmost real part and Condition 1's line -mu/2.
        min_gap: 1/s, the least separation of the real parts (and 2 x the least |Im|).
        tune_epsilon: eps is a parameter (else fixed at ``epsilon``).
        tune_mu: mu is a parameter (else fixed at ``mu``).
        epsilon, mu: the fixed values (or, when tuned, ignored after :meth:`init`).
        x_scale, z_scale: the starting gaps s_k (set by :meth:`from_start`).
    """

    x_form: str = "real"
    z_form: str = "real"
    gap_map: str = "softplus"
    margin: float = 0.05
    min_gap: float = 0.05
    tune_epsilon: bool = True
    tune_mu: bool = False
    epsilon: float = 1e-5
    mu: float = 1.0
    x_scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    z_scale: tuple[float, ...] = (1.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("x_form", "z_form"):
            if getattr(self, name) not in FORMS:
                raise SpecError(f"{name} must be one of {FORMS}, got {getattr(self, name)!r}")
        if self.gap_map not in GAP_MAPS:
            raise SpecError(f"gap_map must be one of {GAP_MAPS}, got {self.gap_map!r}")
        for name in ("margin", "min_gap", "epsilon", "mu"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise SpecError(f"{name} must be a finite number > 0, got {v!r}")

    # ---- layout --------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """One name per entry of theta."""
        out: list[str] = []
        for ch, form, n in (("x", self.x_form, 4), ("z", self.z_form, 2)):
            if form == "real":
                out += [f"{ch}.gap{k + 1}" for k in range(n)]
            else:
                out += [f"{ch}.gap{k + 1}" for k in range(n // 2)]
                out += [f"{ch}.imag{k + 1}" for k in range(n // 2)]
        if self.tune_epsilon:
            out.append("log_eps")
        if self.tune_mu:
            out.append("log_mu")
        return tuple(out)

    @property
    def size(self) -> int:
        return len(self.names)

    # ---- theta -> (poles, eps, mu), traceable ----------------------------------------------
    def _mu(self, theta: Array) -> Array:
        return jnp.exp(theta[-1]) if self.tune_mu else jnp.asarray(self.mu, theta.dtype)

    def _channel(self, w: Array, form: str, scale: tuple[float, ...], mu: Array) -> Array:
        s = jnp.asarray(scale, w.dtype)
        n_real = w.shape[0] if form == "real" else w.shape[0] // 2
        gaps = s[:n_real] * _gap(w[:n_real], self.gap_map)
        steps = gaps + jnp.asarray([0.0] + [self.min_gap] * (n_real - 1), w.dtype)
        re = -0.5 * mu - self.margin - jnp.cumsum(steps)
        if form == "real":
            return re
        im = 0.5 * self.min_gap + s[n_real:] * _gap(w[n_real:], self.gap_map)
        upper = jax.lax.complex(re, im)
        return jnp.stack([upper, jnp.conj(upper)], axis=1).reshape(-1)

    def unpack(self, theta: Array) -> tuple[Array, Array, Array, Array]:
        """``(x_poles (4,), z_poles (2,), eps, mu)``; poles are complex for a complex form."""
        theta = jnp.asarray(theta)
        mu = self._mu(theta)
        xp = self._channel(theta[0:4], self.x_form, self.x_scale, mu)
        zp = self._channel(theta[4:6], self.z_form, self.z_scale, mu)
        eps = jnp.exp(theta[6]) if self.tune_epsilon else jnp.asarray(self.epsilon, theta.dtype)
        return xp, zp, eps, mu

    def values(self, theta: Any) -> dict[str, Any]:
        """Concrete ``x_poles``, ``z_poles`` (tuples), ``epsilon``, ``mu`` (floats) for
        :meth:`fasjax.Config.replace` and :func:`fasjax.save_gains`."""
        with jax.enable_x64(True):
            xp, zp, eps, mu = self.unpack(jnp.asarray(np.asarray(theta, dtype=np.float64)))
            xp, zp, eps, mu = (np.asarray(a) for a in (xp, zp, eps, mu))
        return {"x_poles": _as_tuple(xp), "z_poles": _as_tuple(zp), "epsilon": float(eps),
                "mu": float(mu)}

    # ---- starting point -----------------------------------------------------------------
    @classmethod
    def from_start(cls, x_poles: Sequence[Any], z_poles: Sequence[Any], epsilon: float,
                   mu: float, **settings: Any) -> tuple[PoleMap, np.ndarray]:
        """The map whose scales are the starting gaps, and theta0 reproducing the start.

        Raises ValueError (naming the parameter) if the start is outside the feasible set:
        Condition 1 with ``margin``, real parts separated by more than ``min_gap``, complex
        poles in conjugate pairs with |Im| > min_gap/2, eps > 0, mu > 0.
        """
        probe = cls(epsilon=_finite_positive("epsilon", epsilon),
                    mu=_finite_positive("mu", mu), **settings)
        xs, wx = probe._start_channel("x_poles", x_poles, probe.x_form, 4, mu)
        zs, wz = probe._start_channel("z_poles", z_poles, probe.z_form, 2, mu)
        pm = dataclasses.replace(probe, x_scale=xs, z_scale=zs)
        theta = list(wx) + list(wz)
        if pm.tune_epsilon:
            theta.append(math.log(epsilon))
        if pm.tune_mu:
            theta.append(math.log(mu))
        return pm, np.asarray(theta, dtype=np.float64)

    def _start_channel(self, name: str, poles: Sequence[Any], form: str, n: int,
                       mu: float) -> tuple[tuple[float, ...], list[float]]:
        p = np.asarray([complex(v) for v in poles])
        if p.shape != (n,):
            raise SpecError(f"{name} must hold {n} starting eigenvalues, got {len(p)}")
        line = -0.5 * mu - self.margin
        if form == "real":
            if np.any(p.imag != 0):
                raise SpecError(f"{name}: {name[0]}_form = 'real' needs real eigenvalues, got "
                                 f"{tuple(p)}; set {name[0]}_form = 'complex' for pairs")
            re = np.sort(p.real)[::-1]
            im = np.zeros(0)
        else:
            upper = p[p.imag > 0]
            if len(upper) != n // 2 or not all(
                    np.any(np.isclose(p, np.conj(u), rtol=0, atol=1e-12)) for u in upper):
                raise SpecError(f"{name}: {name[0]}_form = 'complex' needs {n // 2} conjugate "
                                 f"pair(s) with nonzero imaginary parts, got {tuple(p)}")
            upper = upper[np.argsort(-upper.real)]
            re, im = upper.real, upper.imag
        if not re[0] < line:
            raise SpecError(
                f"{name} = {tuple(poles)} violates Condition 1 with the tuner's margin: every "
                f"eigenvalue needs Re(lambda) < -mu/2 - margin = {line:g} (mu = {mu:g}, margin "
                f"= {self.margin:g}), but the largest real part is {re[0]:g}")
        gaps = [line - re[0]] + [re[k - 1] - re[k] - self.min_gap for k in range(1, len(re))]
        if min(gaps[1:], default=1.0) <= 0:
            raise SpecError(f"{name} = {tuple(poles)}: successive real parts must differ by "
                             f"more than min_gap = {self.min_gap:g} 1/s (distinct eigenvalues "
                             "keep Lemma 2's V invertible)")
        imag = [v - 0.5 * self.min_gap for v in im]
        if min(imag, default=1.0) <= 0:
            raise SpecError(f"{name}: every |Im(lambda)| must exceed min_gap/2 = "
                             f"{0.5 * self.min_gap:g}, got {tuple(im)}")
        scale = tuple(float(g) for g in gaps + imag)
        return scale, [_unit_gap(self.gap_map)] * len(scale)


def _as_tuple(poles: Array) -> tuple:
    a = np.asarray(poles)
    if np.iscomplexobj(a):
        return tuple(complex(v) if v.imag != 0 else float(v.real) for v in a)
    return tuple(float(v) for v in a)
