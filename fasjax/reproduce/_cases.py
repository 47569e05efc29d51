"""The main runs of Section 5: the FAS law with and without the robust compensator (and,
on request, tuned gains and the registered baseline controllers), one trajectory each.

Data flow: settings -> :class:`fasjax.Config` -> :func:`fasjax.simulate` -> :class:`Case`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from .._config import Config
from .._results import SimulationResult
from .._simulate import simulate
from ..controllers import controller_names, describe_controllers, get_controller
from ._settings import ReproduceSettings, base_config, chosen_x0, dtype_of, tuned_config

#: the paper's two cases, always run
PAPER_CASES: tuple[str, ...] = ("nominal", "robust")
#: registered controllers that are the paper's own law (not baselines)
FAS_CONTROLLERS: tuple[str, ...] = ("fas", "fas_nominal")

#: metrics copied into summary.json for every case
CASE_METRICS: tuple[str, ...] = (
    "max_abs_ex", "max_abs_ez", "rms_ex", "rms_ez", "max_abs_ex_tail", "max_abs_ez_tail",
    "peak_u1", "peak_u2", "min_thrust", "bound_violation", "max_bound_excess",
    "violation_fraction", "failed", "t_fail", "theorem1_ratio_x", "theorem1_ratio_z",
    "V_x_tail_max", "V_z_tail_max", "psi_x_max", "psi_z_max", "phi_x_max")

Progress = Callable[[str], None]


@dataclasses.dataclass(frozen=True, eq=False)
class Case:
    """One simulated case: its name, legend label, configuration and time response.

    ``controller`` is the registered controller name for a baseline, else None (FAS law).
    """

    name: str
    label: str
    cfg: Config
    result: SimulationResult
    controller: str | None = None

    def metrics(self) -> dict[str, Any]:
        """The summary metrics of this case (Python scalars)."""
        out: dict[str, Any] = {}
        for k in CASE_METRICS:
            v = self.result.metrics[k]
            out[k] = bool(v) if k in ("failed", "bound_violation") else float(v)
        return out


def baseline_names() -> tuple[str, ...]:
    """Registered controllers other than the paper's own FAS law."""
    return tuple(n for n in controller_names() if n not in FAS_CONTROLLERS)


def simulate_case(settings: ReproduceSettings, cfg: Config, controller: Any = None) -> \
        SimulationResult:
    """One trajectory of the main runs (RK4, full diagnostics) at the settings' precision."""
    with jax.enable_x64(settings.precision == "float64"):
        return simulate(cfg, chosen_x0(settings), t_final=settings.t_final, dt=settings.dt,
                        save_every=settings.save_every, controller=controller,
                        diagnostics="full", dtype=dtype_of(settings))


def case_configs(settings: ReproduceSettings) -> dict[str, Config]:
    """The configuration of each FAS case: nominal, robust, and tuned if a gains file is set."""
    robust = base_config(settings)
    out = {"nominal": robust.replace(robust=False), "robust": robust}
    tuned = tuned_config(settings)
    if tuned is not None:
        out["tuned"] = tuned
    return out


CASE_LABELS: dict[str, str] = {
    "nominal": "without compensator (basic FAS)",
    "robust": "with robust compensator",
    "tuned": "with compensator, tuned gains",
}


def case_count(settings: ReproduceSettings) -> int:
    """How many cases :func:`run_cases` simulates."""
    return len(case_configs(settings)) + (len(baseline_names()) if settings.compare else 0)


def run_cases(settings: ReproduceSettings, progress: Progress | None = None,
              on_case: Callable[[Case], None] | None = None) -> list[Case]:
    """Simulate every case of the reproduction (see :data:`PAPER_CASES`); ``progress``
    hears what starts, ``on_case`` each case once simulated."""
    say = progress or (lambda msg: None)
    done = on_case or (lambda case: None)
    cases = []
    for name, cfg in case_configs(settings).items():
        say(f"simulating '{name}' ({CASE_LABELS[name]})")
        cases.append(Case(name, CASE_LABELS[name], cfg, simulate_case(settings, cfg)))
        done(cases[-1])
    if settings.compare:
        cfg = base_config(settings)
        docs = describe_controllers()
        for name in baseline_names():
            say(f"simulating baseline '{name}'")
            ctrl = get_controller(name, cfg)
            label = f"baseline {name}" + (f" ({docs[name]})" if docs.get(name) else "")
            cases.append(Case(name, label, cfg, simulate_case(settings, cfg, ctrl), name))
            done(cases[-1])
    return cases


def reduction_percent(with_: float, without: float) -> float:
    """100 (1 - with/without): how much smaller ``with_`` is than ``without``, in percent."""
    if not np.isfinite(without) or without <= 0:
        return float("nan")
    return 100.0 * (1.0 - with_ / without)
