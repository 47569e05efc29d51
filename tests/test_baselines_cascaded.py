"""The cascaded baseline: tracking accuracy, its gain design against the FAS poles, the
hover linearisation against a hand-derived matrix, jit/vmap, and its bad-input errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fasjax as fj
from fasjax._derivatives import time_derivatives
from fasjax.baselines import (
    CascadedGains,
    atan2_derivatives,
    cascaded_controller,
    design_cascaded,
    linearise_at_hover,
)
from fasjax.controllers import get_controller

G = 9.8


def _fas_poles(K):
    """Closed-loop poles of the FAS chain with feedback row K, by eigenvalues of its
    companion matrix (independent of the baseline's np.roots)."""
    return np.linalg.eigvals(np.asarray(fj.companion(np.asarray(K))))


def test_design_places_the_outer_loops_at_the_fas_dominant_poles():
    cfg = fj.paper_setup()  # printed gains with the compensator
    g = fj.design(cfg)
    gains = design_cascaded(cfg)
    px = sorted(_fas_poles(g.x.K), key=lambda p: -p.real)[:3]   # the pair and -1.60
    pz = sorted(_fas_poles(g.z.K), key=lambda p: -p.real)       # -1.58, -12.6
    outer_x = np.roots([1.0, gains.kd_x, gains.kp_x, gains.ki_x])
    outer_z = np.roots([1.0, gains.kd_z, gains.kp_z, gains.ki_z])
    np.testing.assert_allclose(np.sort_complex(outer_x), np.sort_complex(px), rtol=1e-5)
    np.testing.assert_allclose(np.sort_complex(outer_z),
                               np.sort_complex([pz[0], pz[0], pz[1]]), rtol=1e-4)
    w = 5.0 * max(abs(p) for p in px)
    assert gains.kp_theta == pytest.approx(w * w) and gains.kd_theta == pytest.approx(2 * w)
    pd = design_cascaded(cfg, integral=False)
    np.testing.assert_allclose(np.sort_complex(np.roots([1.0, pd.kd_x, pd.kp_x])),
                               np.sort_complex(px[:2]), rtol=1e-6)


def _hand_matrix(k: CascadedGains) -> np.ndarray:
    """Closed loop about hover, derived by hand: state (x, z, th, x', z', th', ix, iz).

    a_x = -kpx x - kdx x' + kix ix, theta_d = a_x/g, u1 = g + (-kpz z - kdz z' + kiz iz),
    a_x' = -kpx x' - kdx g th - kix x, theta_d' = a_x'/g,
    a_x'' = -kpx g th - kdx g th' - kix x' (feedforward only), theta_d'' = a_x''/g,
    x'' = g th, z'' = u1 - g, th'' = u2, ix' = -x, iz' = -z."""
    A = np.zeros((8, 8))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 2] = G
    A[4, [1, 4, 7]] = [-k.kp_z, -k.kd_z, k.ki_z]
    th_d = np.zeros(8)
    th_d[[0, 3, 6]] = np.array([-k.kp_x, -k.kd_x, k.ki_x]) / G
    th_d1 = np.zeros(8)
    th_d1[[3, 2, 0]] = np.array([-k.kp_x, -k.kd_x * G, -k.ki_x]) / G
    th_d2 = np.zeros(8)
    th_d2[[2, 5, 3]] = np.array([-k.kp_x * G, -k.kd_x * G, -k.ki_x]) / G
    e_th = np.zeros(8)
    e_th[2] = 1.0
    e_thd = np.zeros(8)
    e_thd[5] = 1.0
    A[5] = k.kp_theta * (th_d - e_th) + k.kd_theta * (th_d1 - e_thd)
    if k.feedforward:
        A[5] += th_d2
    A[6, 0] = A[7, 1] = -1.0
    return A


@pytest.mark.parametrize("feedforward", [True, False])
@pytest.mark.parametrize("thrust", ["norm", "vertical"])
def test_linearisation_equals_the_hand_derived_matrix(feedforward, thrust):
    cfg = fj.paper_setup()
    gains = design_cascaded(cfg, feedforward=feedforward, thrust=thrust)
    ctrl = cascaded_controller(cfg, gains)
    lin = linearise_at_hover(ctrl, G, ctrl.hover_state())
    assert lin.residual < 1e-12
    np.testing.assert_allclose(lin.closed, _hand_matrix(gains), atol=1e-9)


