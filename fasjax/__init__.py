"""fasjax: a differentiable, batched JAX simulator of a planar quadrotor under the robust
fully-actuated-system (FAS) trajectory-tracking controller, with gain tuning.

Data flow: configuration (:func:`paper_setup`, :class:`Config`) -> gain design
(:func:`design`, :func:`design_gains`) -> controller (:func:`make_controller`) -> rollout
(:func:`simulate`, :func:`simulate_batch`, :func:`rollout`) -> metrics -> report.
"""

from . import families
from ._config import (
    GAIN_PRESETS,
    PRINTED_X_POLES,
    PRINTED_Z_POLES,
    STATED_X_POLES,
    STATED_Z_POLES,
    Config,
    controller_from_gains,
    design,
    make_controller,
    paper_setup,
)
from ._controller import (
    Controller,
    ControlOutput,
    FASController,
    FASTerms,
    fas_inputs,
    fas_law,
)
from ._derivatives import time_derivatives
from ._disturbance import (
    BandLimited,
    Bias,
    Disturbance,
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
    design_channel,
    design_gains,
    eigvec_P,
    lemma2_gains,
    lemma2_V,
    lyapunov_P,
    p_last_column,
)
from ._io import (
    atomic_write_json,
    atomic_write_npz,
    atomic_write_text,
    load_gains,
    save_gains,
)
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
from ._rollout import CPU_COMPILER_OPTIONS, Options, Scenario, Shared
from ._sensor import SensorNoise
from ._simulate import (
    make_scenarios,
    make_shared,
    rollout,
    simulate,
    simulate_batch,
    steps_for,
)

__version__ = "0.1.0"

__all__ = [
    "GAIN_PRESETS", "PRINTED_X_POLES", "PRINTED_Z_POLES", "STATED_X_POLES", "STATED_Z_POLES",
    "Config", "controller_from_gains", "design", "make_controller", "paper_setup",
    "ControlOutput", "Controller", "FASController", "FASTerms", "fas_inputs", "fas_law",
    "time_derivatives",
    "BandLimited", "Bias", "Disturbance", "Gust", "NoDisturbance", "Sinusoid", "Step", "SumOf",
    "paper_disturbance", "families", "SensorNoise",
    "ChannelGains", "FASGains", "characteristic_coefficients", "companion", "compensator_gain",
    "condition1_margin", "design_channel", "design_gains", "eigvec_P", "lemma2_gains",
    "lemma2_V", "lyapunov_P", "p_last_column", "METRIC_DOCS", "Certificate", "lyapunov_value",
    "theorem1_envelope", "INPUT_NAMES", "STATE_NAMES", "PlantParams", "inputs_from_thrusts",
    "plant_rhs", "plant_rhs_thrusts", "thrusts_from_inputs", "CallableReference",
    "FigureEight", "PaperReference", "Setpoint", "reference_derivatives", "BatchResult",
    "SimulationResult", "CPU_COMPILER_OPTIONS", "Options", "Scenario", "Shared",
    "make_scenarios", "make_shared",
    "rollout", "simulate", "simulate_batch", "steps_for", "atomic_write_json",
    "atomic_write_npz", "atomic_write_text", "load_gains", "save_gains",
]

from . import baselines, controllers, sweep  # noqa: E402  (they build on the names above)

__all__ += ["baselines", "controllers", "sweep"]
