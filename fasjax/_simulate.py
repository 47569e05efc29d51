"""The user-facing rollout functions: validation (before compiling), then the batched core."""

from __future__ import annotations

import math
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ._budget import MAX_STEPS
from ._config import Config
from ._controller import controller_from_gains
from ._gains import FASGains, design
from ._metrics import DIAGNOSTICS, Certificate
from ._plant import PlantParams
from ._results import BatchResult, SimulationResult, make_signals
from ._rollout import Options, Scenario, Shared, no_disturbance_if_none, run_batch
from .errors import ConfigError, ConfigTypeError


def default_dtype() -> Any:
    """float64 when ``jax_enable_x64`` is on, else float32."""
    return jnp.zeros(()).dtype


def resolve_dtype(x0: Any, dtype: Any = None) -> Any:
    """The rollout precision: ``dtype`` if given, else float64 only when x64 is enabled and
    the initial states are float64 (Python floats count as float64)."""
    if dtype is not None:
        dt = np.dtype(dtype)
        if dt not in (np.float32, np.float64):
            raise ConfigError(f"dtype must be float32 or float64, got {dtype!r}")
        if dt == np.float64 and default_dtype() != np.float64:
            raise ConfigError("dtype=float64 needs jax_enable_x64: call "
                              "jax.config.update('jax_enable_x64', True) first")
        return dt
    a = np.asarray(x0)
    if default_dtype() == np.float64 and a.dtype == np.float64:
        return np.dtype(np.float64)
    return np.dtype(np.float32)


def cast_tree(tree: Any, dtype: Any) -> Any:
    """Cast every real floating (or Python-number) leaf of ``tree`` to ``dtype``."""
    def cast(leaf: Any) -> Any:
        if isinstance(leaf, bool | np.bool_):
            return leaf
        if isinstance(leaf, float | int):
            return jnp.asarray(leaf, dtype)
        a = leaf if isinstance(leaf, jax.Array) else np.asarray(leaf)
        if jnp.issubdtype(a.dtype, jnp.floating):
            return jnp.asarray(a, dtype) if isinstance(a, jax.Array) else np.asarray(a, dtype)
        return a
    return jax.tree_util.tree_map(cast, tree)


def steps_for(t_final: Any, dt: Any, *, name: str = "t_final") -> int:
    """Number of steps of size dt in t_final; raises ValueError unless it is a positive
    integer multiple."""
    dt = _finite_positive("dt", dt)
    t_final = _finite_positive(name, t_final)
    ratio = t_final / dt
    if not ratio <= MAX_STEPS:  # also an overflow to inf
        raise ConfigError(f"{name} = {t_final:g} s is {ratio:.3g} steps of dt = {dt:g} s; a "
                          f"trajectory takes at most {MAX_STEPS} steps (the rollout counts "
                          "them in 32-bit integers)")
    n = round(ratio)
    if n < 1 or abs(n * dt - t_final) > 1e-9 * max(1.0, t_final):
        raise ConfigError(f"{name} = {t_final} must be a positive integer multiple of dt = {dt} "
                          f"(nearest: {max(n, 1) * dt:g})")
    return n


