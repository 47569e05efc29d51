"""Every choice the paper leaves unstated, gathered in one validated, JSON-friendly object.

Section 5 states the plant, the disturbance, the reference, eps, rho and the gains, but not
the initial state, the horizon, mu, the choice of P or the integrator. :class:`ReproduceSettings`
holds the project's defaults for all of them (justified in :data:`JUSTIFICATIONS`), and
:func:`base_config` turns them into the :class:`fasjax.Config` at the top of the data flow.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Any

import jax
import numpy as np

from .._config import GAIN_PRESETS, Config, paper_setup
from .._io import load_gains
from .._reference import reference_derivatives
from .._simulate import steps_for

#: the paper's reported reductions of max|e_x| and max|e_z| (Section 5), in percent
PAPER_REDUCTIONS: dict[str, float] = {"max_abs_ex": 40.9, "max_abs_ez": 53.0}

#: named initial states (see :func:`initial_state`)
INITIAL_STATES: tuple[str, ...] = ("on_reference", "hover_start", "rest_origin", "perturbed")

#: offset added to the on-reference state for "perturbed": x, z (m), theta (rad), rates
PERTURBATION: tuple[float, ...] = (0.1, -0.1, 0.2, 0.0, 0.0, 0.0)

INITIAL_STATE_DOCS: dict[str, str] = {
    "on_reference": "exactly on the reference at t = 0: position, velocity, and the attitude "
                    "theta*, theta*' that the flat outputs imply (zero initial error)",
    "hover_start": "hovering at rest at the reference's start point (x*(0), z*(0)): "
                   "z on the reference, x 1 m/s slower than x*'(0)",
    "rest_origin": "at rest at the origin (x = z = 0): a 1 m initial z-error",
    "perturbed": "on the reference plus (+0.1 m, -0.1 m, +0.2 rad, 0, 0, 0)",
}

JUSTIFICATIONS: dict[str, str] = {
    "initial_state": "on_reference: with zero initial error the maximum errors measure only "
                     "the disturbance response, which is what the compensator is for; any "
                     "start with a z-error larger than that response makes max|e_z| = "
                     "|e_z(0)| in both cases (0 % reduction), which the paper's 53.0 % rules "
                     "out; and it keeps |u1|, |u2| <= 50 (Assumption 2). The other starts "
                     "are in the sensitivity table.",
    "t_final": "20 s: about three periods of the 2 pi s reference, long enough for the "
               "slowest designed mode (-1 1/s) to decay by e^-20.",
    "dt": "1 ms: RK4 is accurate to about 1e-6 relative on the compensated x-loop's fastest "
          "mode (about -256 1/s, |lambda dt| = 0.26, inside RK4's stability region).",
    "integrator": "classical RK4 at a fixed step, the controller evaluated in every stage "
                  "(continuous time, as in the paper's analysis).",
    "mu": "1.0 1/s: the middle of the range 0 < mu < 2 that Condition 1 allows for the "
          "printed gains (Re lambda <= -1).",
    "p_method": "lyapunov with Q = I: (Phi + mu/2 I)^T P + P (Phi + mu/2 I) = -I, the "
                "textbook way to satisfy eq. (28).",
    "gains": "printed: the gains printed in Section 5 (eigenvalues {-1,-1.5,-2,-2.5}, "
             "{-1,-1.5}); those of F as stated (x10) are in the sensitivity table.",
    "eq19": "corrected (paper-notes item 2); the printed form is measured by --audit.",
    "dtype": "float64: the metrics then do not depend on rounding (float32 agrees to about "
             "4 digits).",
}


@dataclasses.dataclass(frozen=True)
class ReproduceSettings:
    """The settings of one reproduction of Section 5 (defaults: the project's choices).

    Attributes:
        t_final: horizon in s. dt: RK4 step in s. save_every: figure sampling in steps.
        initial_state: one of :data:`INITIAL_STATES`, or "custom" with ``x0`` given.
        x0: explicit initial state (x, z, theta, xdot, zdot, thetadot) or None.
        gains: "printed" or "stated" (the paper's two gain sets).
        mu: certificate decay rate in 1/s. p_method: "lyapunov" or "eigvec".
        lyapunov_q: scale q of Q = q I. eq19: "corrected" or "printed".
        saturate: clip the inputs to |u| <= 50 before they reach the plant.
        dtype: "float64" or "float32".
        gains_file: a tuned-gains file (``fj.save_gains`` format), added as a case "tuned".
        compare: add the registered baseline controllers as further cases.
        sensitivity: run the sensitivity table. sensitivity_t_final: its horizon (None: t_final).
        full: the larger sensitivity study (finer mu grid, eq. 19 as printed, 16 random starts).
        tolerance_pp: how close (percentage points) a reduction must be to count as reproduced.
        dpi: figure resolution (>= 150).
    """

    t_final: float = 20.0
    dt: float = 1e-3
    save_every: int = 5
    initial_state: str = "on_reference"
    x0: tuple[float, ...] | None = None
    gains: str = "printed"
    mu: float = 1.0
    p_method: str = "lyapunov"
    lyapunov_q: float = 1.0
    eq19: str = "corrected"
    saturate: bool = False
    dtype: str = "float64"
    gains_file: str | None = None
    compare: bool = False
    sensitivity: bool = True
    sensitivity_t_final: float | None = None
    full: bool = False
    tolerance_pp: float = 2.0
    dpi: int = 200

    def __post_init__(self) -> None:
        for name in ("t_final", "dt", "mu", "lyapunov_q", "tolerance_pp"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not self.dt < self.t_final:
            raise ValueError(f"dt = {self.dt} s must be smaller than t_final = {self.t_final} s")
        if not 1e-6 <= self.dt <= 0.05:
            raise ValueError(f"dt must lie in [1e-6, 0.05] s, got {self.dt!r}")
        if self.t_final > 600:
            raise ValueError(f"t_final must be <= 600 s, got {self.t_final!r}")
        if self.sensitivity_t_final is not None:
            v = self.sensitivity_t_final
            if not isinstance(v, int | float) or not math.isfinite(v) or not 0 < v <= 600:
                raise ValueError(f"sensitivity_t_final must lie in (0, 600] s, got {v!r}")
        if not isinstance(self.save_every, int) or self.save_every < 1:
            raise ValueError(f"save_every must be a positive integer, got {self.save_every!r}")
        if not isinstance(self.dpi, int) or not 150 <= self.dpi <= 1200:
            raise ValueError(f"dpi must be an integer in [150, 1200], got {self.dpi!r}")
        if self.initial_state not in INITIAL_STATES + ("custom",):
            raise ValueError(f"initial_state must be one of {INITIAL_STATES + ('custom',)}, "
                             f"got {self.initial_state!r}")
        if self.x0 is not None:
            x0 = tuple(float(v) for v in self.x0)
            if len(x0) != 6 or not all(math.isfinite(v) for v in x0):
                raise ValueError(f"x0 must be 6 finite numbers (x, z, theta, xdot, zdot, "
                                 f"thetadot), got {self.x0!r}")
            object.__setattr__(self, "x0", x0)
            object.__setattr__(self, "initial_state", "custom")
        elif self.initial_state == "custom":
            raise ValueError("initial_state='custom' needs x0")
        if self.gains not in GAIN_PRESETS:
            raise ValueError(f"gains must be one of {tuple(GAIN_PRESETS)}, got {self.gains!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        if self.gains_file is not None and not pathlib.Path(self.gains_file).is_file():
            raise FileNotFoundError(f"gains file {self.gains_file!r} does not exist")
        n = steps_for(self.t_final, self.dt)
        if n % self.save_every:
            raise ValueError(f"save_every = {self.save_every} must divide the number of steps "
                             f"{n} (t_final / dt)")
        steps_for(self.sens_t_final, self.dt, name="sensitivity_t_final")
        base_config(self)  # p_method, eq19, Condition 1 for mu: checked by Config

    @property
    def sens_t_final(self) -> float:
        """The sensitivity study's horizon in s."""
        return self.t_final if self.sensitivity_t_final is None else self.sensitivity_t_final

    def replace(self, **changes: Any) -> ReproduceSettings:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def base_config(settings: ReproduceSettings, gains: str | None = None) -> Config:
    """The paper's Section 5 configuration with the settings' design choices (robust on)."""
    return paper_setup(settings.gains if gains is None else gains, mu=settings.mu,
                       p_method=settings.p_method, lyapunov_q=settings.lyapunov_q,
                       eq19=settings.eq19, saturate=settings.saturate)


def tuned_config(settings: ReproduceSettings) -> Config | None:
    """The configuration with the tuned gains of ``settings.gains_file`` (or None)."""
    if settings.gains_file is None:
        return None
    return base_config(settings).replace(**load_gains(settings.gains_file))


def reference_state(cfg: Config, t: float = 0.0) -> np.ndarray:
    """The state that lies exactly on the reference at time ``t`` (s).

    Differential flatness of eqs. (1)-(2) with d = 0: ``u1 sin(theta) = x*''``,
    ``u1 cos(theta) = g + z*''``, so ``theta* = atan2(x*'', g + z*'')`` and
    ``theta*' = (x*''' (g + z*'') - x*'' z*''') / ((g + z*'')^2 + x*''^2)``.
    """
    with jax.enable_x64(True):
        r = np.asarray(reference_derivatives(cfg.reference, np.float64(t)), dtype=float)
    ax, az = r[0, 2], cfg.gravity + r[1, 2]
    theta = math.atan2(ax, az)
    theta_dot = (r[0, 3] * az - ax * r[1, 3]) / (az * az + ax * ax)
    return np.array([r[0, 0], r[1, 0], theta, r[0, 1], r[1, 1], theta_dot])


def initial_state(name: str, cfg: Config) -> np.ndarray:
    """One of the named initial states of :data:`INITIAL_STATES` for ``cfg``'s reference."""
    on_ref = reference_state(cfg, 0.0)
    if name == "on_reference":
        return on_ref
    if name == "hover_start":
        return np.array([on_ref[0], on_ref[1], 0.0, 0.0, 0.0, 0.0])
    if name == "rest_origin":
        return np.zeros(6)
    if name == "perturbed":
        return on_ref + np.asarray(PERTURBATION)
    raise ValueError(f"initial state must be one of {INITIAL_STATES}, got {name!r}")


def chosen_x0(settings: ReproduceSettings) -> np.ndarray:
    """The initial state of the main runs."""
    if settings.x0 is not None:
        return np.asarray(settings.x0, dtype=float)
    return initial_state(settings.initial_state, base_config(settings))


def dtype_of(settings: ReproduceSettings) -> Any:
    return np.float64 if settings.dtype == "float64" else np.float32
