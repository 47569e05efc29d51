"""The rollout: integrator accuracy against scipy, order of convergence, batching, precision,
sampled control, decimation, metrics and failure handling."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fasjax as fj

X0 = np.array([0.2, 0.6, 0.3, 0.1, -0.2, 0.1])


def _scipy_reference(cfg, x0, t_final):
    ctrl = fj.make_controller(cfg)
    dist = cfg.disturbance

    @jax.jit
    def rhs(t, s):
        return fj.plant_rhs(s, ctrl(s, t), dist(t), cfg.gravity)

    return solve_ivp(lambda t, s: np.asarray(rhs(t, s)), (0.0, t_final), x0, method="DOP853",
                     rtol=1e-11, atol=1e-12, dense_output=True)


@pytest.mark.parametrize("robust,dt", [(False, 1e-3), (True, 1.25e-4)])
def test_rollout_matches_scipy_dop853(robust, dt):
    """robust=True has a fast closed-loop mode near -256 rad/s (compensator gains), so RK4
    needs a smaller step for 1e-8; at dt = 1 ms its error is ~2e-6."""
    cfg = fj.paper_setup(robust=robust)
    t_final = 2.0
    sol = _scipy_reference(cfg, X0, t_final)
    res = fj.simulate(cfg, X0, t_final=t_final, dt=dt, save_every=int(round(0.01 / dt)))
    assert np.max(np.abs(res.states - sol.sol(res.time).T)) <= 1e-8


def test_rk4_converges_at_fourth_order():
    cfg = fj.paper_setup(robust=False)
    t_final = 2.0
    sol = _scipy_reference(cfg, X0, t_final)
    errors = []
    for dt in (0.02, 0.01, 0.005):
        res = fj.simulate(cfg, X0, t_final=t_final, dt=dt, save_every=int(round(0.1 / dt)))
        errors.append(np.max(np.abs(res.states[-1] - sol.y[:, -1])))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 12) & (ratios < 20)), ratios  # 2^4 = 16


def test_batch_equals_loop_of_single_rollouts():
    cfg = fj.paper_setup()
    rng = np.random.default_rng(1)
    x0s = np.tile(X0, (5, 1)) + rng.normal(0, 0.05, (5, 6))
    dist = fj.Sinusoid(amplitude=rng.uniform(0, 0.05, (5, 3)),
                       frequency=rng.uniform(1, 4, (5, 3)), phase=rng.uniform(0, 6, (5, 3)),
                       bias=np.zeros((5, 3)))
    batch = fj.simulate_batch(cfg, x0s, dist, t_final=1.0, dt=1e-3, metrics_only=False,
                              save_every=10, block=2, diagnostics_every=1)
    for i in range(5):
        di = jax.tree_util.tree_map(lambda a, i=i: a[i], dist)
        single = fj.simulate(cfg.replace(disturbance=di), x0s[i], t_final=1.0, dt=1e-3,
                             save_every=10, diagnostics="lyapunov")
        np.testing.assert_allclose(batch.trajectories["states"][i], single.states, rtol=1e-12,
                                   atol=1e-12)
        for k, v in single.metrics.items():
            np.testing.assert_allclose(batch.metrics[k][i], v, rtol=1e-10, atol=1e-12,
                                       err_msg=k)


def test_float32_agrees_with_float64_to_float32_precision():
    cfg = fj.paper_setup(robust=False)
    r64 = fj.simulate(cfg, X0, t_final=5.0, dt=1e-3, save_every=10)
    r32 = fj.simulate(cfg, X0.astype(np.float32), t_final=5.0, dt=1e-3, save_every=10)
    assert r32.states.dtype == np.float32 and r64.states.dtype == np.float64
    scale = np.max(np.abs(r64.states), axis=0)
    assert np.max(np.abs(r32.states - r64.states) / scale) < 2e-4


def test_sampled_control_holds_the_input_between_samples():
    cfg = fj.paper_setup(control_period=0.01, robust=False)
    res = fj.simulate(cfg, X0, t_final=0.5, dt=1e-3)
    assert not res.failed
    u = res.inputs
    for k0 in range(0, 500, 10):
        np.testing.assert_array_equal(u[k0:k0 + 10], np.broadcast_to(u[k0], (10, 2)))
    assert not np.allclose(u[0], u[10])
    # the held input is the controller's output at the sample instant
    ctrl = fj.make_controller(cfg)
    np.testing.assert_allclose(u[20], ctrl(res.states[20], res.time[20]), rtol=1e-10)


def test_control_period_equal_to_dt_samples_every_step_start():
    """The held input of every step is the controller at that step's start (with the
    Lyapunov diagnostics saved: this combination once crashed XLA's CPU compiler)."""
    cfg = fj.paper_setup(control_period=0.004)
    res = fj.simulate(cfg, X0, t_final=0.2, dt=0.004, diagnostics="lyapunov")
    assert not res.failed
    ctrl = fj.make_controller(cfg)
    for k in (0, 1, 17, 49):
        np.testing.assert_allclose(res.inputs[k], ctrl(res.states[k], res.time[k]),
                                   rtol=1e-10)


