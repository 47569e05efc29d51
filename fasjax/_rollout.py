"""Fixed-step RK4 rollouts of the closed loop in ``lax.scan``, single and batched.

Data flow: a :class:`Shared` pytree (controller, reference, nominal model, certificate, step)
is the same for every trajectory; a :class:`Scenario` pytree (initial state, disturbance,
true plant, sensor) varies per trajectory and carries the batch axis. The reference and its
derivatives depend on time only: they are tabulated once per RK4 stage time, outside the
batch. Batches are cut into blocks rolled out one after the other (``lax.map``), so that the
working set stays in cache, and the blocks are spread over the devices (``shard_map``).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.sharding import Mesh, PartitionSpec

from ._controller import ControlOutput
from ._derivatives import time_derivatives
from ._disturbance import NoDisturbance
from ._metrics import (
    Certificate,
    Sample,
    accumulate,
    finalize,
    init_accumulators,
    lyapunov_value,
)
from ._plant import PlantParams, plant_rhs_thrusts, thrusts_from_inputs
from ._pytree import pytree_dataclass
from ._reference import reference_derivatives


@pytree_dataclass
class Scenario:
    """What varies from one trajectory to the next (leaves may carry a leading batch axis).

    Attributes:
        x0: initial state (6,): x, z (m), theta (rad), xdot, zdot (m/s), thetadot (rad/s).
        disturbance: callable pytree t -> (d1, d2, d3).
        plant: the true vehicle parameters.
        sensor: None (the controller sees the true state) or a pytree with
            ``measure(state, t) -> measured state``.
    """

    x0: Array
    disturbance: Any
    plant: PlantParams
    sensor: Any = None


@pytree_dataclass
class Shared:
    """What every trajectory of a rollout shares (no batch axis)."""

    controller: Any
    reference: Any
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
        diagnostics: "basic", "lyapunov" (adds V_x and Assumption 2) or "full" (adds phi_x).
        block: trajectories per block (``lax.map`` over blocks).
    """

    n_steps: int
    save_every: int = 0
    control_every: int = 0
    saturate: bool = False
    diagnostics: str = "lyapunov"
    block: int = 256


class _Instant(NamedTuple):
    u_raw: Array
    u_app: Array
    sdot: Array
    cdot: Any
    valid: Array


class _Hold(NamedTuple):
    u_raw: Array
    u_app: Array
    valid: Array


class _Carry(NamedTuple):
    s: Array
    c: Any
    hold: _Hold
    alive: Array
    t_fail: Array
    V0: Array
    acc: dict
    record: dict


def _tree_axpy(a: Array, x: Any, y: Any) -> Any:
    return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)


def _applied(shared: Shared, u: Array, opts: Options) -> Array:
    return jnp.clip(u, -shared.u_max, shared.u_max) if opts.saturate else u


def _plant(shared: Shared, scen: Scenario, s: Array, u_app: Array, t: Array) -> Array:
    """Closed-loop plant: commanded inputs -> rotor thrusts (nominal model) -> eq. (1)."""
    f1, f2 = thrusts_from_inputs(u_app, shared.nominal_mass, shared.nominal_inertia)
    return plant_rhs_thrusts(s, f1, f2, scen.disturbance(t), scen.plant)


def _measure(scen: Scenario, s: Array, t: Array) -> Array:
    return s if scen.sensor is None else scen.sensor.measure(s, t)


def _control(shared: Shared, scen: Scenario, s: Array, c: Any, t: Array, ref: Array,
             opts: Options) -> tuple[ControlOutput, Array]:
    out = shared.controller.step(c, _measure(scen, s, t), t, ref)
    return out, _applied(shared, out.u, opts)


def _continuous_field(shared: Shared, scen: Scenario, s: Array, c: Any, t: Array, ref: Array,
                      opts: Options) -> _Instant:
    out, u_app = _control(shared, scen, s, c, t, ref, opts)
    return _Instant(out.u, u_app, _plant(shared, scen, s, u_app, t), out.dstate, out.valid)


