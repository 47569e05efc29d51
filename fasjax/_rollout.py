"""Fixed-step RK4 rollouts of the closed loop in ``lax.scan``, single and batched.

Data flow: a :class:`Shared` pytree (controller, reference, nominal model, default disturbance
and plant, certificate, step) is the same for every trajectory; a :class:`Scenario` pytree
(initial state, and optionally its own disturbance, true plant and sensor) varies per
trajectory and carries the batch axis. What all trajectories share is computed once per stage
for the whole batch. The reference and its derivatives depend on time only: they are tabulated
once per RK4 stage time, outside the batch. Every step emits a compact record, folded into the
metrics' accumulators at once (``_metrics``); steps are grouped in chunks only for reverse
mode's checkpoints. Batches are cut into blocks rolled out one after the other (``lax.map``),
so that the working set stays in cache, and the blocks are spread over the devices
(``shard_map``). Inside a block the batch is the last axis of every carried array (struct-of-
arrays), which the CPU vectorises well.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple, TypeAlias, cast, overload

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax._src import core as jax_core  # trace_state_clean: no public equivalent
from jax.sharding import Mesh, PartitionSpec

from ._adjoint import RK4_NEXT, StepParts, rk4_update, stages_scan
from ._controller import ControlOutput
from ._derivatives import time_derivatives
from ._disturbance import NoDisturbance
from ._math import sincos
from ._metrics import (
    Certificate,
    Chunk,
    accumulate,
    finalize,
    init_accumulators,
    lyapunov_value,
)
from ._plant import (
    PlantParams,
    plant_rows_collective,
    thrusts_from_inputs,
)
from ._pytree import pytree_dataclass
from ._reference import reference_derivatives
from .errors import ConfigError

#: the state inside a step: stacked, shape (6,) per trajectory (the forward rollout and
#: ``adjoint="checkpoint"``), or six separate rows (x, z, theta, xdot, zdot, thetadot;
#: ``adjoint="stages"``, whose backward pass would otherwise transpose the slices of a stacked
#: state into padded copies). RK4 and the plant take either: the forward rollout is faster
#: with the stacked state, the structured adjoint with rows.
Rows = tuple[Array, ...]
State = Array | Rows
#: the commanded or applied inputs: stacked (2,), or the pair (u1, u2) that a controller's
#: ``reverse_step`` may return
Inputs: TypeAlias = "Array | tuple[Array, Array]"

#: longest chunk of steps checkpointed together (reverse mode stores one carry per chunk)
MAX_CHUNK = 32
#: most blocks per device that ``adjoint="stages"`` rolls out one after the other, unrolled
#: (more go through ``lax.map``)
MAX_UNROLLED_BLOCKS = 4


@pytree_dataclass
class Scenario:
    """What varies from one trajectory to the next (leaves may carry a leading batch axis).

    Attributes:
        x0: initial state (6,): x, z (m), theta (rad), xdot, zdot (m/s), thetadot (rad/s).
        disturbance: callable pytree t -> (d1, d2, d3), or None for the shared one.
        plant: the true vehicle parameters, or None for the shared ones.
        sensor: None (the controller sees the true state) or a pytree with
            ``measure(state, t) -> measured state``; one with ``held(t)`` too (returning a
            measurement to hold, see :func:`_held_sensor`) is sampled once per RK4 step.
    """

    x0: Array
    disturbance: Any = None
    plant: PlantParams | None = None
    sensor: Any = None


@pytree_dataclass
class Shared:
    """What every trajectory of a rollout shares (no batch axis).

    ``disturbance`` and ``plant`` apply to every trajectory whose :class:`Scenario` does not
    bring its own.
    """

    controller: Any
    reference: Any
    disturbance: Any
    plant: PlantParams
    nominal_mass: Array
    nominal_inertia: Array
    u_max: Array
    cert: Certificate
    K_x: Array
    dt: Array
    theta_limit: Array
    divergence_limit: Array


class Options(NamedTuple):
    """Static rollout options (changing one recompiles).

    Attributes:
        n_steps: number of RK4 steps.
        save_every: keep every ``save_every``-th sample of the trajectory; 0 keeps none.
        control_every: 0 for a continuous-time controller, else the sample-and-hold period
            in steps.
        saturate: clip inputs to ``u_max``.
        diagnostics: "basic" (errors, inputs, thrusts, failures, V_z), "lyapunov" (adds V_x
            on true derivatives and Assumption 2's x-channel term) or "full" (adds phi_x).
        block: trajectories per block (``lax.map`` over a device's blocks; with
            ``adjoint="stages"`` up to ``MAX_UNROLLED_BLOCKS`` of them one after the other,
            each its own rollout; its gradient is fastest at blocks of 1024 on a CPU).
        diagnostics_every: compute the "lyapunov"/"full" diagnostics (one or two forward-mode
            derivatives of the closed-loop flow, the costly part) only at every n-th step and
            at the final time, and fold their accumulators only there; their metrics are
            then maxima over that grid (:func:`fasjax.simulate_batch` uses 10 by default).

        adjoint: how reverse mode differentiates the rollout. "checkpoint" (default): JAX's
            reverse mode with ``jax.checkpoint`` around each chunk of steps (the backward pass
            stores one carry per chunk instead of every stage's residuals; the forward pass
            pays nothing for it; forward mode works too). "stages": the discrete adjoint of
            RK4 written out stage by stage (``fasjax._adjoint``), faster in reverse
            mode on a CPU; continuous control (``control_every = 0``) and ``save_every = 0``
            only, and reverse mode only (``jax.jvp``/``jax.jacfwd`` raise).
        tail_start: the step at which the metrics' "tail" begins (``*_tail`` metrics: the
            post-transient errors); -1 for the second half, ``n_steps // 2``.
        smooth_p: > 0 adds the smooth maxima (``smooth_max_abs_ex_tail``, ...): power means
            ``(mean |a|^p)^(1/p)`` of this exponent, for gradients of a peak.
    """

    n_steps: int
    save_every: int = 0
    control_every: int = 0
    saturate: bool = False
    diagnostics: str = "lyapunov"
    block: int = 2048
    diagnostics_every: int = 1
    adjoint: str = "checkpoint"
    tail_start: int = -1
    smooth_p: float = 0.0


ADJOINTS = ("checkpoint", "stages")


def tail_start(opts: Options) -> int:
    """The first step of the metrics' tail (the second half unless ``opts.tail_start``)."""
    return opts.n_steps // 2 if opts.tail_start < 0 else opts.tail_start


