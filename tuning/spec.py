"""The tuning spec: a TOML file of sections, every setting validated before anything runs.

Unknown sections or settings are errors that name the nearest known one. The spec's hash
(:func:`spec_hash`) identifies a run: a checkpoint written for another spec is refused.
See ``examples/tune_default.toml`` for every setting with its default and unit.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Mapping
from typing import Any

from fasjax import PRINTED_X_POLES, PRINTED_Z_POLES, _budget, _spec
from fasjax._simulate import steps_for
from fasjax.errors import FasjaxError, SpecError, SpecTypeError
from fasjax.falsify import OPTIMIZERS as SEARCH_OPTIMIZERS


@dataclasses.dataclass(frozen=True)
class Design:
    """Fixed design choices: mu (1/s, the starting value if tuned), rho = (rho1, rho2),
    the robust compensator on/off, P by "lyapunov" or "eigvec"."""

    mu: float = 1.0
    rho: tuple = (0.2, 0.02)
    robust: bool = True
    p_method: str = "lyapunov"


@dataclasses.dataclass(frozen=True)
class Params:
    """The starting point and the parametrisation: the one definition of the settings that
    :class:`tuning.params.PoleMap` reads (it holds this object).

    Attributes:
        x_poles, z_poles: the starting F eigenvalues (1/s) of the x (4) and z (2) subsystems.
        epsilon: the starting (or, when not tuned, fixed) eps of both channels, in the units
            of V (Theorem 1); ``epsilon_x``, ``epsilon_z`` (None: ``epsilon``) per channel.
        x_form, z_form: "real" (x: 4 real eigenvalues, z: 2) or "complex" (x: two conjugate
            pairs, z: one pair).
        gap_map: "abs", "softplus" or "log" (the gap function g).
        margin: 1/s kept between the rightmost real part and Condition 1's line -mu/2.
        min_gap: 1/s, the least separation of the real parts (and 2 x the least |Im|).
        tune_epsilon: eps is a parameter (else fixed at its starting value).
        per_channel_epsilon: eps_x and eps_z are two parameters (else one eps for both).
        tune_mu: mu is a parameter (else fixed at its starting value).
        tune_Q: the Lyapunov weights Q_x and Q_z are parameters (Cholesky factors, Q_00 = 1;
            else fixed).
    """

    x_poles: tuple = PRINTED_X_POLES
    z_poles: tuple = PRINTED_Z_POLES
    epsilon: float = 1e-5
    epsilon_x: Any = None
    epsilon_z: Any = None
    x_form: str = "real"
    z_form: str = "real"
    gap_map: str = "abs"
    margin: float = 0.05
    min_gap: float = 0.05
    tune_epsilon: bool = True
    per_channel_epsilon: bool = True
    tune_mu: bool = True
    tune_Q: bool = True

    @property
    def start_epsilon(self) -> Any:
        """The starting eps: one value, or the pair (eps_x, eps_z) where they differ."""
        ex = self.epsilon if self.epsilon_x is None else self.epsilon_x
        ez = self.epsilon if self.epsilon_z is None else self.epsilon_z
        return ex if ex == ez else (ex, ez)


@dataclasses.dataclass(frozen=True)
class Simulation:
    """Rollouts: horizon t_final (s), RK4 step dt (s), sample-and-hold control_period (s, a
    multiple of dt), precision ("float32" or "float64"), input saturation, trajectories per
    block, and t_settle (s): where the post-transient window [t_settle, t_final] begins
    (default: half the horizon)."""

    t_final: float = 10.0
    dt: float = 0.004
    control_period: float = 0.004
    precision: str = "float32"
    saturate: bool = False
    block: int = 1024
    t_settle: Any = None


@dataclasses.dataclass(frozen=True)
class Scenarios:
    """Distributions of the training and test batches (uniform ranges (low, high)).

    A fraction ``on_reference`` of each batch starts exactly on the reference (zero initial
    error); the others at x0 = x0_base + x0_scale * N(0, 1) (m, m, rad, m/s, m/s, rad/s).
    Disturbances are the sum of a sinusoid (amplitude m/s^2 or rad/s^2, frequency rad/s), a
    1 - cos gust (size, duration s) and a bias; model mismatch draws the true mass (kg) and
    inertia (kg m^2).
    """

    x0_base: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    x0_scale: tuple = (0.2, 0.2, 0.05, 0.2, 0.2, 0.1)
    sinusoid_amplitude: tuple = (0.0, 0.04)
    sinusoid_frequency: tuple = (0.5, 6.283185307179586)
    gust_size: tuple = (-0.1, 0.1)
    gust_duration: tuple = (0.5, 3.0)
    bias_size: tuple = (-0.02, 0.02)
    mass: tuple = (0.9, 1.1)
    inertia: tuple = (0.009, 0.011)
    on_reference: float = 0.5


@dataclasses.dataclass(frozen=True)
class Batch:
    """A batch of sampled scenarios: its seed and size."""

    seed: int = 0
    batch: int = 128


@dataclasses.dataclass(frozen=True)
class Test:
    """The held-out test batch (another seed, the same distributions) and the Section 5
    scenario (from rest at the origin, d = 0.02 sin(pi t), 20 s)."""

    seed: int = 1
    batch: int = 256
    section5: bool = True
    section5_t_final: float = 20.0


@dataclasses.dataclass(frozen=True)
class Loss:
    """Loss terms and weights ({name = weight}), batch reduction, smooth-max temperature, and
    the error scale (m) that normalises the tracking terms."""

    weights: Any = dataclasses.field(default_factory=lambda: {
        "tail_rms": 1.0, "transient": 0.1, "negative_thrust": 1.0, "failure": 10.0})
    reduce: str = "mean"
    temperature: float = 0.1
    error_scale: float = 0.01


@dataclasses.dataclass(frozen=True)
class Constraint:
    """The input bound |u1| <= u1_max, |u2| <= u2_max on every training trajectory:
    "augmented_lagrangian" (multipliers per trajectory, updated every ``update_every``
    iterations), "penalty" (the quadratic penalty rho/2 mean max(0, g)^2 alone) or "none";
    ``rho`` the penalty weight; ``smooth_p`` the exponent of the smooth peaks (upper bounds of
    the peaks). ``keep_feasible``: once an iterate keeps the bound, an iterate that leaves it
    sends the run back to the best feasible point with a step a quarter as long (the robust
    rounds use it: their steps start on the bound). With "none" no iterate is infeasible:
    neither the best point nor ``keep_feasible`` looks at the input peaks."""

    input_bound: str = "augmented_lagrangian"
    rho: float = 100.0
    update_every: int = 20
    smooth_p: float = 64.0
    keep_feasible: bool = False


@dataclasses.dataclass(frozen=True)
class Optimizer:
    """optax optimiser with global-norm clipping and a learning-rate schedule ("lbfgs": optax's
    L-BFGS direction with a backtracking Armijo line search on the fixed batch, restarted from
    the best point up to ``restarts`` times when its line search fails); stops after
    ``iterations``, or when the best loss has not improved by a fraction ``rel_tol`` over
    ``patience`` iterations (0: never)."""

    name: str = "adam"
    learning_rate: float = 0.2
    schedule: str = "cosine"
    iterations: int = 200
    clip_norm: float = 1.0
    patience: int = 40
    rel_tol: float = 1e-3
    max_rejections: int = 20
    restarts: int = 3


@dataclasses.dataclass(frozen=True)
class Gradient:
    """How gradients are computed: "forward" (jacfwd over theta), "forward_K" (jacfwd over
    the 6 effective gains K, chained through the gain design), "reverse" (with
    jax.checkpoint per chunk of steps)."""

    mode: str = "forward_K"


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """Checkpoint every ``every`` iterations (not part of the spec hash)."""

    every: int = 10


@dataclasses.dataclass(frozen=True)
class Baseline:
    """Derivative-free baselines at the same rollout budget (budget_factor x the gradient
    run's rollouts, a gradient counted at its measured cost): "cma" (CMA-ES from the ``cma``
    package, population ``popsize``, 0 for its default 4 + 3 ln n) and "random_search" (a
    (1+1)-ES); ``sigma`` is the initial step in theta units; ``seeds``: how many seeds the
    race runs (each a new training batch and new random streams; the first gives the tuned
    gains), the comparison then giving medians and spreads over them."""

    methods: tuple = ("cma", "random_search")
    budget_factor: float = 1.0
    sigma: float = 0.3
    seed: int = 0
    popsize: int = 0
    seeds: int = 1


@dataclasses.dataclass(frozen=True)
class Robust:
    """Min-max tuning: ``rounds`` times, a gradient-ascent search (``starts`` points,
    ``search_steps`` steps) finds the worst disturbances of the declared space against the
    current gains, the ``keep`` worst join the training batch (weighed ``weight`` against
    the sampled batch), and ``steps`` gain iterations follow, with the spec's optimiser at
    ``gain_learning_rate`` (a refinement of tuned gains: a smaller step than from the
    paper's gains). ``search`` is the ascent's optimizer (:mod:`fasjax.falsify`'s
    ``"vertex"`` steps, or ``"normalized_sgd"`` at ``learning_rate``). The space: Fourier
    series of
    ``frequencies`` frequencies in [omega_min, omega_max] (rad/s) with peak bounds
    ``amplitude`` (m/s^2, m/s^2, rad/s^2) and a bias, the true mass and inertia in boxes."""

    enabled: bool = False
    rounds: int = 3
    steps: int = 40
    starts: int = 8
    search_steps: int = 20
    keep: int = 8
    weight: float = 1.0
    frequencies: int = 4
    omega_min: float = 0.3
    omega_max: float = 10.0
    amplitude: tuple = (0.04, 0.04, 0.04)
    mass: tuple = (0.9, 1.1)
    inertia: tuple = (0.009, 0.011)
    learning_rate: float = 0.2
    gain_learning_rate: float = 0.05
    search: str = "vertex"


@dataclasses.dataclass(frozen=True)
class Debug:
    """Testing hooks: make the loss NaN from this iteration on (-1: never); sleep this many
    seconds after each iteration (so that a test can kill a run mid-way)."""

    nan_at_iteration: int = -1
    sleep: float = 0.0


@dataclasses.dataclass(frozen=True)
class Spec:
    """The whole tuning spec."""

    design: Design = Design()
    params: Params = Params()
    simulation: Simulation = Simulation()
    scenarios: Scenarios = Scenarios()
    train: Batch = Batch()
    test: Test = Test()
    loss: Loss = Loss()
    constraint: Constraint = Constraint()
    optimizer: Optimizer = Optimizer()
    gradient: Gradient = Gradient()
    checkpoint: Checkpoint = Checkpoint()
    baseline: Baseline = Baseline()
    robust: Robust = Robust()
    debug: Debug = Debug()


GRADIENT_MODES: tuple[str, ...] = ("forward", "forward_K", "reverse")
CONSTRAINTS: tuple[str, ...] = ("augmented_lagrangian", "penalty", "none")


def _coerce(section: str, name: str, default: Any, value: Any) -> Any:
    where = f"[{section}] {name}"
    if isinstance(default, bool):
        return _spec.boolean(where, value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecTypeError(f"{where} must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SpecTypeError(f"{where} must be a number, got {value!r}")
        try:
            return float(value)
        except OverflowError:
            raise SpecError(f"{where} must be finite, got an integer of {len(str(value))} "
                            "digits") from None
    if isinstance(default, str):
        return _spec.string(where, value)
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple):
            raise SpecTypeError(f"{where} must be a list, got {value!r}")
        return tuple(_pole(where, v) if name.endswith("poles") else v for v in value)
    if isinstance(default, dict):
        if not isinstance(value, Mapping):
            raise SpecTypeError(f"{where} must be a table {{name = value}}, got {value!r}")
        return dict(value)
    if default is None:  # optional numbers (epsilon_x, epsilon_z)
        return None if value is None else _spec.number(where, value)
    return value


def _pole(where: str, v: Any) -> Any:
    """A pole written as a number, "re+imj" or [re, im]."""
    if isinstance(v, bool):
        raise SpecTypeError(f"{where}: a pole must be a number, got {v!r}")
    if isinstance(v, int | float):
        return float(v)
    if isinstance(v, str):
        try:
            c = complex(v.replace(" ", ""))
        except ValueError:
            raise SpecError(f"{where}: cannot read the pole {v!r} (write -1.5, '-1+2j' or "
                            "[-1, 2])") from None
        return c if c.imag else c.real
    if isinstance(v, list | tuple) and len(v) == 2 and all(
            isinstance(a, int | float) and not isinstance(a, bool) for a in v):
        return complex(float(v[0]), float(v[1])) if v[1] else float(v[0])
    raise SpecTypeError(f"{where}: a pole is a number, 're+imj' or [re, im], got {v!r}")


def spec_from_dict(doc: Mapping[str, Any]) -> Spec:
    """Build and validate a :class:`Spec` from nested dictionaries (a parsed TOML file)."""
    sections = {f.name: f for f in dataclasses.fields(Spec)}
    built: dict[str, Any] = {}
    doc = _spec.table("spec", doc)
    for sec, values in doc.items():
        if sec not in sections:
            raise _spec.unknown("spec section", sec, sections, shown=f"[{sec}]")
        if not isinstance(values, Mapping):
            raise SpecTypeError(f"[{sec}] must be a table of settings, got {values!r}")
        defaults: Any = sections[sec].default
        cls = type(defaults)
        fields = sorted(f.name for f in dataclasses.fields(cls))
        _spec.check_keys(f"[{sec}]", values, fields)
        kwargs = {key: _coerce(sec, key, getattr(defaults, key), value)
                  for key, value in values.items()}
        built[sec] = dataclasses.replace(defaults, **kwargs)
    spec = Spec(**built)
    validate(spec)
    return spec


def load_spec(path: str | pathlib.Path | None, *,
              overrides: Mapping[str, Any] | None = None) -> Spec:
    """Read a spec from a TOML file (None: every default); ``overrides`` maps
    ``"section.setting"`` to a value that replaces the file's (None values are ignored)."""
    doc: dict[str, Any] = {} if path is None else _spec.read_toml(path, "tune spec")[0]
    for key, value in (overrides or {}).items():
        if value is not None:
            sec, _, name = key.partition(".")
            doc[sec] = {**_spec.table(f"[{sec}]", doc.get(sec, {})), name: value}
    with _spec.in_file(path):
        return spec_from_dict(doc)


def _check(ok: bool, message: str) -> None:
    _spec.require(ok, message)


def _finite_pos(x: float) -> bool:
    return math.isfinite(x) and x > 0


def validate(spec: Spec) -> None:
    """Every check that needs no compilation: the settings' types and ranges, the times as
    multiples of dt, the starting design (Condition 1), the loss terms and the optimiser,
    and the size of the work (:func:`estimate`)."""
    o = spec.optimizer
    _check(_finite_pos(o.learning_rate),
           f"[optimizer] learning_rate must be finite and > 0, got {o.learning_rate!r}")
    _check(o.iterations >= 1, f"[optimizer] iterations must be an integer >= 1, got {o.iterations}")
    _check(_finite_pos(o.clip_norm),
           f"[optimizer] clip_norm must be finite and > 0, got {o.clip_norm!r}")
    _check(o.patience >= 0, f"[optimizer] patience must be >= 0, got {o.patience}")
    _check(o.rel_tol >= 0, f"[optimizer] rel_tol must be >= 0, got {o.rel_tol}")
    _check(o.max_rejections >= 1,
           f"[optimizer] max_rejections must be an integer >= 1, got {o.max_rejections}")
    p = spec.params
    _check(math.isfinite(p.epsilon) and p.epsilon > 0,
           f"[params] epsilon must be finite and > 0 (the compensator's eps), got {p.epsilon!r}")
    _check(_finite_pos(spec.design.mu), f"[design] mu must be finite and > 0, got "
                                        f"{spec.design.mu!r}")
    _spec.choice("[gradient] mode", spec.gradient.mode, GRADIENT_MODES)
    s = spec.simulation
    _spec.precision("[simulation] precision", s.precision)
    for name in ("t_final", "dt", "control_period"):
        _check(_finite_pos(getattr(s, name)),
               f"[simulation] {name} must be finite and > 0 s, got {getattr(s, name)!r}")
    _multiple("[simulation] t_final", s.t_final, s.dt, horizon=True)
    _multiple("[simulation] control_period", s.control_period, s.dt)
    t5 = spec.test.section5_t_final
    _check(_finite_pos(t5), f"[test] section5_t_final must be finite and > 0 s, got {t5!r}")
    if spec.test.section5:
        _multiple("[test] section5_t_final", t5, s.dt, horizon=True)
        _multiple("[test] section5_t_final", t5, SECTION5_CONTINUOUS_DT, horizon=True)
    _scenarios(spec.scenarios)
    _check(len(spec.design.rho) == 2 and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
        for v in spec.design.rho),
        f"[design] rho must be two finite bounds >= 0 (rho1, rho2), got {spec.design.rho!r}")
    _check(s.block >= 1, f"[simulation] block must be an integer >= 1, got {s.block}")
    for sec in ("train", "test"):
        b = getattr(spec, sec)
        _check(b.batch >= 1, f"[{sec}] batch must be an integer >= 1, got {b.batch}")
        _check(b.seed >= 0, f"[{sec}] seed must be >= 0, got {b.seed}")
    _check(spec.test.seed != spec.train.seed,
           f"[test] seed must differ from [train] seed ({spec.train.seed}): the test batch is "
           "held out")
    _check(spec.checkpoint.every >= 1,
           f"[checkpoint] every must be an integer >= 1, got {spec.checkpoint.every}")
    b = spec.baseline
    for m in b.methods:
        if m not in ("random_search", "cma"):
            raise _spec.unknown("method", str(m), ("random_search", "cma"), where="[baseline]")
    _check(_finite_pos(b.budget_factor), f"[baseline] budget_factor must be > 0, got "
                                         f"{b.budget_factor!r}")
    _check(_finite_pos(b.sigma), f"[baseline] sigma must be > 0, got {b.sigma!r}")
    _check(b.seeds >= 1, f"[baseline] seeds must be an integer >= 1, got {b.seeds}")
    _check(b.popsize >= 0, f"[baseline] popsize must be >= 0 (0: CMA-ES's default), got "
                           f"{b.popsize}")
    for name in ("epsilon_x", "epsilon_z"):
        v = getattr(p, name)
        _check(v is None or _finite_pos(v), f"[params] {name} must be finite and > 0, got "
                                            f"{v!r}")
    _check(s.t_settle is None or 0 < s.t_settle < s.t_final,
           f"[simulation] t_settle must lie in (0, t_final = {s.t_final:g}) s, got "
           f"{s.t_settle!r}")
    if s.t_settle is not None:
        _multiple("[simulation] t_settle", s.t_settle, s.dt)
    _check(0 <= spec.scenarios.on_reference <= 1,
           f"[scenarios] on_reference must lie in [0, 1] (a fraction of the batch), got "
           f"{spec.scenarios.on_reference!r}")
    _check(_finite_pos(spec.loss.error_scale),
           f"[loss] error_scale must be finite and > 0 m, got {spec.loss.error_scale!r}")
    c = spec.constraint
    _spec.choice("[constraint] input_bound", c.input_bound, CONSTRAINTS)
    _check(_finite_pos(c.rho), f"[constraint] rho must be finite and > 0, got {c.rho!r}")
    _check(c.update_every >= 1, f"[constraint] update_every must be an integer >= 1, got "
                                f"{c.update_every}")
    _check(1 <= c.smooth_p <= 1000, f"[constraint] smooth_p must lie in [1, 1000], got "
                                    f"{c.smooth_p!r}")
    _check(o.restarts >= 0, f"[optimizer] restarts must be >= 0, got {o.restarts}")
    r = spec.robust
    for name in ("rounds", "steps", "starts", "search_steps", "keep", "frequencies"):
        _check(getattr(r, name) >= 1,
               f"[robust] {name} must be an integer >= 1, got {getattr(r, name)}")
    for name in ("weight", "omega_min", "omega_max", "learning_rate", "gain_learning_rate"):
        _check(_finite_pos(getattr(r, name)),
               f"[robust] {name} must be finite and > 0, got {getattr(r, name)!r}")
    _spec.choice("[robust] search", r.search, SEARCH_OPTIMIZERS)
    _check(r.omega_min <= r.omega_max, f"[robust] omega_min must be <= omega_max, got "
                                       f"{r.omega_min} > {r.omega_max}")
    amplitude = _spec.vector("[robust] amplitude", list(r.amplitude), 3)
    _check(all(a >= 0 for a in amplitude),
           f"[robust] amplitude must be 3 bounds >= 0 (m/s^2, m/s^2, rad/s^2), got "
           f"{r.amplitude!r}")
    for name in ("mass", "inertia"):
        box = _spec.pair(f"[robust] {name}", list(getattr(r, name)))
        _check(0 < box[0], f"[robust] {name} must be a [low, high] box with 0 < low <= high, "
                           f"got {getattr(r, name)!r}")
    _check(math.isfinite(spec.debug.sleep) and spec.debug.sleep >= 0,
           f"[debug] sleep must be finite and >= 0 s, got {spec.debug.sleep!r}")
    _design_checks(spec)
    _budget.check(estimate(spec))