def _instant(shared: Shared, scen: Scenario, carry: _Carry, k: Array, ref_table: Array,
             opts: Options) -> tuple[_Instant, Any, _Hold]:
    """The closed loop at step k's start: inputs, derivatives, and (sampled control) the
    controller state and held inputs after this instant's sample."""
    t = k.astype(carry.s.dtype) * shared.dt
    if opts.control_every == 0:
        inst = _continuous_field(shared, scen, carry.s, carry.c, t, ref_table[2 * k], opts)
        return inst, carry.c, carry.hold

    def sample(c: Any) -> tuple[Any, _Hold]:
        out, u_app = _control(shared, scen, carry.s, c, t, ref_table[2 * k], opts)
        period = opts.control_every * shared.dt
        return _tree_axpy(period, out.dstate, c), _Hold(out.u, u_app, out.valid)

    c_next, hold = jax.lax.cond(k % opts.control_every == 0, sample,
                                lambda c: (c, carry.hold), carry.c)
    sdot = _plant(shared, scen, carry.s, hold.u_app, t)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, carry.c)
    return _Instant(hold.u_raw, hold.u_app, sdot, zeros, hold.valid), c_next, hold


def _rk4(shared: Shared, scen: Scenario, carry: _Carry, c: Any, inst: _Instant, hold: _Hold,
         k: Array, ref_table: Array, opts: Options) -> tuple[Array, Any, Array]:
    """One classical RK4 step from the instant ``inst`` (the first stage)."""
    h = shared.dt
    t = k.astype(carry.s.dtype) * h
    s = carry.s
    if opts.control_every == 0:
        def field(si: Array, ci: Any, ti: Array, ref: Array) -> _Instant:
            return _continuous_field(shared, scen, si, ci, ti, ref, opts)

        k1 = inst
        k2 = field(s + 0.5 * h * k1.sdot, _tree_axpy(0.5 * h, k1.cdot, c), t + 0.5 * h,
                   ref_table[2 * k + 1])
        k3 = field(s + 0.5 * h * k2.sdot, _tree_axpy(0.5 * h, k2.cdot, c), t + 0.5 * h,
                   ref_table[2 * k + 1])
        k4 = field(s + h * k3.sdot, _tree_axpy(h, k3.cdot, c), t + h, ref_table[2 * k + 2])
        s_new = s + (h / 6.0) * (k1.sdot + 2.0 * (k2.sdot + k3.sdot) + k4.sdot)
        c_new = jax.tree_util.tree_map(
            lambda ci, a, b, cc, d: ci + (h / 6.0) * (a + 2.0 * (b + cc) + d),
            c, k1.cdot, k2.cdot, k3.cdot, k4.cdot)
        valid = k1.valid & k2.valid & k3.valid & k4.valid
        return s_new, c_new, valid

    def f(si: Array, ti: Array) -> Array:
        return _plant(shared, scen, si, hold.u_app, ti)

    d1 = inst.sdot
    d2 = f(s + 0.5 * h * d1, t + 0.5 * h)
    d3 = f(s + 0.5 * h * d2, t + 0.5 * h)
    d4 = f(s + h * d3, t + h)
    s_new = s + (h / 6.0) * (d1 + 2.0 * (d2 + d3) + d4)
    return s_new, c, hold.valid