def check_adjoint(opts: Options) -> None:
    """Reject an ``adjoint`` option the rollout cannot honour (before compilation)."""
    if opts.adjoint not in ADJOINTS:
        raise ConfigError(f"adjoint must be one of {ADJOINTS}, got {opts.adjoint!r}")
    if opts.adjoint == "stages" and opts.control_every:
        raise ConfigError('adjoint="stages" needs continuous control (control_every = 0, '
                          f'no control_period), got control_every = {opts.control_every}')
    if opts.adjoint == "stages" and opts.save_every:
        raise ConfigError('adjoint="stages" keeps no trajectories: save_every must be 0, got '
                          f'{opts.save_every}')


def chunk_length(opts: Options) -> int:
    """Steps per checkpointed chunk: a divisor of n_steps, a multiple of save_every, <= MAX_CHUNK
    where possible."""
    n, every = opts.n_steps, max(opts.save_every, 1)
    if every > MAX_CHUNK:
        return every
    best = every
    for L in range(every, MAX_CHUNK + 1, every):
        if n % L == 0:
            best = L
    return best


class _Instant(NamedTuple):
    u_raw: Inputs
    u_app: Inputs
    sdot: State
    cdot: Any
    valid: Array


class _Hold(NamedTuple):
    u_raw: Inputs
    u_app: Inputs
    valid: Array


class _Carry(NamedTuple):
    s: tuple  # six scalars (x, z, theta, xdot, zdot, thetadot): batched, six flat rows
    c: Any
    hold: _Hold
    alive: Array
    t_fail: Array


def _tree_axpy(a: Array, x: Any, y: Any) -> Any:
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


@overload
def _applied(shared: Shared, u: Array, opts: Options) -> Array: ...
@overload
def _applied(shared: Shared, u: tuple[Array, Array], opts: Options) -> tuple[Array, Array]: ...


def _applied(shared: Shared, u: Inputs, opts: Options) -> Inputs:
    """The applied inputs: the commanded ones (an array (2,) or the pair (u1, u2)), clipped
    to +-u_max where ``opts.saturate``."""
    if not opts.saturate:
        return u
    if isinstance(u, tuple):
        return (jnp.clip(u[0], -shared.u_max, shared.u_max),
                jnp.clip(u[1], -shared.u_max, shared.u_max))
    return jnp.clip(u, -shared.u_max, shared.u_max)


def _plant(shared: Shared, scen: Scenario, s: State, u_app: Inputs, t: Array) -> State:
    """Closed-loop plant: commanded inputs -> rotor thrusts (nominal model) -> eq. (1), with
    the thrusts' sum and difference passed as the nominal model allocates them (m u1, J u2);
    the derivative comes as the state does, stacked or as rows."""
    d, plant = _disturbance(shared, scen)(t), _true_plant(shared, scen)
    thrust, torque = shared.nominal_mass * u_app[0], shared.nominal_inertia * u_app[1]
    offset = getattr(scen.sensor, "offset", None)
    if offset is None:
        rows = plant_rows_collective(s, thrust, torque, d, plant)
    else:
        # a held measurement y = s + offset (fasjax.SensorNoise in a rollout): the controller
        # evaluates sin and cos of the measured pitch; the true pitch's are formed from
        # them and the offset's (computed once per step), sin(y - o) = sin y cos o - cos y
        # sin o, cos(y - o) = cos y cos o + sin y sin o, instead of a second sine and
        # cosine at every stage: the same values up to the rounding of y = s + o (half an
        # ulp of the pitch). Measured on the example sweep's families (one core, B = 1024):
        # the rollout with sensor noise at 0.81 of the rate without, against 0.77
        sin_y, cos_y = sincos(s[2] + offset[2])
        sin_o, cos_o = sincos(offset[2])
        sin_t, cos_t = sin_y * cos_o - cos_y * sin_o, cos_y * cos_o + sin_y * sin_o
        a_thrust = thrust / plant.mass
        rows = (s[3], s[4], s[5], a_thrust * sin_t + d[0],
                a_thrust * cos_t - plant.gravity + d[1], torque / plant.inertia + d[2])
    return rows if isinstance(s, tuple) else jnp.stack(rows)


def _disturbance(shared: Shared, scen: Scenario) -> Any:
    return shared.disturbance if scen.disturbance is None else scen.disturbance


def _true_plant(shared: Shared, scen: Scenario) -> PlantParams:
    return shared.plant if scen.plant is None else scen.plant


def _measure(scen: Scenario, s: Any, t: Array) -> Array:
    """The measured state: ``s`` itself (a (6,) array, or its six rows) or the sensor's."""
    return s if scen.sensor is None else scen.sensor.measure(s, t)


def _held_sensor(scen: Scenario, t: Array) -> Scenario:
    """The scenario with its sensor sampled at ``t`` (s, a step's start) and held: a sensor
    with a ``held(t)`` method (:class:`fasjax.SensorNoise`) is replaced by the fixed
    measurement it returns, so that the four stages of the step see one sample, computed
    once; other sensors are measured at each stage's time."""
    held = getattr(scen.sensor, "held", None)
    return scen if held is None else dataclasses.replace(scen, sensor=held(t))


def _control(shared: Shared, scen: Scenario, s: State, c: Any, t: Array, ref: Array,
             opts: Options, rows: bool = False, reverse: bool = False
             ) -> tuple[ControlOutput, Inputs]:
    """The controller's inputs at state ``s``. ``rows``: hand the controller the state's six
    rows themselves, not stacked, where it declares ``takes_rows`` and the state is measured
    exactly (``adjoint="stages"``: its backward pass then has no padded copies). ``reverse``:
    call its ``reverse_step`` where it has one (the stages adjoint's backward pass, which
    differentiates this call in reverse mode only). A sensor that declares ``takes_rows``
    (a held one, :func:`_held_sensor`) measures the rows as rows."""
    if rows and getattr(shared.controller, "takes_rows", False) and (
            scen.sensor is None or getattr(scen.sensor, "takes_rows", False)):
        y = _measure(scen, s, t)
    else:
        y = _measure(scen, jnp.stack(s) if isinstance(s, tuple) else s, t)
    ctrl = shared.controller
    out = (ctrl.reverse_step if reverse and hasattr(ctrl, "reverse_step") else ctrl.step)(
        c, y, t, ref)
    return out, _applied(shared, out.u, opts)


