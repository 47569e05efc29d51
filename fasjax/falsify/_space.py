"""The search space of ``fasjax falsify``: bounded Fourier-series disturbances, and
optionally the true vehicle's mass and inertia and the initial state, each in a box.

A point of the space is a vector ``z`` of normalised coordinates:

* per disturbed channel i (d1, d2 in m/s^2, d3 in rad/s^2; a channel with bound 0 is
  left out), the coefficients ``c_ij`` of the bias (w = 0, if ``bias``) and of
  ``sin(w_k t)``, ``cos(w_k t)`` for the K frequencies, written as ``u_ij = c_ij * q_ij``
  with the weights ``q_ij = max(1/A_i, w_j/R_i)`` (A_i the peak bound, R_i the rate bound,
  R_i = inf when not given). The constraint is the unit l1 ball ``sum_j |u_ij| <= 1``, so
  that, by the triangle inequality, ``|d_i(t)| <= sum_j |c_ij| <= A_i sum_j q_ij |c_ij| <=
  A_i`` and ``|d_i'(t)| <= sum_j w_j |c_ij| <= R_i`` at every t: both bounds hold by
  construction (a weighted l1 ball inside both balls; the rate bound is kept exactly at the
  corners that use one frequency, conservatively elsewhere);
* the true mass and inertia (if boxed) and the initial state's boxed entries as
  ``value = centre + half_width * v`` with ``v`` in [-1, 1].

:meth:`DisturbanceSpace.project` is the Euclidean projection onto that set (the l1 ball by
the sort-based algorithm of Duchi et al., 2008; the boxes by clipping); every projected
point is a valid scenario of the rollout (:meth:`DisturbanceSpace.scenarios`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from .._disturbance import FourierSeries
from .._plant import PlantParams
from ..errors import ConfigError

CHANNELS: tuple[str, ...] = ("d1", "d2", "d3")
STATE_LABELS: tuple[str, ...] = ("x", "z", "theta", "xdot", "zdot", "thetadot")


def spread_frequencies(count: int, low: float, high: float, spacing: str = "log") -> np.ndarray:
    """``count`` angular frequencies (rad/s) spread over ``[low, high]``, geometrically
    (``"log"``) or evenly (``"linear"``); one frequency is ``low``."""
    if count == 1:
        return np.array([float(low)])
    if spacing == "log":
        return np.geomspace(low, high, count)
    return np.linspace(low, high, count)


def project_l1(v: np.ndarray, radius: float = 1.0) -> np.ndarray:
    """The Euclidean projection of each row of ``v`` (..., n) onto the l1 ball of ``radius``
    (Duchi, Shalev-Shwartz, Singer and Chandra, 2008): ``sign(v) max(|v| - tau, 0)``."""
    v = np.asarray(v, dtype=np.float64)
    a = np.abs(v)
    n = v.shape[-1]
    inside = np.sum(a, axis=-1, keepdims=True) <= radius
    u = -np.sort(-a, axis=-1)
    css = np.cumsum(u, axis=-1)
    k = np.arange(1, n + 1)
    cond = u - (css - radius) / k > 0
    last = n - 1 - np.argmax(cond[..., ::-1], axis=-1)  # the last index where cond holds
    tau = (np.take_along_axis(css, last[..., None], axis=-1) - radius) / (last[..., None] + 1)
    w = np.sign(v) * np.maximum(a - tau, 0.0)
    return np.where(inside, v, w)


@dataclasses.dataclass(frozen=True)
class DisturbanceSpace:
    """A bounded space of scenarios (see the module's docstring for the coordinates).

    Attributes:
        frequencies: (K,) angular frequencies in rad/s.
        amplitude: (3,) peak bounds A_i of |d_i(t)| (m/s^2, m/s^2, rad/s^2); 0 switches a
            channel off.
        rate: (3,) bounds R_i of |d_i'(t)| (per second), or None for none.
        bias: whether each channel has a constant term.
        mass, inertia: (low, high) boxes of the true vehicle's mass (kg) and inertia
            (kg m^2), or None for the nominal value.
        x0_centre, x0_half_width: the initial state's box, (6,) each (m, m, rad, m/s, m/s,
            rad/s); entries with half-width 0 are fixed.
        nominal_mass, nominal_inertia, gravity: the vehicle the controller assumes.
    """

    frequencies: tuple[float, ...]
    amplitude: tuple[float, float, float]
    x0_centre: tuple[float, ...]
    rate: tuple[float, float, float] | None = None
    bias: bool = True
    mass: tuple[float, float] | None = None
    inertia: tuple[float, float] | None = None
    x0_half_width: tuple[float, ...] = (0.0,) * 6
    nominal_mass: float = 1.0
    nominal_inertia: float = 0.01
    gravity: float = 9.8

    def __post_init__(self) -> None:
        w = np.asarray(self.frequencies, float)
        if w.ndim != 1 or w.size < 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ConfigError(f"frequencies must be K >= 1 finite values > 0 rad/s, got "
                              f"{self.frequencies!r}")
        a = np.asarray(self.amplitude, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ConfigError(f"amplitude must be 3 finite bounds >= 0, got {self.amplitude!r}")
        if self.rate is not None:
            r = np.asarray(self.rate, float)
            if r.shape != (3,) or np.any(np.isnan(r)) or np.any(r <= 0):
                raise ConfigError(f"rate must be 3 bounds > 0 per second, got {self.rate!r}")
        for name in ("mass", "inertia"):
            box = getattr(self, name)
            if box is not None and not (len(box) == 2 and 0 < box[0] <= box[1] < math.inf):
                raise ConfigError(f"{name} must be a (low, high) box with 0 < low <= high, "
                                  f"got {box!r}")
        for name in ("x0_centre", "x0_half_width"):
            v = np.asarray(getattr(self, name), float)
            if v.shape != (6,) or not np.all(np.isfinite(v)):
                raise ConfigError(f"{name} must be 6 finite numbers, got {getattr(self, name)!r}")
        if np.any(np.asarray(self.x0_half_width) < 0):
            raise ConfigError(f"x0_half_width must be >= 0, got {self.x0_half_width!r}")
        if self.size == 0:
            raise ConfigError("the search space is empty: give some channel an amplitude > 0, "
                              "or a box of mass, inertia or initial state")

    # ---- layout -----------------------------------------------------------------------
    @property
    def active(self) -> tuple[int, ...]:
        """The disturbed channels (amplitude > 0)."""
        return tuple(i for i in range(3) if self.amplitude[i] > 0)

    @property
    def n_coefficients(self) -> int:
        """Coefficients per channel: the bias (if any), K sines, K cosines."""
        return int(self.bias) + 2 * len(self.frequencies)

    @property
    def coefficient_frequencies(self) -> np.ndarray:
        """(n_coefficients,) the frequency of each coefficient (0 for the bias)."""
        w = np.asarray(self.frequencies, float)
        return np.concatenate([[0.0]] * self.bias + [w, w])

    @property
    def weights(self) -> np.ndarray:
        """(3, n_coefficients) the weights q_ij of the l1 constraint (inf for an inactive
        channel)."""
        w = self.coefficient_frequencies
        out = np.full((3, w.size), np.inf)
        for i in self.active:
            q = np.full(w.size, 1.0 / self.amplitude[i])
            if self.rate is not None and math.isfinite(self.rate[i]):
                q = np.maximum(q, w / self.rate[i])
            out[i] = q
        return out

    @property
    def x0_free(self) -> tuple[int, ...]:
        """The initial-state entries that vary."""
        return tuple(i for i in range(6) if self.x0_half_width[i] > 0)

    @property
    def size(self) -> int:
        """The number of coordinates of z."""
        return (len(self.active) * self.n_coefficients + (self.mass is not None)
                + (self.inertia is not None) + len(self.x0_free))

    @property
    def names(self) -> tuple[str, ...]:
        """One name per coordinate of z."""
        coef = (["bias"] if self.bias else []) + [f"sin{k + 1}" for k in
                                                 range(len(self.frequencies))] + \
            [f"cos{k + 1}" for k in range(len(self.frequencies))]
        out = [f"{CHANNELS[i]}.{c}" for i in self.active for c in coef]
        out += ["mass"] * (self.mass is not None) + ["inertia"] * (self.inertia is not None)
        out += [f"x0.{STATE_LABELS[i]}" for i in self.x0_free]
        return tuple(out)

    def _split(self, z: Any, xp: Any = np) -> tuple[Any, Any, Any, Any]:
        """(coefficient blocks (..., n_active, n_coef), mass v, inertia v, x0 v)."""
        m = len(self.active) * self.n_coefficients
        coef = z[..., :m].reshape(z.shape[:-1] + (len(self.active), self.n_coefficients))
        j = m
        mv = iv = None
        if self.mass is not None:
            mv, j = z[..., j], j + 1
        if self.inertia is not None:
            iv, j = z[..., j], j + 1
        return coef, mv, iv, z[..., j:]

    # ---- projection and sampling (NumPy, float64) -------------------------------------
    def project(self, z: np.ndarray) -> np.ndarray:
        """The Euclidean projection of points z (..., size) onto the space."""
        z = np.array(z, dtype=np.float64, copy=True)
        m = len(self.active) * self.n_coefficients
        if m:
            blocks = z[..., :m].reshape(z.shape[:-1] + (len(self.active), self.n_coefficients))
            z[..., :m] = project_l1(blocks).reshape(z.shape[:-1] + (m,))
        z[..., m:] = np.clip(z[..., m:], -1.0, 1.0)
        return z

    def vertex(self, g: np.ndarray) -> np.ndarray:
        """The point of the space that maximises the linear function ``<g, z>`` for each row
        of ``g`` (..., size): a vertex, each channel's whole l1 ball on its coefficient of
        largest ``|g|`` with that coefficient's sign (the first on a tie), each box entry at
        the end the sign of its ``g`` picks (its centre where ``g`` is 0). The linear
        maximisation oracle of the conditional-gradient (Frank-Wolfe) method."""
        g = np.asarray(g, dtype=np.float64)
        out = np.zeros_like(g)
        m = len(self.active) * self.n_coefficients
        if m:
            blocks = g[..., :m].reshape(g.shape[:-1] + (len(self.active), self.n_coefficients))
            j = np.argmax(np.abs(blocks), axis=-1)[..., None]
            v = np.zeros_like(blocks)
            np.put_along_axis(v, j, np.sign(np.take_along_axis(blocks, j, axis=-1)), axis=-1)
            out[..., :m] = v.reshape(g.shape[:-1] + (m,))
        out[..., m:] = np.sign(g[..., m:])
        return out

    def contains(self, z: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Whether each point lies in the space (within ``tol``)."""
        coef, *_ = self._split(np.asarray(z, float))
        m = len(self.active) * self.n_coefficients
        ok = np.all(np.sum(np.abs(coef), axis=-1) <= 1 + tol, axis=-1)
        return ok & np.all(np.abs(np.asarray(z)[..., m:]) <= 1 + tol, axis=-1)

    def sample(self, rng: np.random.Generator, n: int, how: str = "surface") -> np.ndarray:
        """``n`` points: each channel's coefficients uniform on the l1 sphere
        (``"surface"``: every bound used to the full) or in the l1 ball (``"uniform"``),
        with random signs; boxes uniform."""
        k = self.n_coefficients
        parts = []
        for _ in self.active:
            e = rng.exponential(size=(n, k + (how == "uniform")))
            x = e[:, :k] / np.sum(e, axis=1, keepdims=True)
            parts.append(x * rng.choice([-1.0, 1.0], size=(n, k)))
        rest = self.size - len(self.active) * k
        parts.append(rng.uniform(-1.0, 1.0, size=(n, rest)))
        return np.concatenate(parts, axis=1)

    # ---- physical values --------------------------------------------------------------
    def coefficients(self, z: Any, xp: Any = np) -> tuple[Any, Any, Any]:
        """Physical ``(bias (..., 3), sin (..., 3, K), cos (..., 3, K))`` of points z."""
        coef, _, _, _ = self._split(z, xp)
        q = np.asarray(self.weights[list(self.active)])
        phys = coef / xp.asarray(q, dtype=coef.dtype)
        full = xp.zeros(z.shape[:-1] + (3, self.n_coefficients), dtype=coef.dtype)
        if xp is np:
            full[..., list(self.active), :] = phys
        else:
            full = full.at[..., jnp.asarray(self.active), :].set(phys)
        K = len(self.frequencies)
        b = int(self.bias)
        bias = full[..., 0] if self.bias else xp.zeros(z.shape[:-1] + (3,), dtype=coef.dtype)
        return bias, full[..., b:b + K], full[..., b + K:b + 2 * K]

    def plant_values(self, z: Any, xp: Any = np) -> tuple[Any, Any]:
        """The true mass (kg) and inertia (kg m^2) of points z, shape (...,)."""
        _, mv, iv, _ = self._split(z, xp)
        ones = xp.ones(z.shape[:-1], dtype=z.dtype)

        def value(box: tuple[float, float] | None, v: Any, nominal: float) -> Any:
            if box is None:
                return nominal * ones
            return 0.5 * (box[0] + box[1]) + 0.5 * (box[1] - box[0]) * v

        return (value(self.mass, mv, self.nominal_mass),
                value(self.inertia, iv, self.nominal_inertia))

    def initial_states(self, z: Any, xp: Any = np) -> Any:
        """The initial states (..., 6) of points z."""
        *_, xv = self._split(z, xp)
        base = xp.asarray(np.broadcast_to(np.asarray(self.x0_centre, float),
                                          z.shape[:-1] + (6,)), dtype=z.dtype)
        if not self.x0_free:
            return base
        half = np.asarray(self.x0_half_width, float)[list(self.x0_free)]
        delta = xp.asarray(half, dtype=z.dtype) * xv
        if xp is np:
            out = base.copy()
            out[..., list(self.x0_free)] += delta
            return out
        return base.at[..., jnp.asarray(self.x0_free)].add(delta)

    def scenarios(self, z: Array) -> tuple[Array, FourierSeries, PlantParams]:
        """``(x0s (B, 6), disturbances, true plants)`` of points z (B, size), traceable (the
        search differentiates the rollout through this map)."""
        z = jnp.asarray(z)
        bias, s, c = self.coefficients(z, jnp)
        B = z.shape[0]
        freqs = jnp.broadcast_to(jnp.asarray(self.frequencies, z.dtype), (B, len(self.frequencies)))
        dist = FourierSeries(frequencies=freqs, sin=s, cos=c, bias=bias)
        mass, inertia = self.plant_values(z, jnp)
        plants = PlantParams(mass=mass, inertia=inertia,
                             gravity=jnp.full((B,), self.gravity, z.dtype))
        return self.initial_states(z, jnp), dist, plants

    def describe(self, z: np.ndarray) -> dict[str, Any]:
        """One point in physical units, as plain JSON data: the initial state, mass, inertia
        and the disturbance ``{"frequencies": [K], "sin": [[K] x 3], "cos": [[K] x 3],
        "bias": [3]}`` (rad/s; channel order d1, d2, d3)."""
        z = np.asarray(z, np.float64)
        bias, s, c = self.coefficients(z)
        mass, inertia = self.plant_values(z)
        return {"x0": self.initial_states(z).tolist(), "mass": float(mass),
                "inertia": float(inertia),
                "disturbance": {"frequencies": [float(w) for w in self.frequencies],
                                "sin": s.tolist(), "cos": c.tolist(), "bias": bias.tolist()}}


def space_from_settings(settings: Mapping[str, Any], cfg_mass: float, cfg_inertia: float,
                        gravity: float, x0_centre: Sequence[float]) -> DisturbanceSpace:
    """The space of a normalised ``[space]`` table (see :mod:`fasjax.falsify`)."""
    freqs = spread_frequencies(settings["frequencies"], settings["omega_min"],
                               settings["omega_max"], settings["spacing"])
    return DisturbanceSpace(
        frequencies=tuple(float(w) for w in freqs), amplitude=tuple(settings["amplitude"]),
        rate=None if settings["rate"] is None else tuple(settings["rate"]),
        bias=settings["bias"],
        mass=None if settings["mass"] is None else tuple(settings["mass"]),
        inertia=None if settings["inertia"] is None else tuple(settings["inertia"]),
        x0_centre=tuple(float(v) for v in x0_centre),
        x0_half_width=tuple(settings["x0_half_width"]), nominal_mass=cfg_mass,
        nominal_inertia=cfg_inertia, gravity=gravity)