def _sample(shared: Shared, scen: Scenario, s: Array, c: Any, t: Array, ref: Array,
            inst: _Instant, hold: _Hold, opts: Options) -> Sample:
    """Error coordinates and lumped disturbances at one instant, on true derivatives
    (differentiating the closed-loop flow by forward-mode autodiff)."""
    dtype = s.dtype
    e_z = jnp.stack([s[1] - ref[1, 0], s[4] - ref[1, 1]])
    f1, f2 = thrusts_from_inputs(inst.u_app, shared.nominal_mass, shared.nominal_inertia)
    zero = jnp.zeros((), dtype)
    d = scen.disturbance(t)
    if opts.diagnostics == "basic":
        e_x = jnp.stack([s[0] - ref[0, 0], s[3] - ref[0, 1], zero, zero])
        return Sample(e_x, e_z, inst.u_raw, jnp.minimum(f1, f2), zero, d[1], zero)

    def flow(si: Array, ci: Any, ti: Array) -> tuple[Array, Any]:
        if opts.control_every == 0:
            r = reference_derivatives(shared.reference, ti).astype(dtype)
            fi = _continuous_field(shared, scen, si, ci, ti, r, opts)
            return fi.sdot, fi.cdot
        return (_plant(shared, scen, si, hold.u_app, ti),
                jax.tree_util.tree_map(jnp.zeros_like, ci))

    one = jnp.ones((), dtype)
    tangent = (inst.sdot, inst.cdot, one)
    (_, _), (s_dd, _) = jax.jvp(flow, (s, c, t), tangent)
    e_x = jnp.stack([s[0] - ref[0, 0], s[3] - ref[0, 1], inst.sdot[3] - ref[0, 2],
                     s_dd[3] - ref[0, 3]])
    d1_ddot = time_derivatives(lambda ti: scen.disturbance(ti)[0], t, 2)[2]
    psi_x = d1_ddot + inst.u_raw[0] * d[2] / jnp.cos(s[2])
    phi_x = zero
    if opts.diagnostics == "full":
        def second(si: Array, ci: Any, ti: Array) -> Array:
            fs, fc = flow(si, ci, ti)
            return jax.jvp(flow, (si, ci, ti), (fs, fc, jnp.ones_like(ti)))[1][0]

        s_ddd = jax.jvp(second, (s, c, t), tangent)[1]
        phi_x = s_ddd[3] + jnp.dot(shared.K_x, e_x) - ref[0, 4]
    return Sample(e_x, e_z, inst.u_raw, jnp.minimum(f1, f2), psi_x, d[1], phi_x)


def _record(smp: Sample, s: Array, inst: _Instant, cert: Certificate) -> dict[str, Array]:
    return {"states": s, "inputs": inst.u_app, "inputs_raw": inst.u_raw,
            "V_z": lyapunov_value(cert.P_z, smp.e_z), "V_x": lyapunov_value(cert.P_x, smp.e_x),
            "psi_x": smp.psi_x, "psi_z": smp.psi_z, "phi_x": smp.phi_x}


def _trajectory_init(shared: Shared, scen: Scenario, ref_table: Array,
                     opts: Options) -> _Carry:
    s = scen.x0
    dtype = s.dtype
    t0 = jnp.zeros((), dtype)
    c = shared.controller.init(_measure(scen, s, t0), t0)
    hold = _Hold(jnp.zeros(2, dtype), jnp.zeros(2, dtype), jnp.ones((), bool))
    carry = _Carry(s, c, hold, jnp.ones((), bool), jnp.full((), jnp.inf, dtype),
                   jnp.zeros(2, dtype), init_accumulators(dtype), {})
    inst, c1, hold1 = _instant(shared, scen, carry, jnp.zeros((), jnp.int32), ref_table, opts)
    smp = _sample(shared, scen, s, c, t0, ref_table[0], inst, hold1, opts)
    V0 = jnp.stack([lyapunov_value(shared.cert.P_x, smp.e_x),
                    lyapunov_value(shared.cert.P_z, smp.e_z)])
    record = _record(smp, s, inst, shared.cert) if opts.save_every else {}
    return carry._replace(V0=V0, record=record)