def _command_valid(out: ControlOutput) -> Array:
    """The controller's validity flag, False also where its command is not finite.

    A non-finite command would make the RK4 result non-finite, which the failure test catches
    at the same step, so the outcome is unchanged. Testing the command itself (here for stage
    1, in :func:`_rk4_continuous` for stages 2-4) gives it a consumer outside the vector
    field: without one, XLA's CPU compiler would recompute the control law inside the fused
    loops of the plant's rows (where a loss reads only the errors, nothing else consumes it).
    """
    if isinstance(out.u, tuple):
        return out.valid & jnp.isfinite(out.u[0]) & jnp.isfinite(out.u[1])
    return out.valid & jnp.all(jnp.isfinite(out.u))


def _continuous_field(shared: Shared, scen: Scenario, s: State, c: Any, t: Array, ref: Array,
                      opts: Options, rows: bool = False, reverse: bool = False) -> _Instant:
    out, u_app = _control(shared, scen, s, c, t, ref, opts, rows, reverse)
    sdot = _plant(shared, scen, s, u_app, t)
    return _Instant(out.u, u_app, sdot, out.dstate, _command_valid(out))


def _time(k: Array, shared: Shared) -> Array:
    return k.astype(shared.dt.dtype) * shared.dt


def _instant(shared: Shared, scen: Scenario, s: State, carry: _Carry, k: Array,
             ref_table: Array, opts: Options) -> tuple[_Instant, Any, _Hold]:
    """The closed loop at step k's start (state ``s``): inputs, derivatives, and (sampled
    control) the controller state and held inputs after this instant's sample."""
    t = _time(k, shared)
    if opts.control_every == 0:
        inst = _continuous_field(shared, scen, s, carry.c, t, ref_table[2 * k], opts)
        return inst, carry.c, carry.hold

    def sample(c: Any) -> tuple[Any, _Hold]:
        out, u_app = _control(shared, scen, s, c, t, ref_table[2 * k], opts)
        period = opts.control_every * shared.dt
        return _tree_axpy(period, out.dstate, c), _Hold(out.u, u_app, _command_valid(out))

    if opts.control_every == 1:
        # every step samples: no branch is needed; the barrier keeps the sample computed
        # once, as a branch would, instead of fused into each of its consumers (which makes
        # forward mode many times slower)
        c_next, hold = jax.lax.optimization_barrier(sample(carry.c))
    else:
        c_next, hold = jax.lax.cond(k % opts.control_every == 0, sample,
                                    lambda c: (c, carry.hold), carry.c)
    sdot = _plant(shared, scen, s, hold.u_app, t)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, carry.c)
    return _Instant(hold.u_raw, hold.u_app, sdot, zeros, hold.valid), c_next, hold


#: classical RK4 (continuous control): stage i's time offset in steps and its row offset in
#: the reference table (half steps); its weights and the coefficients a_i of k_i in stage
#: i+1's point are ``fasjax._adjoint``'s RK4_WEIGHT and RK4_NEXT
_RK4_TIME = (0.0, 0.5, 0.5, 1.0)
_RK4_REF = (0, 1, 1, 2)


def _rk4_continuous(shared: Shared, scen: Scenario, s: State, c: Any, inst: _Instant,
                    k: Array, ref_table: Array, opts: Options, rows: bool = False
                    ) -> tuple[State, Any, Array]:
    """RK4 step of the continuous-control loop from stage 1 ``inst``: the new state and
    controller state, and whether the commands of stages 2-4 are finite (for the failure
    test, see :func:`_command_valid`: a consumer of each stage's command outside the vector
    field)."""
    h = shared.dt
    t = _time(k, shared)
    ks = [inst]
    for i in (1, 2, 3):
        prev = ks[-1]
        a = RK4_NEXT[i - 1] * h
        point = (_tree_axpy(a, prev.sdot, s), _tree_axpy(a, prev.cdot, c))
        ks.append(_continuous_field(shared, scen, point[0], point[1], t + _RK4_TIME[i] * h,
                                    ref_table[2 * k + _RK4_REF[i]], opts, rows))
    s_new, c_new = rk4_update((s, c), [(ki.sdot, ki.cdot) for ki in ks], h)
    # stages 2-4 call ``step``, whose inputs come stacked
    finite = jnp.all(jnp.isfinite(cast(Array, ks[1].u_raw)))
    for ki in ks[2:]:
        finite = finite & jnp.all(jnp.isfinite(cast(Array, ki.u_raw)))
    return s_new, c_new, finite


def _rk4(shared: Shared, scen: Scenario, s: State, c: Any, inst: _Instant, hold: _Hold,
         k: Array, ref_table: Array, opts: Options) -> tuple[State, Any, Array]:
    """One classical RK4 step from the instant ``inst`` (its first stage): the new state,
    the controller state, and whether the commands inside the step are finite (sampled
    control holds one command, tested at its sample)."""
    if opts.control_every == 0:
        s_new, c_new, finite = _rk4_continuous(shared, scen, s, c, inst, k, ref_table, opts)
        return s_new, c_new, finite
    h = shared.dt
    t = _time(k, shared)

    def f(si: State, ti: Array) -> State:
        return _plant(shared, scen, si, hold.u_app, ti)

    d1 = inst.sdot
    d2 = f(_tree_axpy(0.5 * h, d1, s), t + 0.5 * h)
    d3 = f(_tree_axpy(0.5 * h, d2, s), t + 0.5 * h)
    d4 = f(_tree_axpy(h, d3, s), t + h)
    s_new = rk4_update(s, (d1, d2, d3, d4), h)
    return s_new, c, jnp.ones((), bool)


