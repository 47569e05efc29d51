"""Baseline controllers on the same footing as the FAS controller.

* :func:`cascaded_controller`: hierarchical position PID (or PD) / attitude PD, gains matched
  to the FAS design's dominant poles (registered as ``"cascaded_pid"``, ``"cascaded_pd"``).
* :func:`eso_fas_controller`: the FAS structure with the input derivatives and the lumped
  disturbances estimated by extended state observers (``"eso_fas"``, ``"eso_fas_r1"``).

Both follow the :class:`fasjax.Controller` interface (``init``/``step``; integrator and
observer states are carried and integrated by the rollout), so ``fj.simulate``,
``fj.simulate_batch``, sweeps and reports run them unchanged, under ``jit`` and ``vmap``.
Each constructor checks the closed loop's stability on its linearisation about hover.
Importing this package registers them in :mod:`fasjax.controllers`.
"""

from ..controllers import register_controller
from ._cascaded import (
    THRUST_MODES,
    CascadedController,
    CascadedGains,
    atan2_derivatives,
    cascaded_controller,
    design_cascaded,
    dominant_poles,
    polynomial_gains,
)
from ._eso_fas import (
    DEFAULT_BANDWIDTH,
    DEFAULT_DERIVATIVE_BANDWIDTH,
    DERIVATIVE_SOURCES,
    EsoFasController,
    EsoFasParams,
    EsoState,
    eso_fas_controller,
    theta_ddot_eq12,
)
from ._linearise import (
    HoverLinearisation,
    check_hover_stability,
    linearise_at_hover,
    sampled_closed_loop,
)
from ._observer import bandwidth_gains, check_bandwidth, eso

register_controller(
    "cascaded_pid", lambda cfg: cascaded_controller(cfg),
    "cascaded position PID + attitude PD, outer poles = the FAS design's dominant poles")
register_controller(
    "cascaded_pd", lambda cfg: cascaded_controller(cfg, integral=False),
    "cascaded position PD + attitude PD, outer poles = the FAS design's dominant poles")
register_controller(
    "eso_fas", lambda cfg: eso_fas_controller(cfg),
    "FAS law with u1', u1'' from an observer chain on u1 and ESO disturbance estimates")
register_controller(
    "eso_fas_r1", lambda cfg: eso_fas_controller(cfg, derivatives="r1"),
    "FAS law with R1', R1'' from an observer chain on R1 and ESO disturbance estimates")

__all__ = [
    "THRUST_MODES", "CascadedController", "CascadedGains", "atan2_derivatives",
    "cascaded_controller", "design_cascaded", "dominant_poles", "polynomial_gains",
    "DEFAULT_BANDWIDTH", "DEFAULT_DERIVATIVE_BANDWIDTH", "DERIVATIVE_SOURCES",
    "EsoFasController", "EsoFasParams", "EsoState", "eso_fas_controller", "theta_ddot_eq12",
    "HoverLinearisation", "check_hover_stability", "linearise_at_hover",
    "sampled_closed_loop", "bandwidth_gains", "check_bandwidth", "eso",
]