def _trajectory_step(shared: Shared, scen: Scenario, carry: _Carry, k: Array,
                     ref_table: Array, opts: Options) -> _Carry:
    """Advance one trajectory by one RK4 step, folding the sample at step k into the metrics."""
    dtype = carry.s.dtype
    t = k.astype(dtype) * shared.dt
    inst, c, hold = _instant(shared, scen, carry, k, ref_table, opts)
    smp = _sample(shared, scen, carry.s, carry.c, t, ref_table[2 * k], inst, hold, opts)
    tail = k >= (opts.n_steps // 2)
    acc = accumulate(carry.acc, smp, t, carry.alive, tail, shared.u_max, shared.cert,
                     (carry.V0[0], carry.V0[1]), opts.diagnostics)
    record = carry.record
    if opts.save_every:
        new = _record(smp, carry.s, inst, shared.cert)
        first = k % opts.save_every == 0
        record = jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), new, record)
    s_new, c_new, valid = _rk4(shared, scen, carry, c, inst, hold, k, ref_table, opts)
    ok = (valid & jnp.all(jnp.isfinite(s_new)) & (jnp.abs(s_new[2]) < shared.theta_limit)
          & jnp.all(jnp.abs(s_new) < shared.divergence_limit))
    ok = ok & jnp.all(jnp.array([jnp.all(jnp.isfinite(leaf))
                                 for leaf in jax.tree_util.tree_leaves(c_new)] or [True]))
    alive = carry.alive & ok
    t_fail = jnp.where(carry.alive & ~ok, t + shared.dt, carry.t_fail)
    keep = lambda new, old: jnp.where(alive, new, old)  # noqa: E731
    s_out = keep(s_new, carry.s)
    c_out = jax.tree_util.tree_map(keep, c_new, carry.c)
    hold = _Hold(*(keep(a, b) for a, b in zip(hold, carry.hold, strict=True)))
    return _Carry(s_out, c_out, hold, alive, t_fail, carry.V0, acc, record)


def _trajectory_final(shared: Shared, scen: Scenario, carry: _Carry, ref_table: Array,
                      opts: Options) -> tuple[dict, dict]:
    k = jnp.asarray(opts.n_steps, jnp.int32)
    t = k.astype(carry.s.dtype) * shared.dt
    inst, _, hold = _instant(shared, scen, carry, k, ref_table, opts)
    smp = _sample(shared, scen, carry.s, carry.c, t, ref_table[2 * k], inst, hold, opts)
    acc = accumulate(carry.acc, smp, t, carry.alive, jnp.ones((), bool), shared.u_max,
                     shared.cert, (carry.V0[0], carry.V0[1]), opts.diagnostics)
    metrics = finalize(acc, ~carry.alive, carry.t_fail, opts.diagnostics)
    record = _record(smp, carry.s, inst, shared.cert) if opts.save_every else {}
    return metrics, record


def rollout_block(shared: Shared, scen: Scenario, ref_table: Array,
                  opts: Options) -> tuple[dict, dict]:
    """Roll out a block of trajectories (leaves of ``scen`` carry a leading batch axis).

    Returns ``(metrics, trajectory)``: per-trajectory metrics, and (if ``save_every``) the
    saved samples with shape (batch, n_saved, ...).
    """
    v_init = jax.vmap(lambda sc: _trajectory_init(shared, sc, ref_table, opts))
    v_step = jax.vmap(lambda sc, c, k: _trajectory_step(shared, sc, c, k, ref_table, opts),
                      in_axes=(0, 0, None))
    v_final = jax.vmap(lambda sc, c: _trajectory_final(shared, sc, c, ref_table, opts))
    carry = v_init(scen)

    def body(c: _Carry, k: Array) -> tuple[_Carry, None]:
        return v_step(scen, c, k), None

    steps = jnp.arange(opts.n_steps, dtype=jnp.int32)
    if opts.save_every:
        n_save = opts.n_steps // opts.save_every

        def outer(c: _Carry, ks: Array) -> tuple[_Carry, dict]:
            c, _ = jax.lax.scan(body, c, ks)
            return c, c.record

        carry, saved = jax.lax.scan(outer, carry, steps.reshape(n_save, opts.save_every))
        metrics, last = v_final(scen, carry)
        traj = jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([jnp.swapaxes(a, 0, 1), b[:, None]], axis=1),
            saved, last)
        return metrics, traj
    carry, _ = jax.lax.scan(body, carry, steps)
    metrics, _ = v_final(scen, carry)
    return metrics, {}


def reference_table(reference: Any, dt: Array, n_steps: int, dtype: Any) -> Array:
    """Reference derivatives at every RK4 stage time j dt/2, j = 0..2 n_steps: (2n+1, 2, 5)."""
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


run_batch = jax.jit(_run, static_argnames=("opts", "devices"))


def default_scenario_parts(disturbance: Any) -> Any:
    """``None`` means no disturbance."""
    return NoDisturbance() if disturbance is None else disturbance