def _record(shared: Shared, scen: Scenario, s: State, c: Any, t: Array, inst: _Instant,
            hold: _Hold, alive: Array, k: Array, opts: Options) -> dict[str, Array]:
    """What one instant contributes to the metrics: state, commanded input, alive flag, d2,
    and (diagnostics) the true x'', x''', x'''' along the closed-loop flow (forward-mode
    autodiff of the vector field) with Assumption 2's term d1'' + (R1/cos^2 theta) d3
    (:func:`_x_diagnostics`), at every ``diagnostics_every``-th step and at the final
    time."""
    d = _disturbance(shared, scen)(t)
    # the state as it comes, stacked or as rows: stacking the rows here would make the
    # stages adjoint's backward pass transpose the metrics' reads of it into padded copies
    rec = {"s": s, "u_raw": _stacked(inst.u_raw),
           "alive": alive, "d2": d[1]}
    if opts.diagnostics == "basic":
        return rec
    dtype = s[0].dtype

    def diagnose() -> tuple[Array, Array]:
        return _x_diagnostics(shared, scen, s, c, t, inst, hold, opts)

    if opts.diagnostics_every > 1:
        # the predicate depends on the step only, so under vmap this stays a real branch
        on = (k % opts.diagnostics_every == 0) | (k == opts.n_steps)
        n_derivs = 3 if opts.diagnostics == "full" else 2
        rec["psi_x"], rec["xd"] = jax.lax.cond(
            on, diagnose, lambda: (jnp.zeros((), dtype), jnp.zeros(n_derivs, dtype)))
        rec["diag"] = jnp.broadcast_to(on, alive.shape)
    else:
        rec["psi_x"], rec["xd"] = diagnose()
    return rec


def _x_diagnostics(shared: Shared, scen: Scenario, s: State, c: Any, t: Array,
                   inst: _Instant, hold: _Hold, opts: Options) -> tuple[Array, Array]:
    """The x-channel diagnostics at an instant: Assumption 2's term d1'' + (R1/cos^2 theta)
    d3 (m/s^4) and the true x'', x''' (and, "full", x'''') along the closed-loop flow, by
    forward-mode autodiff of the vector field from the instant's derivative ``inst``."""
    dist = _disturbance(shared, scen)
    d = dist(t)
    dtype = s[0].dtype

    def flow(si: State, ci: Any, ti: Array) -> tuple[State, Any]:
        if opts.control_every == 0:
            r = reference_derivatives(shared.reference, ti).astype(dtype)
            fi = _continuous_field(shared, scen, si, ci, ti, r, opts)
            return fi.sdot, fi.cdot
        return (_plant(shared, scen, si, _applied(shared, hold.u_raw, opts), ti),
                jax.tree_util.tree_map(jnp.zeros_like, ci))

    tangent = (inst.sdot, inst.cdot, jnp.ones((), dtype))
    s_dd = jax.jvp(flow, (s, c, t), tangent)[1][0]
    derivs = [inst.sdot[3], s_dd[3]]
    if opts.diagnostics == "full":
        def second(si: Array, ci: Any, ti: Array) -> Array:
            fs, fc = flow(si, ci, ti)
            return jax.jvp(flow, (si, ci, ti), (fs, fc, jnp.ones_like(ti)))[1][0]

        derivs.append(jax.jvp(second, (s, c, t), tangent)[1][3])
    d1_ddot = time_derivatives(lambda ti: dist(ti)[0], t, 2)[2]
    # R1 / cos^2(theta) = u1 / cos(theta) for the FAS law (eq. 6), any controller's u1
    psi_x = d1_ddot + inst.u_raw[0] * d[2] / jnp.cos(s[2])
    return psi_x, jnp.stack(derivs)


def _x_at(shared: Shared, scen: Scenario, s: Array, c: Any, u_raw: Array, k: Array,
          ref_table: Array, opts: Options) -> tuple[Array, Array]:
    """The x-channel diagnostics (:func:`_x_diagnostics`) of instant k from what its record
    holds: the state ``s`` (6,), the controller state ``c`` at the instant and, for sampled
    control, the input held after its sample ``u_raw``."""
    t = _time(k, shared)
    if opts.control_every == 0:
        scen = _held_sensor(scen, t)
        inst = _continuous_field(shared, scen, s, c, t, ref_table[2 * k], opts)
        hold = _Hold(inst.u_raw, inst.u_app, inst.valid)
    else:
        u_app = _applied(shared, u_raw, opts)
        sdot = _plant(shared, scen, s, u_app, t)
        zeros = jax.tree_util.tree_map(jnp.zeros_like, c)
        hold = _Hold(u_raw, u_app, jnp.ones((), bool))
        inst = _Instant(u_raw, u_app, sdot, zeros, hold.valid)
    return _x_diagnostics(shared, scen, s, c, t, inst, hold, opts)


def _x_record(shared: Shared, scen: Scenario, carry: _Carry, k: Array, ref_table: Array,
              opts: Options) -> dict[str, Array]:
    """The record of instant k with its x-channel diagnostics, from the carry at that
    instant (what :func:`_step` records, the instant recomputed): for the rollout's sparse
    diagnostics, which compute these only on their grid, in a branch of their own."""
    t = _time(k, shared)
    s = jnp.stack(carry.s)
    if opts.control_every == 0:
        scen = _held_sensor(scen, t)
    inst, _, hold = _instant(shared, scen, s, carry, k, ref_table, opts)
    rec = _record(shared, scen, s, carry.c, t, inst, hold, carry.alive, k,
                  opts._replace(diagnostics="basic"))
    rec["psi_x"], rec["xd"] = _x_diagnostics(shared, scen, s, carry.c, t, inst, hold, opts)
    rec["diag"] = jnp.ones_like(carry.alive)
    return rec


def _stacked(u: Array | tuple[Array, ...]) -> Array:
    """An array, or a tuple of arrays stacked along a new leading axis."""
    return jnp.stack(u) if isinstance(u, tuple) else u


class _Samples:
    """The recorded states of L instants, (L, 6) or six rows (L,), read as ``s[:, i]``."""

    def __init__(self, s: Array | Rows) -> None:
        self.s = s
        self.dtype = s[0].dtype

    def __getitem__(self, index: tuple) -> Array:
        rows, i = index
        return self.s[i][rows] if isinstance(self.s, tuple) else self.s[rows, i]

    def stacked(self) -> Array:
        return jnp.stack(self.s, axis=-1) if isinstance(self.s, tuple) else self.s