def test_sampled_control_matches_piecewise_exact_integration():
    """Zero-order hold: between samples the plant sees a constant input; integrate each
    interval with scipy and compare."""
    cfg = fj.paper_setup(control_period=0.02, robust=False)
    res = fj.simulate(cfg, X0, t_final=0.4, dt=1e-3)
    ctrl = fj.make_controller(cfg)
    s = X0.copy()
    for j in range(20):
        t0 = 0.02 * j
        u = ctrl(s, t0)
        sol = solve_ivp(lambda t, x, u=u: np.asarray(
            fj.plant_rhs(x, u, cfg.disturbance(jnp.asarray(t)), cfg.gravity)),
            (t0, t0 + 0.02), s, method="DOP853", rtol=1e-12, atol=1e-12)
        s = sol.y[:, -1]
    np.testing.assert_allclose(res.states[-1], s, atol=1e-10)


def test_decimation_keeps_every_nth_sample():
    cfg = fj.paper_setup()
    full = fj.simulate(cfg, X0, t_final=1.0, dt=1e-3, save_every=1)
    dec = fj.simulate(cfg, X0, t_final=1.0, dt=1e-3, save_every=50)
    assert dec.time.shape == (21,)
    np.testing.assert_allclose(dec.states, full.states[::50], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(dec.time, full.time[::50])


def test_metrics_equal_their_definition_on_the_saved_trajectory():
    cfg = fj.paper_setup()
    res = fj.simulate(cfg, X0, t_final=4.0, dt=1e-3, save_every=1)
    m = res.metrics
    e = res.errors
    assert m["max_abs_ex"] == pytest.approx(np.max(np.abs(e[:, 0])), rel=1e-12)
    assert m["rms_ez"] == pytest.approx(np.sqrt(np.mean(e[:, 1] ** 2)), rel=1e-10)
    half = res.time >= 2.0
    assert m["max_abs_ez_tail"] == pytest.approx(np.max(np.abs(e[half, 1])), rel=1e-12)
    assert m["peak_u2"] == pytest.approx(np.max(np.abs(res.inputs_raw[:, 1])), rel=1e-12)
    thrust_min = np.minimum(res["f1"], res["f2"]).min()
    assert m["min_thrust"] == pytest.approx(thrust_min, rel=1e-12)
    over = (np.abs(res.inputs_raw) > 50).any(axis=1)
    assert m["violation_fraction"] == pytest.approx(over.mean(), abs=1e-12)
    g = fj.design(cfg)
    ez = np.stack([e[:, 1], res["zdot"] - np.asarray(
        jax.vmap(lambda t: fj.reference_derivatives(cfg.reference, t)[1, 1])(res.time))])
    Vz = 0.5 * np.einsum("it,ij,jt->t", ez, g.z.P, ez)
    np.testing.assert_allclose(res["V_z"], Vz, rtol=1e-10, atol=1e-14)


def test_saturation_clips_the_applied_input_and_is_measured():
    x0 = np.array([1.0, -1.0, 0.4, 0.0, 0.0, 0.0])
    cfg = fj.paper_setup(saturate=True, u_max=(30.0, 20.0))
    res = fj.simulate(cfg, x0, t_final=1.0, dt=1e-3)
    assert np.max(np.abs(res.inputs[:, 0])) <= 30.0 and np.max(np.abs(res.inputs[:, 1])) <= 20
    assert res.metrics["bound_violation"] and res.metrics["peak_u2"] > 20.0
    np.testing.assert_allclose(res.inputs, np.clip(res.inputs_raw, [-30, -20], [30, 20]))


def test_failure_is_flagged_with_its_time_and_never_a_nan_metric():
    # the stated gains (x10) with the compensator from far off: theta runs away quickly
    cfg = fj.paper_setup(gains="stated")
    x0s = np.array([[2.0, -1.0, 0.5, 0.0, 0.0, 0.0], X0])
    out = fj.simulate_batch(cfg, x0s, t_final=1.0, dt=1e-3)
    assert out.failed[0] and not out.failed[1]
    assert 0 < out.metrics["t_fail"][0] < 1.0 and np.isinf(out.metrics["t_fail"][1])
    for k, v in out.metrics.items():
        assert np.all(np.isfinite(np.asarray(v, float)[~np.isinf(np.asarray(v, float))])), k
    summary = out.summary()
    assert summary["failure_rate"]["value"] == 0.5
    assert summary["max_abs_ex"]["max"] == pytest.approx(out.metrics["max_abs_ex"][1])


def test_gradient_stays_finite_through_a_failed_trajectory():
    cfg = fj.paper_setup(gains="stated")
    x0s = np.array([[2.0, -1.0, 0.5, 0.0, 0.0, 0.0]])
    opts = fj.Options(n_steps=500, diagnostics="basic")
    scen = fj.make_scenarios(cfg, x0s, dtype=np.float64)

    def loss(poles):
        g = fj.design_gains(poles, jnp.asarray(cfg.z_poles), mu=cfg.mu, epsilon=cfg.epsilon,
                            rho=jnp.asarray(cfg.rho))
        shared = fj.make_shared(cfg, 1e-3, gains=g, dtype=np.float64)
        m, _ = fj.rollout(shared, scen, opts)
        return jnp.sum(m["rms_ex"]), m["failed"]

    (value, failed), grad = jax.value_and_grad(loss, has_aux=True)(jnp.asarray(cfg.x_poles))
    assert bool(failed[0])
    assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(grad)))
    fwd = jax.jacfwd(lambda p: loss(p)[0])(jnp.asarray(cfg.x_poles))
    assert np.all(np.isfinite(np.asarray(fwd)))