def test_with_feedforward_the_linearised_eigenvalues_are_the_designed_poles():
    cfg = fj.paper_setup()
    gains = design_cascaded(cfg)
    ctrl = cascaded_controller(cfg, gains)
    eig = np.linalg.eigvals(linearise_at_hover(ctrl, G, ctrl.hover_state()).closed)
    w = np.sqrt(gains.kp_theta)
    want = np.concatenate([np.roots([1.0, gains.kd_x, gains.kp_x, gains.ki_x]),
                           np.roots([1.0, gains.kd_z, gains.kp_z, gains.ki_z]), [-w, -w]])
    # repeated poles (z: -1.58 twice, inner -w twice) are sensitive: compare at 1e-5 relative
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(want), rtol=1e-5,
                               atol=1e-5)


def test_atan2_derivatives_match_autodiff():
    N = np.array([0.3, -1.2, 0.5])   # value, first, second derivative
    D = np.array([9.1, 0.7, -2.0])
    fn = lambda t: jnp.arctan2(N[0] + N[1] * t + N[2] * t * t / 2,  # noqa: E731
                               D[0] + D[1] * t + D[2] * t * t / 2)
    want = time_derivatives(fn, jnp.asarray(0.0), 2)
    got = atan2_derivatives(*(jnp.asarray(v) for v in (N[0], D[0], N[1], D[1], N[2], D[2])))
    np.testing.assert_allclose(np.asarray(got), np.asarray(want[1:]), rtol=1e-12)


@pytest.mark.parametrize("name", ["cascaded_pid"])
def test_tracks_the_paper_reference_without_disturbance(name):
    """Stated accuracy: from rest at the origin (1 m initial z error), no disturbance, RK4
    at 2 ms in float64: |x - x*|, |z - z*| <= 1e-5 m over [10, 20] s, <= 1e-7 m over
    [15, 20] s."""
    cfg = fj.paper_setup(disturbance=None)
    res = fj.simulate(cfg, np.zeros(6), t_final=20.0, dt=2e-3, save_every=5,
                      controller=get_controller(name, cfg), diagnostics="basic")
    assert not res.failed
    err = np.abs(res.errors)
    assert err[res.time >= 10.0].max() <= 1e-5
    assert err[res.time >= 15.0].max() <= 1e-7
    assert err.max() >= 0.99  # the initial 1 m error really was there


def test_step_under_jit_and_vmap_equals_the_loop():
    cfg = fj.paper_setup()
    ctrl = cascaded_controller(cfg)
    rng = np.random.default_rng(0)
    ys = rng.normal(size=(5, 6)) * np.array([0.5, 0.5, 0.3, 0.5, 0.5, 0.5])
    cs = rng.normal(size=(5, 2)) * 0.1
    ts = rng.uniform(0, 5, size=5)
    refs = np.stack([np.asarray(fj.reference_derivatives(cfg.reference, t)) for t in ts])
    batched = jax.jit(jax.vmap(lambda c, y, t, r: ctrl.step(c, y, t, r)))(cs, ys, ts, refs)
    for i in range(5):
        one = ctrl.step(jnp.asarray(cs[i]), jnp.asarray(ys[i]), jnp.asarray(ts[i]),
                        jnp.asarray(refs[i]))
        np.testing.assert_allclose(batched.u[i], one.u, rtol=1e-12)
        np.testing.assert_allclose(batched.dstate[i], one.dstate, rtol=1e-12)


def test_batch_equals_loop_with_integrator_state():
    cfg = fj.paper_setup()
    ctrl = get_controller("cascaded_pid", cfg)
    x0s = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.2, 1.1, 0.1, 0.5, 0.0, 0.0],
                    [-0.3, 0.7, -0.2, 0.0, 0.3, 0.1]])
    kw = dict(t_final=1.0, dt=2e-3, controller=ctrl, diagnostics="basic")
    batch = fj.simulate_batch(cfg, x0s, **kw, metrics_only=False, save_every=50)
    for i, x0 in enumerate(x0s):
        one = fj.simulate(cfg, x0, **kw, save_every=50)
        for key in ("max_abs_ex", "rms_ez", "peak_u2"):
            assert batch.metrics[key][i] == pytest.approx(one.metrics[key], rel=1e-10)
        np.testing.assert_allclose(batch.trajectories["states"][i], one.states, rtol=1e-10,
                                   atol=1e-12)