def _chunk(shared: Shared, recs: dict[str, Array], t: Array, refs: Array, tail: Array,
           opts: Options) -> Chunk:
    """Samples of one trajectory over L instants (records with a leading axis L) -> Chunk."""
    s = _Samples(recs["s"])
    L = t.shape[0]
    zeros = jnp.zeros((L,), s.dtype)
    if "xd" in recs:
        xd = recs["xd"]
        e_x = jnp.stack([s[:, 0] - refs[:, 0, 0], s[:, 3] - refs[:, 0, 1],
                         xd[:, 0] - refs[:, 0, 2], xd[:, 1] - refs[:, 0, 3]])
        psi_x = recs["psi_x"]
    else:
        e_x = jnp.stack([s[:, 0] - refs[:, 0, 0], s[:, 3] - refs[:, 0, 1], zeros, zeros])
        psi_x = zeros
    if opts.diagnostics == "full" and "xd" in recs:
        Kx = shared.K_x
        phi_x = (recs["xd"][:, 2] + Kx[0] * e_x[0] + Kx[1] * e_x[1] + Kx[2] * e_x[2]
                 + Kx[3] * e_x[3] - refs[:, 0, 4])
    else:
        phi_x = zeros
    e_z = jnp.stack([s[:, 1] - refs[:, 1, 0], s[:, 4] - refs[:, 1, 1]])
    u_raw = recs["u_raw"].T
    u_app = _applied(shared, recs["u_raw"], opts).T
    f1, f2 = thrusts_from_inputs(u_app.T, shared.nominal_mass, shared.nominal_inertia)
    diag = recs["diag"] if "diag" in recs else jnp.ones((L,), bool)
    return Chunk(e_x=e_x, e_z=e_z, theta=s[:, 2], u_raw=u_raw,
                 thrust_min=jnp.minimum(f1, f2), psi_x=psi_x, psi_z=recs["d2"], phi_x=phi_x,
                 alive=recs["alive"], diag=diag, t=t, tail=tail)


def _saved(shared: Shared, recs: dict[str, Array], ch: Chunk, opts: Options) -> dict:
    """The signals kept for a saved trajectory (leading axis: the saved instants)."""
    return {"states": _Samples(recs["s"]).stacked(),
            "inputs": _applied(shared, recs["u_raw"], opts),
            "inputs_raw": recs["u_raw"],
            "V_z": lyapunov_value(shared.cert.P_z, ch.e_z),
            "V_x": lyapunov_value(shared.cert.P_x, ch.e_x),
            "psi_x": ch.psi_x, "psi_z": ch.psi_z, "phi_x": ch.phi_x}


def _init(shared: Shared, scen: Scenario, opts: Options) -> tuple[_Carry, dict]:
    """Initial carry and accumulators of one trajectory."""
    s = scen.x0
    dtype = s.dtype
    t0 = jnp.zeros((), dtype)
    c = shared.controller.init(_measure(scen, s, t0), t0)
    hold = _Hold(jnp.zeros(2, dtype), jnp.zeros(2, dtype), jnp.ones((), bool))
    carry = _Carry(tuple(s[i] for i in range(6)), c, hold, jnp.ones((), bool),
                   jnp.full((), jnp.inf, dtype))
    return carry, init_accumulators(dtype, opts.smooth_p > 0)


def _step(shared: Shared, scen: Scenario, carry: _Carry, k: Array, ref_table: Array,
          opts: Options) -> tuple[_Carry, dict]:
    """Advance one trajectory by one RK4 step; return the record of step k's start.

    With continuous control the sensor is sampled at the step's start and held over its
    stages (:func:`_held_sensor`); sampled control measures only at its samples."""
    t = _time(k, shared)
    s = jnp.stack(carry.s)
    if opts.control_every == 0:
        scen = _held_sensor(scen, t)
    inst, c, hold = _instant(shared, scen, s, carry, k, ref_table, opts)
    rec = _record(shared, scen, s, carry.c, t, inst, hold, carry.alive, k, opts)
    s_new, c_new, finite = _rk4(shared, scen, s, c, inst, hold, k, ref_table, opts)
    return _advance(shared, carry, inst.valid & finite, hold, s_new, c_new, t, opts), rec


def _advance(shared: Shared, carry: _Carry, valid: Array, hold: _Hold, s_new: State,
             c_new: Any, t: Array, opts: Options, alive: Array | None = None) -> _Carry:
    """The carry after a step: failure test on the RK4 result, failed trajectories frozen.

    ``alive`` (the outcome of the failure test) is computed unless given: the structured
    adjoint passes the one its recomputation stored, so its backward pass does not re-derive it.
    """
    # A law singular at the step's start (its safe denominators kept every stage finite)
    # fails the trajectory at this step; a singularity reached inside the step shows at the
    # next start. |.| < limit is False for NaN and inf, so one check catches both and
    # divergence. The law never writes NaN into the state, so gradients stay finite in
    # reverse mode too.
    # Component by component: the state travels as six flat rows, and a where over the
    # stacked (6,) state makes vmap transpose it to (batch, 6) and back every step. The
    # validity flag enters once, in ``ok``: applied to each row it would make XLA recompute
    # the law's singularity test (a cosine polynomial) in each of the six row updates.
    rows = list(s_new)
    if alive is None:
        ok = valid & (jnp.abs(rows[2]) < shared.theta_limit)
        for r in rows:
            ok = ok & (jnp.abs(r) < shared.divergence_limit)
        for leaf in jax.tree_util.tree_leaves(c_new):
            ok = ok & jnp.all(jnp.isfinite(leaf))
        alive = carry.alive & ok
    # from alive, not ok: XLA would recompute ok (every row's update) for each consumer
    t_fail = jnp.where(carry.alive & ~alive, t + shared.dt, carry.t_fail)

    def keep(new: Any, old: Any) -> Any:
        return jax.tree_util.tree_map(lambda a, b: jnp.where(alive, a, b), new, old)

    hold = keep(hold, carry.hold) if opts.control_every else carry.hold
    s_out = tuple(jnp.where(alive, rows[i], carry.s[i]) for i in range(6))
    return _Carry(s_out, keep(c_new, carry.c), hold, alive, t_fail)