def _finite_positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigTypeError(f"{name} must be a real number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
    return v


def control_steps(cfg: Config, dt: float) -> int:
    """The sample-and-hold period in steps (0 for a continuous-time controller)."""
    if cfg.control_period is None:
        return 0
    return steps_for(cfg.control_period, dt, name="control_period")


def check_initial_states(x0s: np.ndarray, theta_limit: float, name: str = "x0") -> None:
    """Raise ValueError for a non-finite entry or |theta0| >= theta_limit (< pi/2)."""
    if x0s.shape[-1:] != (6,):
        raise ConfigError(f"{name} must have 6 entries per state (x, z, theta, xdot, zdot, "
                          f"thetadot), got shape {x0s.shape}")
    bad = ~np.all(np.isfinite(x0s), axis=-1)
    if np.any(bad):
        idx = np.argwhere(np.atleast_1d(bad))[0].tolist()
        raise ConfigError(f"{name} must be finite; entry {idx} is "
                          f"{x0s[tuple(idx)] if idx else x0s}")
    theta = np.abs(x0s[..., 2])
    if np.any(theta >= theta_limit):
        worst = float(np.max(theta))
        raise ConfigError(f"{name}: |theta0| = {worst:g} rad must be < theta_limit = "
                          f"{theta_limit:g} rad (< pi/2, Assumption 2)")


def make_shared(cfg: Config, dt: Any, *, gains: FASGains | None = None,
                controller: Any = None, dtype: Any = np.float32) -> Shared:
    """The batch-independent half of a rollout: controller, reference, model, certificate.

    ``gains`` may be traced (``fasjax.design_gains`` inside ``grad``/``jacfwd``); by default
    they are designed from ``cfg``. ``controller`` replaces the FAS controller (any object
    with the :class:`fasjax.Controller` interface); the certificate (P, mu, eps) for the
    Theorem 1 metrics is always ``cfg``'s FAS design.
    """
    gains = design(cfg) if gains is None else gains
    ctrl = controller_from_gains(cfg, gains) if controller is None else controller
    cert = Certificate(P_x=gains.x.P, P_z=gains.z.P, mu=gains.mu, epsilon_x=gains.x.epsilon,
                       epsilon_z=gains.z.epsilon)
    # Python and NumPy leaves become NumPy arrays, JAX arrays and tracers (a traced step h)
    # pass through; all are cast below to the rollout's dtype (what the traced code sees)
    def leaf(v: Any) -> Array:
        return v if isinstance(v, jax.Array) else cast(Array, np.asarray(v))

    shared = Shared(controller=ctrl, reference=cfg.reference,
                    disturbance=no_disturbance_if_none(cfg.disturbance), plant=cfg.true_plant,
                    nominal_mass=leaf(cfg.mass), nominal_inertia=leaf(cfg.inertia),
                    u_max=leaf(cfg.u_max), cert=cert, K_x=gains.x.K, dt=leaf(dt),
                    theta_limit=leaf(cfg.theta_limit),
                    divergence_limit=leaf(cfg.divergence_limit))
    shared = cast_tree(shared, dtype)
    if cfg.disturbance is not None:
        _check_disturbance_shape(shared.disturbance, None, np.dtype(dtype))
    return shared


def _batch_size_of(tree: Any, name: str, batch: int) -> None:
    for leaf in jax.tree_util.tree_leaves(tree):
        shape = np.shape(leaf)
        if not shape or shape[0] != batch:
            raise ConfigError(f"{name}: every array must have a leading batch axis of length "
                              f"{batch} (the number of initial states), found shape {shape}")


def make_scenarios(cfg: Config, x0s: Any, disturbances: Any = None, *, plants: Any = None,
                   sensors: Any = None, dtype: Any = np.float32) -> Scenario:
    """The per-trajectory half of a batched rollout, validated and cast.

    Args:
        x0s: (B, 6) initial states.
        disturbances: a disturbance pytree whose leaves have a leading axis B, or None to use
            ``cfg.disturbance`` for every trajectory (shared, computed once per stage).
        plants: a :class:`PlantParams` with (B,) leaves (model mismatch), or None for
            ``cfg``'s true plant (shared).
        sensors: a sensor pytree with (B, ...) leaves, or None.
    """
    x0s = np.asarray(x0s, dtype=float)
    if x0s.ndim != 2 or x0s.shape[1] != 6:
        raise ConfigError(f"x0s must have shape (B, 6), got {x0s.shape}")
    batch = x0s.shape[0]
    if batch < 1:
        raise ConfigError("x0s must hold at least one initial state")
    check_initial_states(x0s, cfg.theta_limit, "x0s")

    dist = None
    if disturbances is not None:
        if not callable(disturbances):
            raise ConfigTypeError(f"disturbances must be a callable disturbance pytree, got "
                                  f"{type(disturbances).__name__}")
        _batch_size_of(disturbances, "disturbances", batch)
        dist = disturbances
    plant = None
    if plants is not None:
        if not isinstance(plants, PlantParams):
            raise ConfigTypeError(f"plants must be a fasjax.PlantParams, got "
                                  f"{type(plants).__name__}")
        plant = jax.tree_util.tree_map(
            lambda a: np.broadcast_to(np.asarray(a), (batch,)) if np.ndim(a) == 0 else a, plants)
        _batch_size_of(plant, "plants", batch)
        for name in ("mass", "inertia", "gravity"):
            vals = getattr(plant, name)
            if not isinstance(vals, jax.Array) and not np.all(np.asarray(vals) > 0):
                raise ConfigError(f"plants.{name} must be > 0 everywhere")
    if sensors is not None:
        _batch_size_of(sensors, "sensors", batch)
    scen = cast_tree(Scenario(x0=x0s, disturbance=dist, plant=plant, sensor=sensors), dtype)
    if scen.disturbance is not None:
        _check_disturbance_shape(scen.disturbance, batch, np.dtype(dtype))
    return scen


def _check_disturbance_shape(dist: Any, batch: int | None, dtype: Any) -> None:
    """``d(t)`` of every trajectory (a batch of ``batch``; None: ``cfg.disturbance``, one
    for all) must be the 3 values (d1, d2, d3): traced once (no computation), so that a
    mis-shaped leaf is named here rather than deep in the rollout."""
    name = "cfg.disturbance" if batch is None else "disturbances"

    def one(d: Any) -> Array:
        return jnp.asarray(d(jnp.zeros((), dtype)))

    try:
        if batch is None:  # any callable (a plain function too), its arrays as constants
            out = jax.eval_shape(lambda: one(dist))
        else:
            out = jax.eval_shape(jax.vmap(one), dist)
    except (TypeError, ValueError, IndexError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        shapes = [np.shape(a) for a in jax.tree_util.tree_leaves(dist)]
        axis = "" if batch is None else f"the batch axis {batch} first, then "
        raise ConfigError(f"{name}: d(t) of one trajectory cannot be evaluated with leaves of "
                          f"shapes {shapes} ({reason}); each leaf needs {axis}the shape the "
                          "disturbance's fields document") from None
    expected = (3,) if batch is None else (batch, 3)
    if getattr(out, "shape", None) != expected:
        got = tuple(getattr(out, "shape", ()))[0 if batch is None else 1:]
        raise ConfigError(f"{name}: d(t) of one trajectory must be the 3 values (d1, d2, d3), "
                          f"got shape {got}")


def pad_batch(scen: Scenario, multiple: int) -> tuple[Scenario, int]:
    """Pad the batch (repeating trajectory 0) to a multiple of ``multiple``."""
    batch = scen.x0.shape[0]
    padded = -(-batch // multiple) * multiple
    if padded == batch:
        return scen, batch

    def pad(a: Array) -> Array:
        a = jnp.asarray(a)
        fill = jnp.broadcast_to(a[:1], (padded - batch,) + a.shape[1:])
        return jnp.concatenate([a, fill], axis=0)

    return jax.tree_util.tree_map(pad, scen), batch


def block_size(per_device: int, max_block: int) -> int:
    """Trajectories per block for ``per_device`` trajectories on a device: the fewest blocks
    of at most ``max_block``, balanced so that padding stays small, and a multiple of 16 when
    that is not smaller (rows of odd length vectorise measurably worse)."""
    n_blocks = -(-per_device // max(1, max_block))
    block = max(1, -(-per_device // n_blocks))
    rounded = -(-block // 16) * 16
    return rounded if block > 16 and rounded <= max_block else block


def rollout(shared: Shared, scen: Scenario, options: Options,
            devices: tuple[Any, ...] | None = None) -> tuple[dict, dict]:
    """Batched rollout (differentiable): ``(metrics, trajectories)`` as JAX arrays, each
    with the batch of ``scen`` as leading axis. Pads to whole blocks on every device."""
    devices = tuple(jax.local_devices()) if devices is None else tuple(devices)
    if not devices:
        raise ConfigError("devices must name at least one device (None: all local devices), "
                          "got none")
    batch = scen.x0.shape[0]
    block = block_size(-(-batch // len(devices)), options.block)
    opts = options._replace(block=block)
    padded, batch = pad_batch(scen, len(devices) * block)
    metrics, traj = run_batch(shared, padded, opts, devices)
    cut = lambda a: a[:batch]  # noqa: E731
    return jax.tree_util.tree_map(cut, metrics), jax.tree_util.tree_map(cut, traj)


def _options(cfg: Config, dt: float, t_final: float, save_every: int, diagnostics: str,
             block: int, keep: bool, diagnostics_every: int = 1,
             t_settle: float | None = None) -> Options:
    n = steps_for(t_final, dt)
    tail = -1
    if t_settle is not None:
        tail = steps_for(t_settle, dt, name="t_settle")
        if tail >= n:
            raise ConfigError(f"t_settle = {t_settle} s must be below t_final = {t_final} s")
    if diagnostics not in DIAGNOSTICS:
        raise ConfigError(f"diagnostics must be one of {DIAGNOSTICS}, got {diagnostics!r}")
    if not isinstance(save_every, int | np.integer) or save_every < 1:
        raise ConfigError(f"save_every must be a positive integer, got {save_every!r}")
    if keep and n % save_every:
        raise ConfigError(f"save_every = {save_every} must divide the number of steps {n}")
    if not isinstance(block, int | np.integer) or block < 1:
        raise ConfigError(f"block must be a positive integer, got {block!r}")
    if not isinstance(diagnostics_every, int | np.integer) or diagnostics_every < 1:
        raise ConfigError(f"diagnostics_every must be a positive integer, got "
                          f"{diagnostics_every!r}")
    return Options(n_steps=n, save_every=int(save_every) if keep else 0,
                   control_every=control_steps(cfg, dt), saturate=cfg.saturate,
                   diagnostics=diagnostics, block=int(block),
                   diagnostics_every=int(diagnostics_every), tail_start=tail)


def simulate(cfg: Config, x0: Any, t_final: float = 20.0, dt: float = 1e-3, *,
             save_every: int = 1, controller: Any = None, diagnostics: str = "full",
             dtype: Any = None, t_settle: float | None = None) -> SimulationResult:
    """Simulate one closed-loop trajectory from ``x0`` (6,) over ``[0, t_final]`` s.

    Args:
        cfg: the setup (:func:`fasjax.paper_setup`).
        x0: initial state x, z (m), theta (rad), xdot, zdot (m/s), thetadot (rad/s).
        t_final: horizon in s, a positive multiple of ``dt``.
        dt: RK4 step in s.
        save_every: keep every ``save_every``-th step (output decimation).
        controller: another controller with the :class:`fasjax.Controller` interface.
        diagnostics: "basic", "lyapunov" or "full" (default; see :class:`fasjax.Options`),
            at every step. With ``save_every=1`` the x-channel ones (V_x, psi_x, phi_x) are
            computed after each chunk of steps for all its instants at once, as a batch,
            rather than one step at a time: the same values, at a fraction of the cost
            for a single trajectory.
        dtype: float32 or float64 (default: float64 only if x64 is on and x0 is float64).
        t_settle: s, where the ``*_tail`` metrics' post-transient window begins (default:
            half the horizon).
    """
    x0a = np.asarray(x0, dtype=float)
    if x0a.shape != (6,):
        raise ConfigError(f"x0 must have shape (6,), got {x0a.shape}")
    check_initial_states(x0a, cfg.theta_limit)
    dtype = resolve_dtype(x0, dtype)
    opts = _options(cfg, dt, t_final, save_every, diagnostics, 1, keep=True,
                    t_settle=t_settle)
    shared = make_shared(cfg, dt, controller=controller, dtype=dtype)
    scen = make_scenarios(cfg, x0a[None], dtype=dtype)
    metrics, traj = rollout(shared, scen, opts, devices=(jax.local_devices()[0],))
    traj = {k: np.asarray(v[0]) for k, v in traj.items()}
    metrics = {k: np.asarray(v[0]).item() for k, v in metrics.items()}
    time = np.arange(traj["states"].shape[0]) * (save_every * float(dt))
    ref = _reference_samples(cfg, time, dtype)
    signals = make_signals(time, traj, ref, cfg.mass, cfg.inertia)
    settings = dict(cfg.settings(), t_final=float(t_final), dt=float(dt), save_every=save_every,
                    integrator="rk4", dtype=str(np.dtype(dtype)), diagnostics=diagnostics,
                    controller=type(shared.controller).__name__)
    return SimulationResult(time=time, states=traj["states"], inputs=traj["inputs"],
                            inputs_raw=traj["inputs_raw"], reference=ref, signals=signals,
                            metrics=metrics, settings=settings)


def _reference_samples(cfg: Config, time: np.ndarray, dtype: Any) -> np.ndarray:
    ref = cast_tree(cfg.reference, dtype)
    ts = jnp.asarray(time, dtype)
    return np.asarray(jax.jit(jax.vmap(lambda t: jnp.asarray(ref(t))))(ts))


#: simulate_batch's default grid of the x-channel diagnostics, in steps
DEFAULT_DIAGNOSTICS_EVERY = 10


def simulate_batch(cfg: Config, x0s: Any, disturbances: Any = None, *, t_final: float = 20.0,
                   dt: float = 1e-3, plants: Any = None, sensors: Any = None,
                   controller: Any = None, metrics_only: bool = True, save_every: int = 1,
                   diagnostics: str = "lyapunov", diagnostics_every: int | None = None,
                   block: int = 2048, devices: Any = None, dtype: Any = None,
                   t_settle: float | None = None) -> BatchResult:
    """Simulate a batch of closed loops, one per row of ``x0s`` (B, 6).

    The batch is sharded over ``devices`` (default: all local devices; on the CPU set
    ``JAX_NUM_CPU_DEVICES`` to the core count before JAX starts) and rolled out in blocks
    of ``block`` trajectories per device. With ``metrics_only`` (default) no trajectory is
    kept, so memory does not grow with the horizon.

    Args:
        disturbances: a disturbance pytree with (B, ...) leaves, or None for
            ``cfg.disturbance`` everywhere.
        plants: a :class:`PlantParams` with (B,) leaves for model mismatch, or None.
        sensors: a sensor pytree with (B, ...) leaves (measurement noise), or None.
        diagnostics: "basic", "lyapunov" (default) or "full" (see :class:`fasjax.Options`).
        diagnostics_every: evaluate the "lyapunov"/"full" diagnostics (the x-channel ones,
            which take forward-mode derivatives of the closed loop) at every n-th step and
            at the final time only. Default: ``DEFAULT_DIAGNOSTICS_EVERY`` = 10 steps (a
            10 ms grid at dt = 1 ms), which costs some 10 % over "basic" where every step
            costs 30-50 %; with trajectories kept, gcd(10, save_every), so that every saved
            sample carries its V_x, psi_x and phi_x. The trade-off: V_x_max, V_x_final,
            V_x_tail_max, theorem1_ratio_x, psi_x_max and phi_x_max are maxima over that
            grid, so a peak between two of its instants is seen at the nearer instants only
            (a lower bound of the every-step maximum, which ``diagnostics_every=1`` gives).
            Every other metric uses every step.
        t_settle: s, where the ``*_tail`` metrics' post-transient window begins (default:
            half the horizon).
    """
    x0a = np.asarray(x0s, dtype=float)
    dtype = resolve_dtype(x0s, dtype)
    if diagnostics_every is None:
        diagnostics_every = DEFAULT_DIAGNOSTICS_EVERY if metrics_only or not isinstance(
            save_every, int | np.integer) else math.gcd(DEFAULT_DIAGNOSTICS_EVERY,
                                                          max(int(save_every), 1))
    opts = _options(cfg, dt, t_final, save_every, diagnostics, block, keep=not metrics_only,
                    diagnostics_every=diagnostics_every, t_settle=t_settle)
    shared = make_shared(cfg, dt, controller=controller, dtype=dtype)
    scen = make_scenarios(cfg, x0a, disturbances, plants=plants, sensors=sensors, dtype=dtype)
    metrics, traj = rollout(shared, scen, opts, devices=devices)
    metrics = {k: np.asarray(v) for k, v in metrics.items()}
    traj = {k: np.asarray(v) for k, v in traj.items()}
    time = None if metrics_only else (
        np.arange(traj["states"].shape[1]) * (save_every * float(dt)))
    settings = dict(cfg.settings(), t_final=float(t_final), dt=float(dt), integrator="rk4",
                    dtype=str(np.dtype(dtype)), diagnostics=diagnostics, block=opts.block,
                    controller=type(shared.controller).__name__)
    return BatchResult(metrics=metrics, time=time, trajectories=traj, settings=settings)
