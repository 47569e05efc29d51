"""The ESO-based FAS baseline: reduction to the FAS law, observer estimates against linear
theory and against the known disturbance and true derivatives in closed loop, tracking
accuracy, jit/vmap, and its bad-input errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import fasjax as fj
from fasjax.baselines import (
    EsoFasParams,
    bandwidth_gains,
    eso,
    eso_fas_controller,
    linearise_at_hover,
)
from fasjax.controllers import get_controller


def test_with_model_derivatives_and_no_observers_it_is_the_fas_law():
    cfg = fj.paper_setup(robust=False)
    eso_ctrl = eso_fas_controller(cfg, derivatives="model", estimate_disturbance=False)
    fas = fj.make_controller(cfg)
    rng = np.random.default_rng(1)
    ys = jnp.asarray(rng.normal(size=(8, 6)) * np.array([0.5, 0.5, 0.6, 0.5, 0.5, 0.5]))
    ts = jnp.asarray(rng.uniform(0, 6, size=8))
    refs = jax.vmap(lambda t: fj.reference_derivatives(cfg.reference, t))(ts)
    got = jax.jit(jax.vmap(lambda y, t, r: eso_ctrl.step(eso_ctrl.init(y, t), y, t, r).u))(
        ys, ts, refs)
    want = jax.jit(jax.vmap(lambda y, t, r: fas.step((), y, t, r).u))(ys, ts, refs)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def _steady_state(gains, drive_amp, omega_in, times):
    """Linear theory: the ESO  e' = M e + l y(t)  driven by y = A sin(W t) has the steady
    state Im[(jW - M)^-1 l A e^{jWt}] (M = shift matrix - l e_0^T)."""
    n = len(gains)
    M = np.eye(n, k=1) - np.outer(gains, np.eye(n)[0])
    H = np.linalg.solve(1j * omega_in * np.eye(n) - M, np.asarray(gains, complex))
    return np.imag(H[:, None] * drive_amp * np.exp(1j * omega_in * times)[None, :]), H


def test_derivative_chain_matches_linear_theory_and_the_true_derivatives():
    """The tracking differentiator on s = A sin(W t): its estimates (s, s', s'') equal the
    linear steady state to 1e-9, and differ from the analytic derivatives only by the
    observer's lag |H_k(jW) - (jW)^k| A (k = 0, 1, 2)."""
    A, W, bw = 2.0, 3.0, 60.0
    l = bandwidth_gains(bw, 3)
    f = jax.jit(lambda t, e: eso(e, A * jnp.sin(W * t), 0.0, jnp.asarray(l)))
    times = np.linspace(2.0, 4.0, 41)  # 2 s >> the 1/60 s time constant
    sol = solve_ivp(lambda t, e: np.asarray(f(t, e)), (0.0, 4.0), np.zeros(3),
                    method="DOP853", rtol=1e-12, atol=1e-12, t_eval=times)
    want, H = _steady_state(l, A, W, times)
    np.testing.assert_allclose(sol.y, want, atol=1e-8)
    exact = np.stack([A * np.sin(W * times), A * W * np.cos(W * times),
                      -A * W * W * np.sin(W * times)])
    for k in range(3):
        lag = abs(H[k] - (1j * W) ** k) * A
        assert np.max(np.abs(sol.y[k] - exact[k])) <= lag * (1 + 1e-6)
        assert lag <= 0.15 * A * W**k   # and that lag is small at 20x the signal frequency


def _closed_loop(cfg, ctrl, dist, t_final, dt):
    """Own RK4 of eq. (2) with the controller's state (not the library's rollout), recording
    state, controller state and inputs at every step start."""
    g = cfg.gravity
    ref_fn = cfg.reference

    def field(s, c, t):
        out = ctrl.step(c, s, t, fj.reference_derivatives(ref_fn, t))
        return fj.plant_rhs(s, out.u, dist(t), g), out.dstate, out.u

    def axpy(a, x, y):
        return jax.tree_util.tree_map(lambda xi, yi: yi + a * xi, x, y)

    def step(carry, k):
        s, c = carry
        t = k * dt
        k1, c1, u = field(s, c, t)
        k2, c2, _ = field(s + 0.5 * dt * k1, axpy(0.5 * dt, c1, c), t + 0.5 * dt)
        k3, c3, _ = field(s + 0.5 * dt * k2, axpy(0.5 * dt, c2, c), t + 0.5 * dt)
        k4, c4, _ = field(s + dt * k3, axpy(dt, c3, c), t + dt)
        s_new = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        c_new = jax.tree_util.tree_map(lambda ci, a, b, e, d: ci + dt / 6 * (a + 2 * b + 2 * e + d),
                                       c, c1, c2, c3, c4)
        return (s_new, c_new), (s, c, u)

    s0 = jnp.zeros(6)
    n = int(round(t_final / dt))
    ks = jnp.arange(n, dtype=jnp.float64)
    run = jax.jit(lambda s0: jax.lax.scan(step, (s0, ctrl.init(s0, jnp.zeros(()))), ks))
    _, (S, C, U) = run(s0)
    return np.arange(n) * dt, np.asarray(S), jax.tree_util.tree_map(np.asarray, C), np.asarray(U)


AMP = np.array([0.05, 0.04, 0.03])
FREQ = np.array([2.0, 1.5, 1.0])
PHASE = np.array([0.0, 0.3, 0.0])
BIAS = np.array([0.0, 0.02, 0.0])


DIST = fj.Sinusoid(amplitude=AMP, frequency=FREQ, phase=PHASE, bias=BIAS)
BW = 200.0
_RUNS: dict = {}


def _known_disturbance_run(name):
    """Closed loop from rest at the origin under DIST over 16 s (cached per controller)."""
    if name not in _RUNS:
        cfg = fj.paper_setup(disturbance=None)
        if name == "fas_nominal":
            ctrl = fj.make_controller(cfg.replace(robust=False))
        else:
            ctrl = eso_fas_controller(cfg, derivatives=name, bandwidth=BW,
                                      derivative_bandwidth=2 * BW)
        _RUNS[name] = _closed_loop(cfg, ctrl, DIST, 16.0, 1e-3)
    return _RUNS[name]


@pytest.mark.parametrize("derivatives", ["u1", "r1"])
def test_estimates_converge_to_the_known_disturbance_and_the_true_derivatives(derivatives):
    """Closed loop from rest at the origin with a known disturbance d_i = a_i sin(w_i t + p_i)
    + b_i. After 3 s (observer poles at -200 and -400 rad/s):
    * sigma_z equals the linear theory's response of the z-ESO, w^2/(s + w)^2, to the known
      d2 (1e-8), hence the true d2 up to that filter's lag;
    * the x-ESO's x'' equals the true x'' = u1 sin(theta) + d1 (1e-4 m/s^2), and sigma_x the
      lumped disturbance of eq. (21) corrected, d1'' + d3 R1/cos^2 (theta) ("r1"), resp.
      d1'' + d3 R1 ("u1", whose u1'' estimate holds the theta'' part), within 5 %;
    * the chain's s' and s'' (s = u1 or R1) equal central differences of the recorded s
      within 1 % of their ranges."""
    bw, dt = BW, 1e-3
    t, S, C, U = _known_disturbance_run(derivatives)
    late = t >= 3.0
    d = AMP[:, None] * np.sin(FREQ[:, None] * t + PHASE[:, None]) + BIAS[:, None]
    # z: exact linear filter of the known d2 (bias passes with gain 1)
    H = bw**2 / (1j * FREQ[1] + bw) ** 2
    d2_filtered = AMP[1] * np.imag(H * np.exp(1j * (FREQ[1] * t + PHASE[1]))) + BIAS[1]
    np.testing.assert_allclose(C.z[late, 1], d2_filtered[late], atol=1e-8)
    lag = AMP[1] * abs(1 - H)
    assert np.max(np.abs(C.z[late, 1] - d[1, late])) <= lag * (1 + 1e-4)
    # x
    u1, th = U[:, 0], S[:, 2]
    R1 = u1 * np.cos(th)
    np.testing.assert_allclose(C.x[late, 1], (u1 * np.sin(th) + d[0])[late], atol=1e-4)
    d1_ddot = -FREQ[0] ** 2 * AMP[0] * np.sin(FREQ[0] * t + PHASE[0])
    lumped = d1_ddot + d[2] * (R1 / np.cos(th) ** 2 if derivatives == "r1" else R1)
    assert np.max(np.abs(C.x[late, 3] - lumped[late])) <= 0.05 * np.max(np.abs(lumped))
    # derivative chain
    s = u1 if derivatives == "u1" else R1
    s1 = (s[2:] - s[:-2]) / (2 * dt)
    s2 = (s[2:] - 2 * s[1:-1] + s[:-2]) / dt**2
    mid = late[1:-1]
    for est, fd in ((C.chain[1:-1, 1], s1), (C.chain[1:-1, 2], s2)):
        assert np.max(np.abs(est[mid] - fd[mid])) <= 0.01 * np.ptp(fd[mid])


def test_disturbance_rejection_beats_the_model_based_law():
    """Under the same known disturbance, over [12, 16] s (the start's transient has decayed
    as e^-t) the ESOs leave less than a fifth of the tracking error of the plain FAS law with
    the same rows A (no compensator)."""
    t, S_eso, _, _ = _known_disturbance_run("r1")
    _, S_fas, _, _ = _known_disturbance_run("fas_nominal")
    late = t >= 12.0
    ref = np.stack([np.sin(t), np.cos(t)], axis=1)
    e_eso = np.abs(S_eso[late, :2] - ref[late]).max(axis=0)
    e_fas = np.abs(S_fas[late, :2] - ref[late]).max(axis=0)
    assert np.all(e_eso <= 0.2 * e_fas)


@pytest.mark.parametrize("name", ["eso_fas"])
def test_tracks_the_paper_reference_without_disturbance(name):
    """Stated accuracy: from rest at the origin, no disturbance, RK4 at 2 ms in float64:
    |x - x*|, |z - z*| <= 1e-3 m over [10, 20] s and <= 1e-5 m over [15, 20] s (the printed
    FAS poles at -1 1/s set this pace: the plain FAS law gives the same figures)."""
    cfg = fj.paper_setup(disturbance=None)
    res = fj.simulate(cfg, np.zeros(6), t_final=20.0, dt=2e-3, save_every=5,
                      controller=get_controller(name, cfg), diagnostics="basic")
    assert not res.failed
    err = np.abs(res.errors)
    assert err[res.time >= 10.0].max() <= 1e-3
    assert err[res.time >= 15.0].max() <= 1e-5


def test_linearised_eigenvalues_are_the_fas_poles_and_the_observer_poles():
    """Separation: about hover the closed loop's spectrum is the FAS design's poles with the
    observer poles (-w four + two times, the chain's -2w three times)."""
    cfg = fj.paper_setup()
    ctrl = eso_fas_controller(cfg, bandwidth=30.0, derivative_bandwidth=70.0)
    eig = np.linalg.eigvals(linearise_at_hover(ctrl, 9.8, ctrl.hover_state()).closed)
    want = np.concatenate([fj.PRINTED_X_POLES, fj.PRINTED_Z_POLES, [-30.0] * 6, [-70.0] * 3])
    # repeated observer poles split by ~eps^(1/n): compare at 1e-3 relative
    np.testing.assert_allclose(np.sort(eig.real), np.sort(want), rtol=1e-3)
    assert np.max(np.abs(eig.imag)) < 0.05


def test_batch_equals_loop_and_state_is_carried():
    cfg = fj.paper_setup()
    ctrl = get_controller("eso_fas", cfg)
    x0s = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.2, 1.1, 0.1, 0.5, 0.0, 0.0]])
    kw = dict(t_final=1.0, dt=2e-3, controller=ctrl, diagnostics="basic")
    batch = fj.simulate_batch(cfg, x0s, **kw, metrics_only=False, save_every=50)
    for i, x0 in enumerate(x0s):
        one = fj.simulate(cfg, x0, **kw, save_every=50)
        np.testing.assert_allclose(batch.trajectories["states"][i], one.states, rtol=1e-10,
                                   atol=1e-12)
        assert batch.metrics["peak_u2"][i] == pytest.approx(one.metrics["peak_u2"], rel=1e-10)
    ref = fj.reference_derivatives(cfg.reference, 0.3)
    ys = jnp.asarray(x0s)
    cs = jax.vmap(lambda y: ctrl.init(y, jnp.zeros(())))(ys)
    out = jax.jit(jax.vmap(lambda c, y: ctrl.step(c, y, jnp.asarray(0.3), ref)))(cs, ys)
    for i in range(2):
        c = jax.tree_util.tree_map(lambda a, i=i: a[i], cs)
        np.testing.assert_allclose(out.u[i], ctrl.step(c, ys[i], jnp.asarray(0.3), ref).u,
                                   rtol=1e-12)