def _base(**kw):
    g = dict(kp_x=7.5, kd_x=4.5, kp_z=42.0, kd_z=15.7, kp_theta=70.0, kd_theta=16.7,
             ki_x=4.5, ki_z=31.0)
    g.update(kw)
    return CascadedGains(**g)


@pytest.mark.parametrize("change,hand", [
    (dict(kd_theta=-1.0), lambda k: np.roots([1.0, k.kd_theta, k.kp_theta])),
    (dict(kd_x=-2.0), lambda k: np.roots([1.0, k.kd_x, k.kp_x, k.ki_x])),
    (dict(ki_z=-5.0), lambda k: np.roots([1.0, k.kd_z, k.kp_z, k.ki_z])),
])
def test_unstable_gains_are_rejected_naming_the_eigenvalue(change, hand):
    cfg = fj.paper_setup()
    gains = _base(**change)
    roots = hand(gains)
    worst = roots[np.argmax(roots.real)]
    assert worst.real > 0
    with pytest.raises(ValueError, match="not asymptotically stable") as info:
        cascaded_controller(cfg, gains)
    assert f"{worst.real:.6g}" in str(info.value)


def test_slow_inner_loop_without_feedforward_is_rejected():
    """Each loop alone Hurwitz, but the inner loop slower than the outer one: the coupled
    linearisation (the hand-derived matrix) has an unstable eigenvalue, which is reported."""
    gains = _base(kp_theta=0.5, kd_theta=0.5, feedforward=False)
    eig = np.linalg.eigvals(_hand_matrix(gains))
    worst = eig[np.argmax(eig.real)]
    assert worst.real > 0
    with pytest.raises(ValueError, match=f"{worst.real:.6g}"):
        cascaded_controller(fj.paper_setup(), gains)


def test_sampled_loop_is_checked():
    cfg = fj.paper_setup(control_period=0.02)
    fast = _base(kp_theta=4e4, kd_theta=400.0)  # stable in continuous time
    cascaded_controller(fj.paper_setup(), fast)
    with pytest.raises(ValueError, match="sample-and-hold loop"):
        cascaded_controller(cfg, fast)


@pytest.mark.parametrize("kw,err", [
    (dict(kp_x=float("nan")), ValueError), (dict(kd_z=float("inf")), ValueError),
    (dict(kp_theta="70"), TypeError), (dict(thrust="vectored"), ValueError),
    (dict(integral=False), ValueError), (dict(feedforward=1), TypeError),
])
def test_bad_gain_settings_raise(kw, err):
    with pytest.raises(err):
        _base(**kw)


def test_inner_factor_must_be_positive():
    with pytest.raises(ValueError, match="inner_factor"):
        design_cascaded(fj.paper_setup(), inner_factor=0.0)


def test_downward_demand_reverses_the_thrust_instead_of_flipping():
    """Well above the reference the vertical demand b = g + z*'' - kp_z e_z ... is negative:
    the thrust reverses, u1 = -|(a_x, b)|, with the pitch demand atan(a_x / b) kept within
    +-pi/2 (as the FAS law's u1 = R1/cos(theta) < 0 for R1 < 0)."""
    cfg = fj.paper_setup()
    k = design_cascaded(cfg, integral=False)
    ctrl = cascaded_controller(cfg, k)
    y = jnp.array([0.05, 1.5, 0.0, 0.0, 0.0, 0.0])   # 0.5 m above z* = 1 at t = 0
    ref = fj.reference_derivatives(cfg.reference, 0.0)
    out = ctrl.step((), y, jnp.asarray(0.0), ref)
    ax = 0.0 + k.kp_x * (0.0 - 0.05) + k.kd_x * (1.0 - 0.0)
    b = G - 1.0 + k.kp_z * (1.0 - 1.5)
    assert b < 0 and bool(out.valid)
    assert float(out.u[0]) == pytest.approx(-np.hypot(ax, b), rel=1e-12)
