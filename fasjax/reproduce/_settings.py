"""Every choice the paper leaves unstated, gathered in one validated, JSON-friendly object.

Section 5 states the plant, the disturbance, the reference, eps, rho and the gains, but not
the initial state, the horizon, mu, the choice of P or the integrator. :class:`ReproduceSettings`
holds the project's defaults for all of them (justified in :data:`JUSTIFICATIONS`), and
:func:`base_config` turns them into the :class:`fasjax.Config` at the top of the data flow.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from .. import _budget, _spec
from .._config import GAIN_PRESETS, Config, paper_setup
from .._io import load_gains
from .._reference import state_on_reference
from .._simulate import steps_for
from .._spec import PRECISIONS
from ..errors import SpecError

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
    "eq19": "corrected (docs/paper-notes.md item 2); the printed form is measured by --audit.",
    "precision": "float64: the metrics then do not depend on rounding (float32 agrees to about "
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
        precision: "float64" or "float32".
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
    precision: str = "float64"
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
                raise SpecError(f"{name} must be a finite number > 0, got {v!r}")
        if not self.dt < self.t_final:
            raise SpecError(f"dt = {self.dt} s must be smaller than t_final = {self.t_final} s")
        if not 1e-6 <= self.dt <= 0.05:
            raise SpecError(f"dt must lie in [1e-6, 0.05] s, got {self.dt!r}")
        if self.t_final > 600:
            raise SpecError(f"t_final must be <= 600 s, got {self.t_final!r}")
        if self.sensitivity_t_final is not None:
            v = self.sensitivity_t_final
            if not isinstance(v, int | float) or not math.isfinite(v) or not 0 < v <= 600:
                raise SpecError(f"sensitivity_t_final must lie in (0, 600] s, got {v!r}")
        if not isinstance(self.save_every, int) or self.save_every < 1:
            raise SpecError(f"save_every must be a positive integer, got {self.save_every!r}")
        if not isinstance(self.dpi, int) or not 150 <= self.dpi <= 1200:
            raise SpecError(f"dpi must be an integer in [150, 1200], got {self.dpi!r}")
        if self.initial_state not in INITIAL_STATES + ("custom",):
            raise SpecError(f"initial_state must be one of {INITIAL_STATES + ('custom',)}, "
                             f"got {self.initial_state!r}")
        if self.x0 is not None:
            x0 = tuple(float(v) for v in self.x0)
            if len(x0) != 6 or not all(math.isfinite(v) for v in x0):
                raise SpecError(f"x0 must be 6 finite numbers (x, z, theta, xdot, zdot, "
                                 f"thetadot), got {self.x0!r}")
            object.__setattr__(self, "x0", x0)
            object.__setattr__(self, "initial_state", "custom")
        elif self.initial_state == "custom":
            raise SpecError("initial_state='custom' needs x0")
        if self.gains not in GAIN_PRESETS:
            raise SpecError(f"gains must be one of {tuple(GAIN_PRESETS)}, got {self.gains!r}")
        if self.precision not in PRECISIONS:
            raise SpecError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.gains_file is not None:
            load_gains(self.gains_file)  # missing, a folder, not JSON, bad gains: one line
        n = steps_for(self.t_final, self.dt)
        if n % self.save_every:
            raise SpecError(f"save_every = {self.save_every} must divide the number of steps "
                            f"{n} (t_final / dt)")
        steps_for(self.sens_t_final, self.dt, name="sensitivity_t_final")
        base_config(self)  # p_method, eq19, Condition 1 for mu: checked by Config
        _budget.check(estimate(self))

    @property
    def sens_t_final(self) -> float:
        """The sensitivity study's horizon in s."""
        return self.t_final if self.sensitivity_t_final is None else self.sensitivity_t_final

    def replace(self, **changes: Any) -> ReproduceSettings:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


#: the sensitivity table's runs per gain set and eq. (19) form (nominal, 2 P methods x the
#: mu fractions), and its starts (the named ones; with ``full`` also 16 random ones)
SENSITIVITY_RUNS = {False: 1 + 2 * 5, True: 1 + 2 * 11}
SENSITIVITY_STARTS = {False: len(INITIAL_STATES), True: len(INITIAL_STATES) + 16}