def _final_record(shared: Shared, scen: Scenario, carry: _Carry, ref_table: Array,
                  opts: Options) -> dict:
    k = jnp.asarray(opts.n_steps, jnp.int32)
    s = jnp.stack(carry.s)
    if opts.control_every == 0:
        scen = _held_sensor(scen, _time(k, shared))
    inst, _, hold = _instant(shared, scen, s, carry, k, ref_table, opts)
    return _record(shared, scen, s, carry.c, _time(k, shared), inst, hold, carry.alive, k,
                   opts)


def rollout_block(shared: Shared, scen: Scenario, ref_table: Array,
                  opts: Options) -> tuple[dict, dict]:
    """Roll out a block of trajectories (leaves of ``scen`` carry a leading batch axis).

    Returns ``(metrics, trajectory)``: per-trajectory metrics, and (if ``save_every``) the
    saved samples with shape (batch, n_saved, ...).
    """
    L = chunk_length(opts)
    n_chunks = opts.n_steps // L
    tail = tail_start(opts)
    dtype = scen.x0.dtype
    # batch-last carry: vmap with axis -1 for everything the scans carry
    # the per-trajectory parameters too: (..., batch), so that a disturbance's three
    # channels are three contiguous rows rather than a strided (batch, 3) array
    scen = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, 0, -1), scen)
    carry, acc = jax.vmap(lambda sc: _init(shared, sc, opts), in_axes=-1, out_axes=-1)(scen)
    # sparse diagnostics (not with saved trajectories, whose samples carry theirs): the
    # steps record the basic metrics, the x-channel ones come from a branch on their grid,
    # which after the last step (final_k) also records the final instant, unless that step
    # is on the grid itself or the diagnostics are "full". Not for a block of a single
    # trajectory, which records them in its steps (_record's own branch). XLA's CPU
    # compiler failed to emit the branch's folds for a batch of one, and the final
    # instant's for "full" (an instant's index typed as a float in a fused loop)
    sparse = (opts.diagnostics != "basic" and opts.diagnostics_every > 1
              and not opts.save_every and scen.x0.shape[-1] > 1)
    # every instant saved (fj.simulate's default): the steps record the basic metrics and
    # each chunk's x-channel diagnostics are computed after its steps, for all its instants
    # at once (a single trajectory's derivatives step by step were some 40 small loops a
    # step, the x-channel diagnostics then a third of its time)
    post = opts.diagnostics != "basic" and opts.save_every == 1
    step_opts = opts._replace(diagnostics="basic") if sparse or post else opts
    final_k = (opts.n_steps - 1 if sparse and (opts.n_steps - 1) % opts.diagnostics_every
               and opts.diagnostics != "full" else opts.n_steps)
    v_step = jax.vmap(lambda sc, c, k: _step(shared, sc, c, k, ref_table, step_opts),
                      in_axes=(-1, -1, None), out_axes=-1)

    def chunk_of(r: dict, ks: Array, sh: Shared = shared, tbl: Array = ref_table) -> Chunk:
        """One trajectory's records r at instants ks (leading axis) as a metrics Chunk."""
        return _chunk(sh, r, ks.astype(dtype) * sh.dt, tbl[2 * ks], ks >= tail, opts)

    def fold(acc: dict, recs: dict, ks: Array, sh: Shared = shared,
             tbl: Array = ref_table, diagnostics: str = opts.diagnostics,
             x_only: bool = False, first: Array | None = None) -> dict:
        """Fold records (batch last; leading axis: instants ks) into the accumulators (those
        of ``diagnostics``, or only its x-channel ones; the others are left as they are)."""
        def one(a: dict, r: dict) -> dict:
            return accumulate(a, chunk_of(r, ks, sh, tbl), sh.u_max, sh.cert, diagnostics,
                              opts.smooth_p, x_only, first)

        axes = jax.tree_util.tree_map(lambda _: -1, recs)
        return jax.vmap(one, in_axes=(-1, axes), out_axes=-1)(acc, recs)

    def samples(recs: dict, ks: Array) -> dict:
        """The saved signals of the records at instants ks: (batch, len(ks), ...)."""
        axes = jax.tree_util.tree_map(lambda _: -1, recs)
        return jax.vmap(lambda r: _saved(shared, r, chunk_of(r, ks), opts),
                        in_axes=(axes,), out_axes=0)(recs)

    def step_and_fold(state: tuple, k: Array) -> tuple[tuple, dict]:
        # each step's record is folded at once: no per-chunk record buffers to write and
        # read back, which costs more than folding every step
        c0, a = state
        sc = scen
        if opts.control_every == 0 and getattr(scen.sensor, "held", None) is not None:
            # the step's held measurement, sampled once for the step's stages and record
            t = _time(k, shared)
            sc = jax.vmap(lambda s1: _held_sensor(s1, t), in_axes=-1, out_axes=-1)(scen)
        c, rec = v_step(sc, c0, k)
        a = fold(a, jax.tree_util.tree_map(lambda x: x[None], rec), k[None],
                 diagnostics=step_opts.diagnostics)
        if post:
            rec = dict(rec, c=c0.c)
        if sparse:
            a = jax.lax.cond((k % opts.diagnostics_every == 0) | (k == final_k), x_fold,
                             lambda a, c0, c, k: a, a, c0, c, k)
        return (c, a), (rec if opts.save_every else {})

    def x_fold(a: dict, c0: _Carry, c: _Carry, k: Array) -> dict:
        """The sparse diagnostics' branch after step k (a real branch: its predicate depends
        on the step only): the x-channel record of the step's start (carry ``c0``) on their
        grid folded into the x-channel accumulators, and after the last step the final
        instant's whole record (carry ``c``), so that the final record needs no code of its
        own outside the loop."""
        final = k == final_k
        kx = jnp.where(final, opts.n_steps, k)
        cx = jax.tree_util.tree_map(lambda new, old: jnp.where(final, new, old), c, c0)
        xr = jax.vmap(lambda s1, c1: _x_record(shared, s1, c1, kx, ref_table, opts),
                      in_axes=(-1, -1), out_axes=-1)(scen, cx)
        xr = jax.tree_util.tree_map(lambda x: x[None], xr)
        a = fold(a, xr, kx[None], x_only=True, first=kx == 0)
        if final_k < opts.n_steps:
            # the final instant's basic metrics: off it the fold is masked out (as for a
            # failed trajectory: every basic accumulator is a masked maximum, minimum, sum or
            # last value, and the first instant's V0 was set at step 0)
            masked = dict(xr, alive=xr["alive"] & final)
            a = fold(a, masked, kx[None], diagnostics="basic")
        return a

    def x_post(state: tuple, recs: dict, ks: Array) -> tuple[tuple, dict]:
        """A chunk's x-channel diagnostics from its records (leading axis: instants ks),
        folded into the accumulators and added to the records."""
        def at(r: dict, k: Array) -> tuple[Array, Array]:
            return jax.vmap(
                lambda sc, s1, c1, u1: _x_at(shared, sc, s1, c1, u1, k, ref_table, opts),
                in_axes=(-1, -1, -1, -1), out_axes=-1)(scen, r["s"], r["c"], r["u_raw"])

        psi_x, xd = jax.vmap(at)(recs, ks)
        on = (ks % opts.diagnostics_every == 0) | (ks == opts.n_steps)
        recs = dict(recs, psi_x=psi_x, xd=xd,
                    diag=jnp.broadcast_to(on[:, None], recs["alive"].shape))
        c, a = state
        return (c, fold(a, recs, ks, x_only=True, first=ks[0] == 0)), recs

    def chunk_body(state: tuple, ks: Array) -> tuple[tuple, dict]:
        state, recs = jax.lax.scan(step_and_fold, state, ks)
        if not opts.save_every:
            return state, {}
        if post:
            state, recs = x_post(state, recs, ks)
        pick = slice(None, None, opts.save_every)
        return state, samples(jax.tree_util.tree_map(lambda x: x[pick], recs), ks[pick])

    steps = jnp.arange(opts.n_steps, dtype=jnp.int32).reshape(n_chunks, L)
    if opts.adjoint == "stages":
        carry, acc = _stages_rollout(shared, scen, ref_table, opts, fold)((carry, acc), steps)
        saved = {}
    else:
        # reverse mode keeps only each chunk's carry and recomputes its steps: memory bounded
        # by n_steps / L carries instead of every stage's residuals (no cost in forward mode)
        chunk_body = jax.checkpoint(chunk_body, prevent_cse=False)
        (carry, acc), saved = jax.lax.scan(chunk_body, (carry, acc), steps)
    k_end = jnp.full((1,), opts.n_steps, jnp.int32)
    if final_k == opts.n_steps:  # the final record was not folded in the loop
        last = jax.vmap(lambda sc, c: _final_record(shared, sc, c, ref_table, opts),
                        in_axes=(-1, -1), out_axes=-1)(scen, carry)
        last = jax.tree_util.tree_map(lambda a: a[None], last)
        acc = fold(acc, last, k_end)
    metrics = jax.vmap(lambda a, al, tf: finalize(a, ~al, tf, opts.diagnostics, opts.smooth_p),
                       in_axes=(-1, -1, -1))(acc, carry.alive, carry.t_fail)
    if not opts.save_every:
        return metrics, {}
    saved_last = samples(last, k_end)
    # saved: (n_chunks, batch, L/save_every, ...) -> (batch, n_saved + 1, ...)
    traj = jax.tree_util.tree_map(
        lambda a, b: jnp.concatenate(
            [jnp.moveaxis(a, 1, 0).reshape((a.shape[1], -1) + a.shape[3:]), b], axis=1),
        saved, saved_last)
    return metrics, traj


