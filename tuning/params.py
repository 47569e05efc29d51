"""The tuned parameters: an unconstrained vector that maps onto designs satisfying Condition 1.

The optimiser moves a flat real vector ``theta``; :class:`PoleMap` turns it into the F
eigenvalues of both subsystems, eps (one, or one per channel), mu and the Lyapunov weights
Q_x, Q_z such that, at every iterate,

* Condition 1 holds by construction: with ``g >= 0`` the gap function and ``s_k`` the starting
  gaps (so that every parameter starts at the same scale), the real parts are
  ``r_1 = -mu/2 - margin - s_1 g(w_1)`` and ``r_k = r_{k-1} - min_gap - s_k g(w_k)``: at
  least ``margin`` left of the line Re = -mu/2;
* the eigenvalues are distinct (Lemma 2's V of eq. 24 stays invertible): successive real parts
  differ by at least ``min_gap``, and a complex pair ``r +- i omega`` has
  ``omega = min_gap/2 + s g(v) > 0``;
* eps = exp(log eps) > 0 (per channel with ``per_channel_epsilon``: Theorem 1 holds in each
  channel with its own eps) and, when tuned, mu = exp(log mu) > 0;
* with ``tune_Q``, ``Q = L L^T`` for a lower-triangular L with a positive diagonal
  (``exp`` of its parameters) and ``L_00 = 1``: symmetric positive definite, its scale fixed
  by ``Q_00 = 1``. The scale must be fixed: (Q, eps) and (cQ, c eps) give the same P up to
  c, hence the same gains and the same ellipsoid, so a free scale would be a flat direction
  of the loss.

The gap function ``g`` is ``abs`` (the default: the edge of the feasible set, a gap of 0, is
reached at w = 0 with slope +-s, so the gradient never vanishes there), ``softplus`` or
``exp`` ("log" gaps: the edge is never reached and the gradient vanishes towards it).

Units: eigenvalues, margin, min_gap and mu in 1/s; eps in the units of V (see Theorem 1).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from fasjax._simulate import _finite_positive  # the same check and message as the core
from fasjax.errors import SpecError

from .spec import Params

FORMS: tuple[str, ...] = ("real", "complex")
GAP_MAPS: tuple[str, ...] = ("abs", "softplus", "log")


def _gap(w: Array, kind: str) -> Array:
    if kind == "abs":
        return jnp.abs(w)
    return jnp.exp(w) if kind == "log" else jnp.logaddexp(w, 0.0)


def _gap_inverse(y: float, kind: str) -> float:
    if kind == "abs":
        return y
    return math.log(y) if kind == "log" else math.log(math.expm1(y))


def _unit_gap(kind: str) -> float:
    """The parameter value whose gap equals its scale (every parameter starts there)."""
    return _gap_inverse(1.0, kind)


class Design(NamedTuple):
    """The design a theta maps to: ``x_poles`` (4,), ``z_poles`` (2,) (complex for a complex
    form), ``epsilon`` (a scalar, or (2,) per channel), ``mu``, ``Q_x`` (4, 4), ``Q_z`` (2, 2)
    (None where not tuned: the fixed weights)."""

    x_poles: Array
    z_poles: Array
    epsilon: Array
    mu: Array
    Q_x: Array | None
    Q_z: Array | None


def _tril(n: int) -> list[tuple[int, int]]:
    """The free entries of L: the diagonal but L_00, then the strict lower triangle."""
    return [(i, i) for i in range(1, n)] + [(i, j) for i in range(n) for j in range(i)]


def cholesky_parameters(Q: Any) -> list[float]:
    """The parameters of :meth:`PoleMap.unpack`'s Cholesky map that give ``Q / Q_00``."""
    Q = np.asarray(Q, float)
    L = np.linalg.cholesky(Q / Q[0, 0])
    return [math.log(L[i, j]) if i == j else float(L[i, j]) for i, j in _tril(Q.shape[0])]


def _weight(w: Array, n: int) -> Array:
    """Q = L L^T from the parameters w (lower triangle, log-diagonal, L_00 = 1)."""
    L = jnp.zeros((n, n), w.dtype).at[0, 0].set(1.0)
    for k, (i, j) in enumerate(_tril(n)):
        L = L.at[i, j].set(jnp.exp(w[k]) if i == j else w[k])
    return L @ L.T


