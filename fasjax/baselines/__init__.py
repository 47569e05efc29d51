"""Baseline controllers on the same footing as the FAS controller.

* :func:`cascaded_controller`: hierarchical position PID / attitude PD (``"cascaded_pid"``,
  ``"cascaded_pd"``).
* :func:`eso_fas_controller`: the FAS structure with the input derivatives and the lumped
  disturbances estimated by extended state observers (``"eso_fas"``).

Both follow the :class:`fasjax.Controller` interface (``init``/``step``, state carried by the
rollout), so ``fj.simulate``, ``fj.simulate_batch``, sweeps and reports run them unchanged.
Importing this package registers them in :mod:`fasjax.controllers`.
"""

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
from ._linearise import (
    HoverLinearisation,
    check_hover_stability,
    linearise_at_hover,
    sampled_closed_loop,
)
from ._observer import bandwidth_gains, check_bandwidth, eso3

__all__ = [
    "THRUST_MODES", "CascadedController", "CascadedGains", "atan2_derivatives",
    "cascaded_controller", "design_cascaded", "dominant_poles", "polynomial_gains",
    "HoverLinearisation", "check_hover_stability", "linearise_at_hover",
    "sampled_closed_loop", "bandwidth_gains", "check_bandwidth", "eso3",
]