def _design_checks(spec: Spec) -> None:
    """The checks that need the design (Condition 1 and the other checks of the starting
    gains, the parametrisation, the loss terms, the optimiser): all before anything is
    sampled or compiled."""
    from .optimize import make_optimizer
    from .problem import base_config, make_loss, pole_map

    base_config(spec)
    pole_map(spec)
    make_loss(spec)
    make_optimizer(spec.optimizer)


#: the RK4 step of the Section 5 comparison's continuous-time law (s)
SECTION5_CONTINUOUS_DT = 1e-3


def _multiple(where: str, value: float, dt: float, horizon: bool = False) -> None:
    """``value`` (s) a positive integer multiple of ``dt`` (s); a ``horizon`` of more steps
    than a trajectory may take is left to the estimate, which refuses it with the work."""
    if horizon and _budget.too_many_steps(value, dt):
        return
    try:
        steps_for(value, dt, name=where)
    except FasjaxError as exc:
        raise SpecError(str(exc)) from None


#: the scenario ranges: (name, sign of the values: "any", "nonneg" or "positive", unit)
_RANGES: tuple[tuple[str, str, str], ...] = (
    ("sinusoid_amplitude", "nonneg", "m/s^2"), ("sinusoid_frequency", "positive", "rad/s"),
    ("gust_size", "any", "m/s^2"), ("gust_duration", "positive", "s"),
    ("bias_size", "any", "m/s^2"), ("mass", "positive", "kg"),
    ("inertia", "positive", "kg m^2"))