@pytest.mark.parametrize("name", ["bandwidth", "derivative_bandwidth"])
@pytest.mark.parametrize("value,err", [(0.0, ValueError), (-5.0, ValueError),
                                       (float("nan"), ValueError), (float("inf"), ValueError),
                                       (True, TypeError), ("100", TypeError)])
def test_bad_bandwidths_raise(name, value, err):
    with pytest.raises(err, match=name):
        EsoFasParams(**{name: value})
    with pytest.raises(err, match=name):
        eso_fas_controller(fj.paper_setup(), **{name: value})


def test_bad_derivative_source_raises():
    with pytest.raises(ValueError, match="derivatives"):
        EsoFasParams(derivatives="numerical")


def test_unstable_fas_rows_are_rejected_naming_the_eigenvalue():
    cfg = fj.paper_setup(robust=False)
    g = fj.design(cfg)
    A_bad = np.array([7.5, 19.25, -17.75, 7.0])
    bad = dataclasses.replace(g, x=dataclasses.replace(g.x, A=A_bad))
    roots = np.roots(np.concatenate([[1.0], A_bad[::-1]]))
    worst = roots[np.argmax(roots.real)]
    assert worst.real > 0
    with pytest.raises(ValueError, match="not asymptotically stable") as info:
        eso_fas_controller(cfg, gains=bad)
    assert f"{worst.real:.6g}" in str(info.value)


def test_sampled_check_agrees_with_simulation():
    """At a 10 ms sample-and-hold period the 100 rad/s observers are unstable: rejected, and
    with the check skipped the simulation indeed fails. At 2 ms the check passes."""
    slow = fj.paper_setup(control_period=0.01, disturbance=None)
    with pytest.raises(ValueError, match="sample-and-hold"):
        eso_fas_controller(slow)
    bad = fj.simulate_batch(slow, np.zeros((1, 6)), controller=eso_fas_controller(
        slow, check=False), t_final=4.0, dt=1e-3, diagnostics="basic")
    assert bad.metrics["failed"][0]
    eso_fas_controller(slow.replace(control_period=0.002))
