"""Configuration of one closed-loop setup and the paper's Section 5 presets.

``Config`` is the top of the data flow: configuration -> gain design (:func:`design`) ->
controller (:func:`make_controller`) -> rollout -> metrics -> report. It is immutable;
``cfg.replace(**changes)`` returns a validated copy. Every value is checked when the object
is built, so a bad setting fails with a sentence naming it before anything is compiled.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._controller import EQ19_VARIANTS, FASController
from ._disturbance import paper_disturbance
from ._gains import (
    GAIN_METHODS,
    P_METHODS,
    FASGains,
    check_condition1,
    check_lemma2_V,
    check_poles,
    design_gains,
)
from ._plant import PlantParams
from ._reference import PaperReference
from ._spec import nearest
from .errors import ConfigError, ConfigTypeError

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
        lyapunov_q: the scale q of Q = q I.
    Robust compensator:
        robust: include -(rho^2/4 eps) P_L^T e. epsilon: eps > 0. rho: (rho1, rho2).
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
    robust: bool = True
    epsilon: float = 1e-5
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
        for name in ("mass", "inertia", "gravity", "mu", "epsilon", "lyapunov_q",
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


def design(cfg: Config) -> FASGains:
    """Gain design for ``cfg``: Lemma 2 gains, P, and the compensated rows K (both channels).

    Computed once, in float64 whatever the rollout precision (so float32 rollouts get
    accurately designed gains); the leaves are NumPy arrays. For gradients with respect to the
    poles, eps or mu, call :func:`fasjax.design_gains` on traced values instead.
    """
    with jax.enable_x64(True):
        def arr(v: Any) -> Any:
            a = np.asarray(v)
            return jnp.asarray(a, jnp.complex128 if np.iscomplexobj(a) else jnp.float64)

        gains = design_gains(arr(cfg.x_poles), arr(cfg.z_poles), mu=arr(cfg.mu),
                             epsilon=arr(cfg.epsilon), rho=arr(cfg.rho), robust=cfg.robust,
                             p_method=cfg.p_method, q=arr(cfg.lyapunov_q), x_Z=arr(cfg.x_Z),
                             z_Z=arr(cfg.z_Z), gain_method=cfg.gain_method)
        return jax.tree_util.tree_map(np.asarray, gains)


def controller_from_gains(cfg: Config, gains: FASGains) -> FASController:
    """The FAS controller for ``cfg``'s model and reference with the designed ``gains``."""
    return FASController(Kx=gains.x.K, Kz=gains.z.K, gravity=np.asarray(cfg.gravity),
                         reference=cfg.reference, eq19=cfg.eq19,
                         cos_min=math.cos(cfg.theta_limit), r1_min=cfg.r1_min)


def make_controller(cfg: Config) -> FASController:
    """The FAS controller of ``cfg``: callable as ``ctrl(state[6], t) -> [u1, u2]``."""
    return controller_from_gains(cfg, design(cfg))


ControllerFactory = Callable[[Config], Any]