def _stages_rollout(shared: Shared, scen: Scenario, ref_table: Array, opts: Options,
                    fold: Callable[..., dict]) -> Callable[[tuple, Array], tuple]:
    """The chunk scan for ``adjoint="stages"`` (batch-last block), the step cut into the
    pieces that ``fasjax._adjoint`` differentiates."""
    dtype = scen.x0.dtype

    def folded(sh: Shared, tbl: Array, acc: dict, rec: dict, k: Array) -> dict:
        return fold(acc, jax.tree_util.tree_map(lambda x: x[None], rec), k[None], sh, tbl)

    def parts(args: tuple, state: tuple, k: Array) -> tuple:
        sh, sc, tbl = args
        carry, acc = state

        def one(sc1: Scenario, c1: _Carry) -> tuple:
            t = _time(k, sh)
            sc1 = _held_sensor(sc1, t)
            inst = _continuous_field(sh, sc1, c1.s, c1.c, t, tbl[2 * k], opts, rows=True)
            rec = _record(sh, sc1, c1.s, c1.c, t, inst, c1.hold, c1.alive, k, opts)
            s_new, c_new, finite = _rk4_continuous(sh, sc1, c1.s, c1.c, inst, k, tbl, opts,
                                                   rows=True)
            new = _advance(sh, c1, inst.valid & finite, c1.hold, s_new, c_new, t, opts)
            return new, rec

        new, rec = jax.vmap(one, in_axes=-1, out_axes=-1)(sc, carry)  # batch-last
        return new, folded(sh, tbl, acc, rec, k)

    def glue(args: tuple, state: tuple, inst: _Instant, new: tuple, alive: Array,
             k: Array) -> tuple:
        sh, sc, tbl = args
        carry, acc = state

        def one(sc1: Scenario, c1: _Carry, inst1: _Instant, new1: tuple, al: Array) -> tuple:
            t = _time(k, sh)
            rec = _record(sh, _held_sensor(sc1, t), c1.s, c1.c, t, inst1, c1.hold, c1.alive,
                          k, opts)
            return _advance(sh, c1, inst1.valid, c1.hold, new1[0], new1[1], t, opts,
                            alive=al), rec

        nc, rec = jax.vmap(one, in_axes=-1, out_axes=-1)(sc, carry, inst, new, alive)
        return nc, folded(sh, tbl, acc, rec, k)

    def instant(args: tuple, state: tuple, k: Array) -> _Instant:
        sh, sc, tbl = args

        def one(sc1: Scenario, c1: _Carry) -> _Instant:
            t = _time(k, sh)
            return _continuous_field(sh, _held_sensor(sc1, t), c1.s, c1.c, t, tbl[2 * k],
                                     opts, rows=True)

        return jax.vmap(one, in_axes=-1, out_axes=-1)(sc, state[0])

    def stage(args: tuple, point: tuple, i: Array, k: Array) -> tuple:
        """One trajectory (``args``' scenario and ``point`` without the batch axis)."""
        sh, sc1, tbl = args
        sc1 = _held_sensor(sc1, _time(k, sh))
        t = _time(k, sh) + jnp.asarray(_RK4_TIME, dtype)[i] * sh.dt
        ref = tbl[2 * k + jnp.asarray(_RK4_REF, jnp.int32)[i]]
        inst = _continuous_field(sh, sc1, point[0], point[1], t, ref, opts, rows=True,
                                 reverse=True)
        # the inputs leave stacked, as the glue's record has them (only stage 1's carry a
        # cotangent, and transposing a stack is slicing)
        return inst.sdot, inst.cdot, _stacked(inst.u_raw), _stacked(inst.u_app)

    def run(args: tuple, state: tuple, ks: Array) -> tuple:
        return jax.lax.scan(lambda st, k: (parts(args, st, k), None), state, ks)[0]

    split = getattr(shared.controller, "split_gains", None)
    if split is not None:  # gains as separate scalars: per-trajectory rows in the adjoint
        shared = dataclasses.replace(shared, controller=split())
    args = (shared, scen, ref_table)
    axes = (jax.tree_util.tree_map(lambda _: None, shared),
            jax.tree_util.tree_map(lambda _: -1, scen), None)
    dt_leaf = next(i for i, leaf in enumerate(jax.tree_util.tree_leaves(args))
                   if leaf is shared.dt)
    # the positions x, z enter the closed loop only through the tracking errors (the plant's
    # field does not depend on them): their cotangents are short sums, cheaper recomputed
    # than kept
    return stages_scan(args, axes, StepParts(parts, glue, stage, instant, short_rows=(0, 1)),
                       dt_leaf, run)