@dataclasses.dataclass(frozen=True)
class PoleMap:
    """Static description of the parameter vector (hashable: usable as a jit static arg).

    Attributes:
        params: the parametrisation and its start (:class:`tuning.spec.Params`: the forms,
            the gap function, the margins, which parts of the design are tuned, the starting
            eps), the one place these settings are defined.
        mu: 1/s, the fixed value (or, when tuned, ignored after :meth:`from_params`).
        Q_x, Q_z: the fixed weights when not tuned (None: identity).
        x_scale, z_scale: the starting gaps s_k (set by :meth:`from_params`).
    """

    params: Params
    mu: float
    x_scale: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    z_scale: tuple[float, ...] = (1.0, 1.0)
    Q_x: Any = None
    Q_z: Any = None

    def __post_init__(self) -> None:
        for name in ("Q_x", "Q_z"):  # nested tuples: the map is a static (hashed) jit argument
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, tuple(tuple(float(a) for a in row)
                                                     for row in np.asarray(v, float)))
        for name in ("x_form", "z_form"):
            if getattr(self.params, name) not in FORMS:
                raise SpecError(f"{name} must be one of {FORMS}, got "
                                f"{getattr(self.params, name)!r}")
        if self.params.gap_map not in GAP_MAPS:
            raise SpecError(f"gap_map must be one of {GAP_MAPS}, got {self.params.gap_map!r}")
        eps = self.epsilon if isinstance(self.epsilon, tuple) else (self.epsilon,)
        p = self.params
        for name, v in [("margin", p.margin), ("min_gap", p.min_gap), ("mu", self.mu)] + \
                [("epsilon", e) for e in eps]:
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise SpecError(f"{name} must be a finite number > 0, got {v!r}")

    # ---- the start --------------------------------------------------------------------------
    @property
    def epsilon(self) -> Any:
        """The fixed eps (or, when tuned, the start): one value or the pair (eps_x, eps_z)."""
        return self.params.start_epsilon

    # ---- layout --------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """One name per entry of theta."""
        out: list[str] = []
        for ch, form, n in (("x", self.params.x_form, 4), ("z", self.params.z_form, 2)):
            if form == "real":
                out += [f"{ch}.gap{k + 1}" for k in range(n)]
            else:
                out += [f"{ch}.gap{k + 1}" for k in range(n // 2)]
                out += [f"{ch}.imag{k + 1}" for k in range(n // 2)]
        if self.params.tune_epsilon:
            out += ["log_eps_x", "log_eps_z"] if self.params.per_channel_epsilon else ["log_eps"]
        if self.params.tune_mu:
            out.append("log_mu")
        if self.params.tune_Q:
            for ch, n in (("x", 4), ("z", 2)):
                out += [f"Q_{ch}.L{i}{j}" if i != j else f"Q_{ch}.log_L{i}{i}"
                        for i, j in _tril(n)]
        return tuple(out)

    @property
    def size(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """The position of the parameter ``name`` in theta."""
        return self.names.index(name)

    # ---- theta -> design, traceable -----------------------------------------------------
    def _channel(self, w: Array, form: str, scale: tuple[float, ...], mu: Array) -> Array:
        s = jnp.asarray(scale, w.dtype)
        n_real = w.shape[0] if form == "real" else w.shape[0] // 2
        gaps = s[:n_real] * _gap(w[:n_real], self.params.gap_map)
        steps = gaps + jnp.asarray([0.0] + [self.params.min_gap] * (n_real - 1), w.dtype)
        re = -0.5 * mu - self.params.margin - jnp.cumsum(steps)
        if form == "real":
            return re
        im = 0.5 * self.params.min_gap + s[n_real:] * _gap(w[n_real:], self.params.gap_map)
        upper = jax.lax.complex(re, im)
        return jnp.stack([upper, jnp.conj(upper)], axis=1).reshape(-1)

    def design(self, theta: Array) -> Design:
        """The design at theta (traceable)."""
        theta = jnp.asarray(theta)
        j = 6
        n_eps = (2 if self.params.per_channel_epsilon else 1) if self.params.tune_epsilon else 0
        if self.params.tune_epsilon:
            eps = jnp.exp(theta[j:j + n_eps]) if n_eps == 2 else jnp.exp(theta[j])
        else:
            eps = jnp.asarray(self.epsilon, theta.dtype)
        j += n_eps
        if self.params.tune_mu:
            mu, j = jnp.exp(theta[j]), j + 1
        else:
            mu = jnp.asarray(self.mu, theta.dtype)
        xp = self._channel(theta[0:4], self.params.x_form, self.x_scale, mu)
        zp = self._channel(theta[4:6], self.params.z_form, self.z_scale, mu)
        if self.params.tune_Q:
            Q_x, Q_z = _weight(theta[j:j + 9], 4), _weight(theta[j + 9:j + 11], 2)
        else:
            Q_x = None if self.Q_x is None else jnp.asarray(self.Q_x, theta.dtype)
            Q_z = None if self.Q_z is None else jnp.asarray(self.Q_z, theta.dtype)
        return Design(xp, zp, eps, mu, Q_x, Q_z)

    def values(self, theta: Any) -> dict[str, Any]:
        """Concrete ``x_poles``, ``z_poles`` (tuples), ``epsilon`` (a float, or a pair),
        ``mu`` (float), ``Q_x``, ``Q_z`` (nested tuples, or None) for
        :meth:`fasjax.Config.replace` and :func:`fasjax.save_gains`."""
        with jax.enable_x64(True):
            d = _design(self, jnp.asarray(np.asarray(theta, dtype=np.float64)))
            xp, zp, eps, mu = (np.asarray(a) for a in (d.x_poles, d.z_poles, d.epsilon, d.mu))
            Q = [None if q is None else np.asarray(q) for q in (d.Q_x, d.Q_z)]
        e = float(eps) if eps.ndim == 0 else (float(eps[0]), float(eps[1]))
        return {"x_poles": _as_tuple(xp), "z_poles": _as_tuple(zp), "epsilon": e,
                "mu": float(mu),
                "Q_x": None if Q[0] is None else tuple(map(tuple, Q[0].tolist())),
                "Q_z": None if Q[1] is None else tuple(map(tuple, Q[1].tolist()))}

    # ---- starting point -----------------------------------------------------------------
    @classmethod
    def from_params(cls, params: Params, mu: float, Q_x: Any = None,
                    Q_z: Any = None) -> tuple[PoleMap, np.ndarray]:
        """The map of ``params`` whose scales are the starting gaps, and theta0 reproducing
        the start (``params``' eigenvalues and eps, ``mu``, the weights ``Q_x``, ``Q_z``).

        ``Q_x``, ``Q_z`` are the starting weights (None: identity; with ``tune_Q`` they are
        normalised to Q_00 = 1). Raises SpecError (naming the parameter) if the start is
        outside the feasible set: Condition 1 with ``margin``, real parts separated by more
        than ``min_gap``, complex poles in conjugate pairs with |Im| > min_gap/2, eps > 0,
        mu > 0.
        """
        probe = cls(params, _finite_positive("mu", mu), Q_x=Q_x, Q_z=Q_z)
        xs, wx = probe._start_channel("x_poles", params.x_poles, params.x_form, 4, mu)
        zs, wz = probe._start_channel("z_poles", params.z_poles, params.z_form, 2, mu)
        pm = dataclasses.replace(probe, x_scale=xs, z_scale=zs)
        theta = list(wx) + list(wz)
        eps = pm.epsilon
        e_x, e_z = eps if isinstance(eps, tuple) else (eps, eps)
        if pm.params.tune_epsilon:
            if pm.params.per_channel_epsilon:
                theta += [math.log(e_x), math.log(e_z)]
            else:
                if e_x != e_z:
                    raise SpecError(f"epsilon = {eps!r} differs per channel: tune eps per "
                                    "channel (per_channel_epsilon) or start from one value")
                theta.append(math.log(e_x))
        if pm.params.tune_mu:
            theta.append(math.log(mu))
        if pm.params.tune_Q:
            for Q, n in ((pm.Q_x, 4), (pm.Q_z, 2)):
                theta += cholesky_parameters(np.eye(n) if Q is None else Q)
        return pm, np.asarray(theta, dtype=np.float64)

    @classmethod
    def from_start(cls, x_poles: Sequence[Any], z_poles: Sequence[Any], epsilon: Any,
                   mu: float, **settings: Any) -> tuple[PoleMap, np.ndarray]:
        """:meth:`from_params` of the start ``x_poles``, ``z_poles``, ``epsilon`` (one value
        or the pair (eps_x, eps_z)) and ``mu``; ``settings`` are the other fields of
        :class:`tuning.spec.Params` (their defaults where not given) and ``Q_x``, ``Q_z``.
        """
        weights = {name: settings.pop(name) for name in ("Q_x", "Q_z") if name in settings}
        if isinstance(epsilon, tuple | list) and len(epsilon) == 2:
            e_x, e_z = (_finite_positive(f"epsilon_{c}", e)
                        for c, e in zip("xz", epsilon, strict=True))
            eps = {"epsilon": e_x, "epsilon_x": e_x, "epsilon_z": e_z}
        else:
            eps = {"epsilon": _finite_positive("epsilon", epsilon)}
        params = Params(x_poles=_as_tuple([complex(v) for v in x_poles]),
                        z_poles=_as_tuple([complex(v) for v in z_poles]), **eps, **settings)
        return cls.from_params(params, mu, **weights)

    def _start_channel(self, name: str, poles: Sequence[Any], form: str, n: int,
                       mu: float) -> tuple[tuple[float, ...], list[float]]:
        p: np.ndarray = np.asarray([complex(v) for v in poles], dtype=complex)
        if p.shape != (n,):
            raise SpecError(f"{name} must hold {n} starting eigenvalues, got {len(p)}")
        line = -0.5 * mu - self.params.margin
        if form == "real":
            if np.any(np.imag(p) != 0):
                raise SpecError(f"{name}: {name[0]}_form = 'real' needs real eigenvalues, got "
                                f"{tuple(p)}; set {name[0]}_form = 'complex' for pairs")
            re = np.sort(np.real(p))[::-1]
            im = np.zeros(0)
        else:
            upper = p[np.imag(p) > 0]
            if len(upper) != n // 2 or not all(
                    np.any(np.isclose(p, np.conj(u), rtol=0, atol=1e-12)) for u in upper):
                raise SpecError(f"{name}: {name[0]}_form = 'complex' needs {n // 2} conjugate "
                                f"pair(s) with nonzero imaginary parts, got {tuple(p)}")
            upper = upper[np.argsort(-np.real(upper))]
            re, im = np.real(upper), np.imag(upper)
        if not re[0] < line:
            raise SpecError(
                f"{name} = {tuple(poles)} violates Condition 1 with the tuner's margin: every "
                f"eigenvalue needs Re(lambda) < -mu/2 - margin = {line:g} (mu = {mu:g}, margin "
                f"= {self.params.margin:g}), but the largest real part is {re[0]:g}")
        gaps = [line - re[0]] + [re[k - 1] - re[k] - self.params.min_gap for k in range(1, len(re))]
        if min(gaps[1:], default=1.0) <= 0:
            raise SpecError(f"{name} = {tuple(poles)}: successive real parts must differ by "
                            f"more than min_gap = {self.params.min_gap:g} 1/s (distinct "
                            "eigenvalues keep Lemma 2's V invertible)")
        imag = [v - 0.5 * self.params.min_gap for v in im]
        if min(imag, default=1.0) <= 0:
            raise SpecError(f"{name}: every |Im(lambda)| must exceed min_gap/2 = "
                            f"{0.5 * self.params.min_gap:g}, got {tuple(im)}")
        scale = tuple(float(g) for g in gaps + imag)
        return scale, [_unit_gap(self.params.gap_map)] * len(scale)


@functools.partial(jax.jit, static_argnums=0)
def _design(pm: PoleMap, theta: Array) -> Design:
    """:meth:`PoleMap.design`, compiled once per map (the host-side checks call it every
    iteration)."""
    return pm.design(theta)


def _as_tuple(poles: Any) -> tuple:
    a = np.asarray(poles)
    if np.iscomplexobj(a):
        return tuple(complex(v) if v.imag != 0 else float(v.real) for v in a)
    return tuple(float(v) for v in a)