def _scenarios(sc: Scenarios) -> None:
    """The batch distributions: 6-vectors and [low, high] ranges of finite numbers."""
    _spec.vector("[scenarios] x0_base", list(sc.x0_base), 6)
    scale = _spec.vector("[scenarios] x0_scale", list(sc.x0_scale), 6)
    _check(all(v >= 0 for v in scale), f"[scenarios] x0_scale must be 6 standard deviations "
                                       f">= 0 (m, m, rad, m/s, m/s, rad/s), got {sc.x0_scale!r}")
    for name, sign, unit in _RANGES:
        lo, hi = _spec.pair(f"[scenarios] {name}", list(getattr(sc, name)))
        bad = lo < 0 if sign == "nonneg" else lo <= 0 if sign == "positive" else False
        _check(not bad, f"[scenarios] {name} must be a range of values "
                        f"{'>= 0' if sign == 'nonneg' else '> 0'} {unit}, got "
                        f"{getattr(sc, name)!r}")


#: floats of one training trajectory's draws (x0, sinusoid, gust, bias, true plant)
DRAW_FLOATS = 6 + 12 + 9 + 3 + 3
#: parameters of theta at most (poles, eps per channel, mu, Q's factors)
THETA_SIZE = 16


def estimate(spec: Spec) -> _budget.Estimate:
    """What ``spec`` costs: the training iterations (gradients at
    :data:`fasjax._budget.GRADIENT_COST`) on every seed of the race, the derivative-free
    baselines at their budget, the robust rounds, the test batch and Section 5 for every
    gain set compared; the batches' draws and the rollouts in flight in memory."""
    s, o, b, r = spec.simulation, spec.optimizer, spec.baseline, spec.robust
    gc = _budget.GRADIENT_COST
    n = _budget.steps(s.t_final, s.dt)
    train = _budget.as_float(o.iterations) * spec.train.batch * gc
    per_seed = train * (1.0 + len(b.methods) * b.budget_factor)
    sets = 3 + len(b.methods) + (1 if r.enabled else 0)
    work = [(b.seeds * per_seed, n, 1.0),
            (sets * _budget.as_float(spec.test.batch), n, 1.0)]
    if b.seeds > 1:
        work.append((b.seeds * (1 + len(b.methods)) * _budget.as_float(spec.test.batch), n,
                     1.0))
    if spec.test.section5:
        t5 = spec.test.section5_t_final
        n5 = _budget.steps(t5, min(s.dt, SECTION5_CONTINUOUS_DT))
        work += [(2 * sets, n5, 1.0)]
    if r.enabled:
        search = _budget.as_float(r.starts) * r.search_steps * gc
        descent = _budget.as_float(r.steps) * (spec.train.batch + r.keep) * gc
        work += [(r.rounds * (search + descent), n, 1.0), (3 * search, n, 1.0)]
    batch = max(spec.train.batch, spec.test.batch, r.starts if r.enabled else 0)
    tangents = {"forward": THETA_SIZE + 1, "forward_K": 7, "reverse": 2}[spec.gradient.mode]
    flight = min(batch, s.block) * _budget.TRAJECTORY_BYTES * tangents
    if spec.gradient.mode == "reverse":  # the checkpointed carries
        flight += min(batch, s.block) * 2 * math.sqrt(min(n, 1e300)) * _budget.TRAJECTORY_BYTES
    memory = _budget.RUNTIME_BYTES + 3 * 8.0 * DRAW_FLOATS * _budget.as_float(batch) + flight
    c = _budget.count_text
    detail = (f"{c(o.iterations)} iterations x {c(spec.train.batch)} trajectories x "
              f"{c(n)} steps, gradients at {gc:g} rollouts, x {c(b.seeds)} seed(s), baselines"
              f", test batch and comparisons")
    return _budget.estimate(
        "tune", work, peak_bytes=memory, detail=detail,
        extra_seconds=b.seeds * _budget.as_float(o.iterations) * spec.debug.sleep,
        counts=[("steps per trajectory", n),
                ("steps per Section 5 trajectory",
                 _budget.steps(spec.test.section5_t_final, min(s.dt, SECTION5_CONTINUOUS_DT))
                 if spec.test.section5 else 0.0), ("iterations", o.iterations),
                ("[train] batch", spec.train.batch), ("[test] batch", spec.test.batch)])


def spec_dict(spec: Spec) -> dict[str, Any]:
    """The spec as plain JSON-friendly data (complex poles as [re, im])."""
    def clean(v: Any) -> Any:
        if isinstance(v, complex):
            return [v.real, v.imag]
        if isinstance(v, dict):
            return {k: clean(x) for k, x in sorted(v.items())}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v
    return clean(dataclasses.asdict(spec))


def result_dict(spec: Spec) -> dict[str, Any]:
    """What identifies a run's results: the spec without ``[checkpoint]`` (how often a
    checkpoint is written changes nothing)."""
    d = spec_dict(spec)
    d.pop("checkpoint")
    return d


def spec_hash(spec: Spec) -> str:
    """The canonical hash (:func:`fasjax._spec.settings_hash`) of :func:`result_dict`."""
    return _spec.settings_hash(result_dict(spec))