def reference_table(reference: Any, dt: Array, n_steps: int, dtype: Any) -> Array:
    """Reference derivatives at every RK4 stage time j dt/2, j = 0..2 n_steps: shape
    (2 n_steps + 1, 2, 5)."""
    times = jnp.arange(2 * n_steps + 1, dtype=dtype) * (0.5 * dt)
    return jax.vmap(lambda t: reference_derivatives(reference, t))(times).astype(dtype)


def _run(shared: Shared, scen: Scenario, opts: Options,
         devices: tuple[Any, ...]) -> tuple[dict, dict]:
    """Roll out a batch already padded to ``len(devices) * n_blocks * opts.block``."""
    dtype = scen.x0.dtype
    ref_table = reference_table(shared.reference, shared.dt, opts.n_steps, dtype)
    n_dev = len(devices)
    batch = scen.x0.shape[0]
    n_blocks = batch // (n_dev * opts.block)

    def split(a: Array) -> Array:
        return a.reshape((n_dev, n_blocks, opts.block) + a.shape[1:])

    def merge(a: Array) -> Array:
        return a.reshape((batch,) + a.shape[3:])

    def per_device(sh: Shared, sc: Scenario, table: Array) -> tuple[dict, dict]:
        sc = jax.tree_util.tree_map(lambda a: a[0], sc)
        if n_blocks == 1 or (opts.adjoint == "stages" and n_blocks <= MAX_UNROLLED_BLOCKS):
            # no lax.map around a single block, nor around the few of adjoint="stages" (one
            # after the other, each its own rollout): under reverse mode JAX's partial
            # evaluation hoists what depends only on the step index (reference rows, a shared
            # disturbance) out of the map as loop-invariant, into a scan of its own whose
            # ~60 scalars per step are stored and read back, each by a kernel of its own
            outs = [rollout_block(sh, jax.tree_util.tree_map(lambda a, b=b: a[b], sc), table,
                                  opts) for b in range(n_blocks)]
            out = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *outs)
        else:
            out = jax.lax.map(lambda blk: rollout_block(sh, blk, table, opts), sc)
        return jax.tree_util.tree_map(lambda a: a[None], out)

    blocks = jax.tree_util.tree_map(split, scen)
    if n_dev == 1:
        out = per_device(shared, blocks, ref_table)
    else:
        mesh = Mesh(np.asarray(devices), ("batch",))
        spec = PartitionSpec("batch")
        out = jax.shard_map(per_device, mesh=mesh,
                            in_specs=(PartitionSpec(), spec, PartitionSpec()),
                            out_specs=spec, check_vma=False)(shared, blocks, ref_table)
    return jax.tree_util.tree_map(merge, out)


#: XLA CPU options for the rollout: fast-math reassociation, contraction and reciprocal
#: multiplication (``x/y`` may become ``x * (1/y)`` where several quotients share a
#: denominator, one more rounding), with NaNs, infinities and library functions honoured (the
#: failure checks compare against NaN); and 512-bit vectors where the CPU has them (LLVM's
#: default is 256, a hedge against the clock drop of early AVX-512 parts; it is only a
#: preference, so CPUs without AVX-512 keep their widest vectors). Both make the rollout
#: faster on an AVX-512 CPU, and XLA's default options leave its CPU code markedly slower,
#: most of all with per-trajectory disturbances. Other backends ignore the xla_cpu_* options.
CPU_COMPILER_OPTIONS: dict[str, bool | int] = {
    "xla_cpu_enable_fast_math": True,
    "xla_cpu_fast_math_honor_nans": True,
    "xla_cpu_fast_math_honor_infs": True,
    "xla_cpu_fast_math_honor_division": False,
    "xla_cpu_fast_math_honor_functions": True,
    "xla_cpu_prefer_vector_width": 512,
}

_run_top = jax.jit(_run, static_argnames=("opts", "devices"),
                   compiler_options=CPU_COMPILER_OPTIONS)
_run_nested = jax.jit(_run, static_argnames=("opts", "devices"))


def run_batch(shared: Shared, scen: Scenario, opts: Options,
              devices: tuple[Any, ...]) -> tuple[dict, dict]:
    """The compiled batched rollout; compiler options apply only to a top-level call, so
    inside another transformation (grad, jacfwd, an enclosing jit) the plain one is used.
    The options are checked here, before anything is traced."""
    check_adjoint(opts)
    fn = _run_top if jax_core.trace_state_clean() else _run_nested
    return fn(shared, scen, opts, devices)


def no_disturbance_if_none(disturbance: Any) -> Any:
    """``None`` means no disturbance."""
    return NoDisturbance() if disturbance is None else disturbance