def test_model_mismatch_is_simulated_with_true_parameters():
    cfg = fj.paper_setup(disturbance=None, robust=False)
    heavy = cfg.replace(plant=fj.PlantParams(mass=1.2, inertia=0.01, gravity=9.8))
    x0 = np.array([0.0, 1.0, 0.0, 1.0, 0.0, 0.0])  # on the reference at t = 0
    a = fj.simulate(cfg, x0, t_final=2.0, dt=1e-3, save_every=10)
    b = fj.simulate(heavy, x0, t_final=2.0, dt=1e-3, save_every=10)
    assert a.metrics["max_abs_ez"] < 1e-6
    assert b.metrics["max_abs_ez"] > 1e-2  # too little thrust for the heavier vehicle


def test_sparse_diagnostics_are_the_maxima_over_their_grid():
    cfg = fj.paper_setup()
    full = fj.simulate(cfg, X0, t_final=2.0, dt=1e-3, save_every=1, diagnostics="lyapunov")
    sparse = fj.simulate_batch(cfg, X0[None], t_final=2.0, dt=1e-3, diagnostics="lyapunov",
                               diagnostics_every=10).metrics
    grid = slice(None, None, 10)
    assert sparse["V_x_max"][0] == pytest.approx(np.max(full["V_x"][grid]), rel=1e-5)
    assert sparse["psi_x_max"][0] == pytest.approx(np.max(np.abs(full["psi_x"][grid])),
                                                   rel=1e-5)
    assert sparse["V_x_final"][0] == pytest.approx(full["V_x"][-1], rel=1e-5)
    # the state-only metrics do not depend on it
    assert sparse["max_abs_ex"][0] == pytest.approx(full.metrics["max_abs_ex"], rel=1e-6)
    assert sparse["V_z_max"][0] == pytest.approx(full.metrics["V_z_max"], rel=1e-6)


def test_block_size_balances_blocks_and_bounds_padding():
    from fasjax._simulate import block_size

    for per_device in (1, 7, 16, 17, 100, 1000, 2049, 2500, 5000, 10_000, 12_345):
        for max_block in (1, 8, 16, 256, 1000, 1024, 2048):
            b = block_size(per_device, max_block)
            n = -(-per_device // b)
            assert 1 <= b <= max(max_block, 1)
            assert n == -(-per_device // max_block)  # no more blocks than needed
            assert n * b - per_device < n * 16  # padding below 16 rows per block
            if b > 16 and -(-b // 16) * 16 <= max_block:
                assert b % 16 == 0