def estimate(settings: ReproduceSettings) -> _budget.Estimate:
    """What a reproduction costs: each case's trajectory (kept every ``save_every`` steps, in
    memory until the figures are drawn; the registered baselines too with ``compare``) and
    the sensitivity table's batches."""
    from ..controllers import controller_names

    cases = 2 + (settings.gains_file is not None) + (
        sum(n not in ("fas", "fas_nominal") for n in controller_names()) if settings.compare
        else 0)
    n = _budget.steps(settings.t_final, settings.dt)
    work = [(cases, n, 1.0)]
    if settings.sensitivity:
        runs = (2 + (settings.gains_file is not None)) * (2 if settings.full else 1) * \
            SENSITIVITY_RUNS[settings.full]
        work.append((runs * SENSITIVITY_STARTS[settings.full],
                     _budget.steps(settings.sens_t_final, settings.dt), 1.0))
    samples = n / settings.save_every + 1
    memory = _budget.RUNTIME_BYTES + 2 * cases * samples * _budget.SAMPLE_BYTES
    c = _budget.count_text
    return _budget.estimate(
        "reproduce", work, peak_bytes=memory,
        detail=f"{cases} case(s) x {c(n)} steps, kept every {settings.save_every}"
               + (", and the sensitivity table" if settings.sensitivity else ""))


#: the settings a reproduce spec may hold: the fields of :class:`ReproduceSettings`
SETTING_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ReproduceSettings))
_FLOATS = ("t_final", "dt", "mu", "lyapunov_q", "tolerance_pp", "sensitivity_t_final")
_INTS = ("save_every", "dpi")
_BOOLS = ("saturate", "compare", "sensitivity", "full")


def settings_from_dict(doc: Mapping[str, Any], base_dir: str | os.PathLike = ".",
                       where: str = "spec") -> ReproduceSettings:
    """Validated settings from a mapping (a parsed TOML spec, command-line overrides):
    unknown names refused with the nearest valid one, every value typed strictly; a relative
    ``gains_file`` is found from ``base_dir``."""
    doc = _spec.table(where, doc)
    _spec.check_keys(where, doc, SETTING_NAMES)
    kw: dict[str, Any] = {}
    for key, value in doc.items():
        if value is None and key in ("x0", "gains_file", "sensitivity_t_final"):
            kw[key] = None
        elif key in _FLOATS:
            kw[key] = _spec.number(key, value)
        elif key in _INTS:
            kw[key] = _spec.integer(key, value)
        elif key in _BOOLS:
            kw[key] = _spec.boolean(key, value)
        elif key == "x0":
            kw[key] = tuple(_spec.vector("x0", value, 6)) if isinstance(value, list | tuple) \
                else _spec.vector("x0", [value], 6)
        elif key == "gains_file":
            path = pathlib.Path(_spec.string(key, value))
            kw[key] = str(path if path.is_absolute() else pathlib.Path(base_dir) / path)
        else:
            kw[key] = _spec.string(key, value)
    return ReproduceSettings(**kw)


def load_settings(path: str | os.PathLike | None = None,
                  overrides: Mapping[str, Any] | None = None) -> ReproduceSettings:
    """The settings of a reproduce spec file (None: the defaults) with ``overrides`` (e.g.
    from the command line; None values are ignored) applied."""
    doc: dict[str, Any] = {}
    base = pathlib.Path(".")
    if path is not None:
        doc, _ = _spec.read_toml(path, "reproduce spec")
        base = pathlib.Path(path).parent
    doc.update({k: v for k, v in (overrides or {}).items() if v is not None})
    with _spec.in_file(path):
        return settings_from_dict(doc, base)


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
    """The state that lies exactly on ``cfg``'s reference at time ``t`` (s)
    (:func:`fasjax._reference.state_on_reference`)."""
    return state_on_reference(cfg.reference, cfg.gravity, t)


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
    raise SpecError(f"initial state must be one of {INITIAL_STATES}, got {name!r}")


def chosen_x0(settings: ReproduceSettings) -> np.ndarray:
    """The initial state of the main runs."""
    if settings.x0 is not None:
        return np.asarray(settings.x0, dtype=float)
    return initial_state(settings.initial_state, base_config(settings))


def dtype_of(settings: ReproduceSettings) -> Any:
    return np.float64 if settings.precision == "float64" else np.float32
