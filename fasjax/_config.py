"""Configuration of one closed-loop setup and the paper's Section 5 presets.

``Config`` is the top of the data flow: configuration -> gain design (:func:`design`) ->
controller (:func:`make_controller`) -> rollout -> metrics -> report. It is immutable;
``cfg.replace(**changes)`` returns a validated copy. Every value is checked when the object
is built, so a bad setting fails with a sentence naming it before anything is compiled.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from jax.typing import ArrayLike

from ._disturbance import paper_disturbance
from ._plant import PlantParams
from ._reference import PaperReference
from ._spec import nearest
from .errors import ConfigError, ConfigTypeError

#: how the gains are designed (Lemma 2, eq. 23; or the characteristic polynomial) and P chosen
GAIN_METHODS: tuple[str, ...] = ("lemma2", "polynomial")
P_METHODS: tuple[str, ...] = ("lyapunov", "eigvec")
#: eq. (19) as corrected, or as printed (without its factor sin(theta))
EQ19_VARIANTS: tuple[str, ...] = ("corrected", "printed")
#: closed-loop eigenvalues whose Lemma 2 gains are the ones printed in Section 5
PRINTED_X_POLES: tuple[float, ...] = (-1.0, -1.5, -2.0, -2.5)
PRINTED_Z_POLES: tuple[float, ...] = (-1.0, -1.5)
#: F1 and F2 exactly as stated in Section 5 (ten times the above)
STATED_X_POLES: tuple[float, ...] = (-10.0, -15.0, -20.0, -25.0)
STATED_Z_POLES: tuple[float, ...] = (-10.0, -15.0)
GAIN_PRESETS: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "printed": (PRINTED_X_POLES, PRINTED_Z_POLES),
    "stated": (STATED_X_POLES, STATED_Z_POLES),
}


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigTypeError(f"{name} must be a real number, got {value!r}") from None
    ok = v >= 0 if allow_zero else v > 0
    if not (math.isfinite(v) and ok):
        rng = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} must be finite and {rng}, got {value!r}")
    return v


def _epsilon(value: Any) -> float | tuple[float, float]:
    """eps as one float, or the pair (eps_x, eps_z) when the channels differ."""
    if isinstance(value, tuple | list | np.ndarray) and np.ndim(value) == 1:
        if len(value) != 2:
            raise ConfigError(f"epsilon must be one value or a pair (eps_x, eps_z), got "
                              f"{value!r}")
        pair = (_positive("epsilon_x", value[0]), _positive("epsilon_z", value[1]))
        return pair[0] if pair[0] == pair[1] else pair
    return _positive("epsilon", value)


def _weight(name: str, value: Any, n: int) -> tuple | None:
    """A symmetric positive definite (n, n) matrix as nested tuples (None stays None)."""
    if value is None:
        return None
    try:
        W = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigTypeError(f"{name} must be a ({n}, {n}) matrix of numbers, got "
                              f"{value!r}") from None
    if W.shape != (n, n) or not np.all(np.isfinite(W)):
        raise ConfigError(f"{name} must be a finite ({n}, {n}) matrix, got shape {W.shape}")
    if not np.allclose(W, W.T, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(W)))):
        raise ConfigError(f"{name} must be symmetric, got {W.tolist()}")
    try:
        np.linalg.cholesky(0.5 * (W + W.T))
    except np.linalg.LinAlgError:
        raise ConfigError(f"{name} must be positive definite (eigenvalues "
                          f"{np.linalg.eigvalsh(W).tolist()})") from None
    return tuple(tuple(float(v) for v in row) for row in 0.5 * (W + W.T))


def _poles_tuple(name: str, value: Any) -> tuple:
    try:
        poles = tuple(complex(p) for p in np.ravel(np.asarray(value)))
    except (TypeError, ValueError):
        raise ConfigTypeError(f"{name} must be a sequence of numbers, got {value!r}") from None
    return tuple(p.real if p.imag == 0 else p for p in poles)


@dataclasses.dataclass(frozen=True, eq=False)
class Config:
    """A complete closed-loop setup (defaults: the paper's Section 5, gains as printed).

    Model (the controller's nominal values; the true plant is ``plant`` if given):
        mass: kg. inertia: kg m^2. gravity: m/s^2.
        plant: a :class:`PlantParams` for the simulated vehicle (model mismatch), or None.
    Gain design (Lemma 2, Condition 1, eq. 28):
        x_poles: 4 eigenvalues of F1 (1/s). z_poles: 2 eigenvalues of F2 (1/s).
        x_Z, z_Z: Lemma 2's free rows (only det V != 0 matters for r = 1).
        gain_method: "lemma2" (eq. 23) or "polynomial" (characteristic coefficients).
        mu: decay rate of the Lyapunov certificate, 1/s (the paper does not state it).
        p_method: "lyapunov" ((Phi + mu/2 I)^T P + P (Phi + mu/2 I) = -q I) or "eigvec".
        lyapunov_q: the scale q of Q = q I (where Q_x, Q_z are not given).
        Q_x, Q_z: (4, 4) and (2, 2) symmetric positive definite weights Q of the Lyapunov
            equations (nested tuples; None: q I). The paper leaves P, hence Q, unstated.
    Robust compensator:
        robust: include -(rho^2/4 eps) P_L^T e. rho: (rho1, rho2).
        epsilon: eps > 0, one for both channels, or the pair (eps_x, eps_z) (Theorem 1
            holds per channel, each with its own eps).
        eq19: "corrected" (default) or "printed" (eq. 19 without its factor sin(theta)).
    Scenario:
        reference: a callable t -> (x*, z*) (default x* = sin t, z* = cos t).
        disturbance: a callable t -> (d1, d2, d3), or None for no disturbance.
    Implementation:
        u_max: (|u1|, |u2|) bounds of Assumption 2 (m/s^2, rad/s^2); always measured.
        saturate: clip the inputs to u_max before they reach the plant.
        control_period: None for a continuous-time controller (evaluated in every RK4 stage),
            else the sample-and-hold period in s (a multiple of the step dt).
        theta_limit: |theta| (rad) at which a trajectory is declared failed (< pi/2).
        r1_min: |R1| (m/s^2) below which the law is singular (Assumption 2's last line).
        divergence_limit: a state entry larger than this marks the trajectory failed.
    """

    mass: float = 1.0
    inertia: float = 0.01
    gravity: float = 9.8
    plant: PlantParams | None = None
    x_poles: tuple = PRINTED_X_POLES
    z_poles: tuple = PRINTED_Z_POLES
    x_Z: tuple = (1.0, 1.0, 1.0, 1.0)
    z_Z: tuple = (1.0, 1.0)
    gain_method: str = "lemma2"
    mu: float = 1.0
    p_method: str = "lyapunov"
    lyapunov_q: float = 1.0
    Q_x: tuple | None = None
    Q_z: tuple | None = None
    robust: bool = True
    epsilon: float | tuple[float, float] = 1e-5
    rho: tuple = (0.2, 0.02)
    eq19: str = "corrected"
    reference: Any = dataclasses.field(default_factory=PaperReference)
    disturbance: Any = dataclasses.field(default_factory=paper_disturbance)
    u_max: tuple = (50.0, 50.0)
    saturate: bool = False
    control_period: float | None = None
    theta_limit: float = 1.5
    r1_min: float = 1e-3
    divergence_limit: float = 1e6

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "epsilon", _epsilon(self.epsilon))
        for name in ("Q_x", "Q_z"):
            set_(self, name, _weight(name, getattr(self, name), 4 if name == "Q_x" else 2))
        for name in ("mass", "inertia", "gravity", "mu", "lyapunov_q",
                     "r1_min", "divergence_limit"):
            set_(self, name, _positive(name, getattr(self, name)))
        if self.plant is not None:
            if not isinstance(self.plant, PlantParams):
                raise ConfigTypeError(f"plant must be a fasjax.PlantParams or None, got "
                                      f"{self.plant!r}")
            for name in ("mass", "inertia", "gravity"):
                vals = np.asarray(getattr(self.plant, name), dtype=float)
                if not (np.all(np.isfinite(vals)) and np.all(vals > 0)):
                    raise ConfigError(f"plant.{name} must be finite and > 0, got {vals}")
        set_(self, "x_poles", _poles_tuple("x_poles", self.x_poles))
        set_(self, "z_poles", _poles_tuple("z_poles", self.z_poles))
        if self.gain_method not in GAIN_METHODS:
            raise ConfigError(f"gain_method must be one of {GAIN_METHODS}, got "
                              f"{self.gain_method!r}")
        if self.p_method not in P_METHODS:
            raise ConfigError(f"p_method must be one of {P_METHODS}, got {self.p_method!r}")
        if self.eq19 not in EQ19_VARIANTS:
            raise ConfigError(f"eq19 must be one of {EQ19_VARIANTS}, got {self.eq19!r}")
        need_v = self.gain_method == "lemma2" or self.p_method == "eigvec"
        for name, n in (("x_poles", 4), ("z_poles", 2)):
            check_poles(name, getattr(self, name), n, need_distinct=need_v)
            check_condition1(name, getattr(self, name), self.mu)
        for name, n in (("x_Z", 4), ("z_Z", 2)):
            z = tuple(float(v) for v in np.ravel(np.asarray(getattr(self, name), dtype=float)))
            if len(z) != n:
                raise ConfigError(f"{name} must hold {n} numbers, got {z}")
            set_(self, name, z)
        if need_v:
            check_lemma2_V("x_Z", self.x_Z, self.x_poles)
            check_lemma2_V("z_Z", self.z_Z, self.z_poles)
        rho = tuple(np.ravel(np.asarray(self.rho, dtype=float)))
        if len(rho) != 2:
            raise ConfigError(f"rho must be a pair (rho1, rho2), got {self.rho!r}")
        set_(self, "rho", tuple(_positive(f"rho[{i}]", r, allow_zero=True)
                                for i, r in enumerate(rho)))
        u_max = tuple(np.ravel(np.asarray(self.u_max, dtype=float)))
        if len(u_max) != 2:
            raise ConfigError(f"u_max must be a pair (u1_max, u2_max), got {self.u_max!r}")
        set_(self, "u_max", tuple(_positive(f"u_max[{i}]", u) for i, u in enumerate(u_max)))
        if self.control_period is not None:
            set_(self, "control_period", _positive("control_period", self.control_period))
        tl = float(self.theta_limit)
        if not 0 < tl < math.pi / 2:
            raise ConfigError(f"theta_limit must lie in (0, pi/2) rad, got {self.theta_limit!r}")
        set_(self, "theta_limit", tl)
        if not callable(self.reference):
            raise ConfigTypeError(f"reference must be callable t -> (x*, z*), got "
                                  f"{self.reference!r}")
        if self.disturbance is not None and not callable(self.disturbance):
            raise ConfigTypeError("disturbance must be a callable t -> (d1, d2, d3) or None, got "
                                  f"{self.disturbance!r}")
        for name in ("robust", "saturate"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigTypeError(f"{name} must be True or False, got {getattr(self, name)!r}")
            set_(self, name, bool(getattr(self, name)))

    def replace(self, **changes: Any) -> Config:
        """A validated copy with ``changes`` applied (unknown names raise ``TypeError``)."""
        names = [f.name for f in dataclasses.fields(self)]
        for key in changes:
            if key not in names:
                near = nearest(key, names)
                hint = f"; did you mean {near!r}?" if near is not None else ""
                raise ConfigTypeError(f"Config has no setting {key!r}{hint} Valid settings: "
                                      f"{', '.join(names)}")
        return dataclasses.replace(self, **changes)

    @property
    def epsilon_x(self) -> float:
        """The x-channel's eps."""
        eps = self.epsilon
        return eps[0] if isinstance(eps, tuple) else float(eps)

    @property
    def epsilon_z(self) -> float:
        """The z-channel's eps."""
        eps = self.epsilon
        return eps[1] if isinstance(eps, tuple) else float(eps)

    @property
    def true_plant(self) -> PlantParams:
        """The simulated vehicle's parameters (the nominal ones unless ``plant`` is set)."""
        if self.plant is not None:
            return self.plant
        return PlantParams(mass=self.mass, inertia=self.inertia, gravity=self.gravity)

    @property
    def gains_variant(self) -> str:
        """"printed", "stated" or "custom": which of the paper's two gain sets this is."""
        for label, (xp, zp) in GAIN_PRESETS.items():
            if self.x_poles == xp and self.z_poles == zp:
                return label
        return "custom"

    def settings(self) -> dict[str, Any]:
        """A JSON-friendly dictionary of the design and scenario settings."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("reference", "disturbance", "plant"):
                out[f.name] = None if v is None else repr(v)
            elif isinstance(v, tuple):
                out[f.name] = [str(p) if isinstance(p, complex) else p for p in v]
            else:
                out[f.name] = v
        out["gains_variant"] = self.gains_variant
        return out


def paper_setup(gains: str = "printed", **changes: Any) -> Config:
    """The paper's Section 5 setup.

    Args:
        gains: "printed" (A^x = [7.5, 19.25, 17.75, 7], A^z = [1.5, 2.5], i.e. eigenvalues
            {-1, -1.5, -2, -2.5} and {-1, -1.5}) or "stated" (F1, F2 as stated: ten times
            those eigenvalues, A^x = [75000, 19250, 1775, 70], A^z = [150, 25]).
        **changes: any further :class:`Config` settings.
    """
    if gains not in GAIN_PRESETS:
        raise ConfigError(f"gains must be one of {tuple(GAIN_PRESETS)}, got {gains!r}")
    xp, zp = GAIN_PRESETS[gains]
    return Config(x_poles=xp, z_poles=zp).replace(**changes)


# ---------------------------------------------------------------------------------------
# checks on concrete values (run before anything is traced)
# ---------------------------------------------------------------------------------------

def check_condition1(name: str, poles: Sequence[complex], mu: float) -> None:
    """Raise ValueError unless every pole satisfies Condition 1: Re(lambda) < -mu/2."""
    worst = max(np.real(np.asarray(poles, dtype=complex)))
    if not worst < -mu / 2:
        raise ConfigError(
            f"{name} = {tuple(poles)} violates Condition 1 for mu = {mu}: every pole needs "
            f"Re(lambda) < -mu/2 = {-mu / 2:g}, but the largest real part is {worst:g}. "
            f"Move the poles left or choose mu < {-2 * worst:g}.")


def check_poles(name: str, poles: Sequence[complex], n: int, *, need_distinct: bool) -> None:
    """Raise ValueError for a wrong count, non-finite values, unpaired complex poles, or (when
    V of eq. 24 must be inverted) repeated poles."""
    p = np.asarray(poles, dtype=np.complex128)
    if p.shape != (n,):
        raise ConfigError(f"{name} must hold exactly {n} poles, got {len(p)}: {tuple(poles)}")
    if not np.all(np.isfinite(p)):
        raise ConfigError(f"{name} must be finite, got {tuple(poles)}")
    if np.any(np.abs(p.imag) > 0):
        for value in p[np.abs(p.imag) > 0]:
            if not np.any(np.isclose(p, np.conj(value), rtol=1e-12, atol=1e-12)):
                raise ConfigError(f"{name}: complex pole {value} needs its conjugate in the "
                                  "list, so that the gains are real")
    if need_distinct:
        for i in range(n):
            for j in range(i + 1, n):
                if abs(p[i] - p[j]) <= 1e-9 * max(1.0, abs(p[i])):
                    raise ConfigError(
                        f"{name} = {tuple(poles)} repeats the pole {p[i]}: Lemma 2 with a "
                        "diagonal F needs distinct eigenvalues (det V != 0, eq. 25). Separate "
                        "the poles, or use gain_method='polynomial' with p_method='lyapunov'.")


def check_lemma2_V(name: str, Z: ArrayLike | Sequence[Any], poles: ArrayLike | Sequence[Any]
                   ) -> None:
    """Raise ValueError if det V(Z, F) = 0 (eq. 25) to working precision."""
    z = np.ravel(np.asarray(Z, dtype=complex))
    p = np.ravel(np.asarray(poles, dtype=complex))
    V = z[None, :] * p[None, :] ** np.arange(p.size)[:, None]  # [Z; Z F; ...] for F = diag(p)
    cond = np.linalg.cond(V)
    if not np.isfinite(cond) or cond > 1e12:
        raise ConfigError(f"{name}: V(Z, F) of eq. (24) is singular to working precision for "
                          f"Z = {tuple(float(a) for a in np.real(Z))} (condition number "
                          f"{cond:.3g} > 1e12; eq. 25 needs det V != 0): choose Z with no zero "
                          "entry, and poles whose gaps are not tiny against their size")
