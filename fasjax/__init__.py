"""fasjax: a differentiable, batched JAX simulator of a planar quadrotor under the robust
fully-actuated-system (FAS) trajectory-tracking controller, with gain tuning.

Data flow: configuration (:func:`paper_setup`, :class:`Config`) -> gain design
(:func:`design`, :func:`design_gains`) -> controller (:func:`make_controller`) -> rollout
(:func:`simulate`, :func:`simulate_batch`, :func:`rollout`) -> metrics -> report.
"""

from . import errors, families
from ._config import (
    GAIN_PRESETS,
    PRINTED_X_POLES,
    PRINTED_Z_POLES,
    STATED_X_POLES,
    STATED_Z_POLES,
    Config,
    paper_setup,
)
from ._controller import (
    Controller,
    ControlOutput,
    FASController,
    controller_from_gains,
    fas_law,
    make_controller,
)
from ._disturbance import (
    BandLimited,
    Bias,
    Disturbance,
    FourierSeries,
    Gust,
    NoDisturbance,
    Sinusoid,
    Step,
    SumOf,
    paper_disturbance,
)
from ._gains import (
    ChannelGains,
    FASGains,
    characteristic_coefficients,
    companion,
    compensator_gain,
    condition1_margin,
    design,
    design_channel,
    design_gains,
    eigvec_P,
    lemma2_gains,
    lemma2_V,
    lyapunov_P,
    p_last_column,
)
from ._io import load_gains, save_gains
from ._metrics import METRIC_DOCS, Certificate, lyapunov_value, theorem1_envelope
from ._plant import (
    INPUT_NAMES,
    STATE_NAMES,
    PlantParams,
    inputs_from_thrusts,
    plant_rhs,
    plant_rhs_thrusts,
    thrusts_from_inputs,
)
from ._reference import (
    CallableReference,
    FigureEight,
    PaperReference,
    Setpoint,
    reference_derivatives,
)
from ._results import BatchResult, SimulationResult
from ._rollout import Options, Scenario, Shared
from ._sensor import SensorNoise
from ._simulate import (
    make_scenarios,
    make_shared,
    rollout,
    simulate,
    simulate_batch,
    steps_for,
)
from .errors import ConfigError, FasjaxError, ResultsFolderError, SpecError

__version__ = "0.1.0"

#: what a user calls; internals (atomic writes, compiler options, adjoint hooks, the law's
#: intermediate terms) stay importable from their modules
__all__ = [
    # the paper's setup and the configuration
    "Config", "paper_setup", "GAIN_PRESETS", "PRINTED_X_POLES", "PRINTED_Z_POLES",
    "STATED_X_POLES", "STATED_Z_POLES",
    # gain design (Lemma 2, Condition 1, eq. 28, eq. 30)
    "design", "design_gains", "design_channel", "FASGains", "ChannelGains", "lemma2_gains",
    "lemma2_V", "characteristic_coefficients", "companion", "condition1_margin",
    "lyapunov_P", "eigvec_P", "p_last_column", "compensator_gain",
    # controllers
    "make_controller", "controller_from_gains", "FASController", "Controller",
    "ControlOutput", "fas_law",
    # rollouts and their options
    "simulate", "simulate_batch", "rollout", "make_scenarios", "make_shared", "Options",
    "Scenario", "Shared", "steps_for",
    # results and metrics
    "SimulationResult", "BatchResult", "METRIC_DOCS", "Certificate", "lyapunov_value",
    "theorem1_envelope",
    # plant, reference, disturbances, sensors
    "PlantParams", "plant_rhs", "plant_rhs_thrusts", "thrusts_from_inputs",
    "inputs_from_thrusts", "STATE_NAMES", "INPUT_NAMES", "PaperReference", "FigureEight",
    "Setpoint", "CallableReference", "reference_derivatives", "Disturbance",
    "NoDisturbance", "Sinusoid", "Bias", "Step", "Gust", "BandLimited", "SumOf", "FourierSeries",
    "paper_disturbance", "SensorNoise", "families",
    # gains files
    "load_gains", "save_gains",
    # errors
    "errors", "FasjaxError", "SpecError", "ConfigError", "ResultsFolderError",
]

from . import baselines, compare, controllers, falsify, sweep  # noqa: E402  (they build on the above)

__all__ += ["baselines", "compare", "controllers", "falsify", "sweep"]
