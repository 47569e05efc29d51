"""The FAS law: exact linearisation against the matrix exponential, and the model-based
input derivatives against automatic differentiation along the flow."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm

import fasjax as fj
from fasjax._controller import fas_inputs

OFF_REFERENCE = [
    np.array([0.3, 1.5, 1.0, -0.2, 0.4, 0.5]),     # |theta| = 1 rad
    np.array([-0.5, 0.4, -0.9, 0.3, -0.2, -0.4]),
    np.array([0.1, 1.2, 0.3, 0.0, 0.0, 0.0]),
]


def _nominal_errors(cfg, x0):
    """Delta x^(0~3)(0) and Delta z^(0~1)(0) from the nominal model (d = 0) at t = 0."""
    terms = fj.make_controller(cfg).terms(x0, 0.0)
    r = np.asarray(fj.reference_derivatives(cfg.reference, 0.0))
    s, c = np.sin(x0[2]), np.cos(x0[2])
    u1, u1d = float(terms.u1), float(terms.u1_dot)
    ex0 = np.array([x0[0] - r[0, 0], x0[3] - r[0, 1], u1 * s - r[0, 2],
                    u1d * s + u1 * x0[5] * c - r[0, 3]])
    ez0 = np.array([x0[1] - r[1, 0], x0[4] - r[1, 1]])
    return ex0, ez0


def _linear_prediction(K, e0, times):
    Phi = np.asarray(fj.companion(K))
    return np.array([(expm(Phi * t) @ e0)[0] for t in times])


@pytest.mark.parametrize("x0", OFF_REFERENCE, ids=["theta1", "theta-0.9", "theta0.3"])
@pytest.mark.parametrize("robust,eps", [(False, 1e-5), (True, 1e-3)])
def test_corrected_law_gives_exactly_the_designed_linear_error_dynamics(x0, robust, eps):
    cfg = fj.paper_setup(disturbance=None, robust=robust, epsilon=eps)
    res = fj.simulate(cfg, x0, t_final=10.0, dt=5e-4, save_every=20)
    assert not res.failed
    g = fj.design(cfg)
    ex0, ez0 = _nominal_errors(cfg, x0)
    ex_lin = _linear_prediction(g.x.K, ex0, res.time)
    ez_lin = _linear_prediction(g.z.K, ez0, res.time)
    assert np.max(np.abs(res["e_z"] - ez_lin)) <= 1e-9
    assert np.max(np.abs(res["e_x"] - ex_lin)) <= 1e-9
    assert np.max(np.abs(res["theta"])) > 0.2  # the test really leaves the linear regime


def test_eq19_as_printed_measurably_breaks_the_linearisation():
    cfg = fj.paper_setup(disturbance=None, robust=False, eq19="printed")
    x0 = OFF_REFERENCE[0]
    res = fj.simulate(cfg, x0, t_final=10.0, dt=1e-3, save_every=10)
    ex0, _ = _nominal_errors(cfg, x0)
    ex_lin = _linear_prediction(fj.design(cfg).x.K, ex0, res.time)
    assert np.max(np.abs(res["e_x"] - ex_lin)) > 1e-3


def test_printed_and_corrected_agree_when_the_missing_factor_is_harmless():
    """sin(theta) W2 and W2 differ only through theta' != 0 and theta != 0: at hover they
    coincide, a hand-derived check that the printed variant is otherwise the same law."""
    cfg = fj.paper_setup()
    y = np.array([0.2, 0.9, 0.0, 0.1, -0.1, 0.0])
    a = fj.make_controller(cfg)(y, 0.3)
    b = fj.make_controller(cfg.replace(eq19="printed"))(y, 0.3)
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_model_based_input_derivatives_match_autodiff_along_the_nominal_flow():
    """eq. (14) for u1' and eq. (16) for u1'' against d/dt of u1(s(t), t) along the
    closed-loop nominal flow (d = 0), differentiated by JAX."""
    cfg = fj.paper_setup(disturbance=None)
    ctrl = fj.make_controller(cfg)
    y = jnp.array([0.3, 1.4, 0.7, -0.2, 0.3, 0.4])
    t = jnp.asarray(0.6)

    def flow(s, tt):
        u = ctrl(s, tt)
        return fj.plant_rhs(s, u, jnp.zeros(3), cfg.gravity)

    def u1(s, tt):
        return ctrl(s, tt)[0]

    sdot = flow(y, t)
    u1_dot = jax.jvp(u1, (y, t), (sdot, jnp.ones(())))[1]

    def u1_dot_fn(s, tt):
        return jax.jvp(u1, (s, tt), (flow(s, tt), jnp.ones(())))[1]

    u1_ddot = jax.jvp(u1_dot_fn, (y, t), (sdot, jnp.ones(())))[1]
    terms = ctrl.terms(y, t)
    assert float(terms.u1_dot) == pytest.approx(float(u1_dot), rel=1e-10)
    s, c = jnp.sin(y[2]), jnp.cos(y[2])
    W1, W2 = fj._controller.u1_ddot_drift_eq15(terms.R1, terms.R1_dot, terms.R1_ddot, s, c,
                                              y[5])
    u1dd = fj._controller.u1_ddot_eq16(W1, W2, terms.R1, s, c, terms.u2)
    assert float(u1dd) == pytest.approx(float(u1_ddot), rel=1e-9)


def test_controller_accepts_numpy_and_works_under_jit_vmap_grad():
    cfg = fj.paper_setup()
    ctrl = fj.make_controller(cfg)
    y = np.array([0.1, 0.9, 0.05, 0.0, 0.0, 0.0])
    u = ctrl(y, 0.2)
    assert isinstance(u, np.ndarray) and u.shape == (2,)
    batch = jnp.stack([jnp.asarray(y)] * 3)
    ub = jax.jit(jax.vmap(ctrl, in_axes=(0, None)))(batch, jnp.asarray(0.2))
    np.testing.assert_allclose(ub, np.stack([u] * 3), rtol=1e-12)
    g = jax.grad(lambda s: ctrl(s, jnp.asarray(0.2))[1])(jnp.asarray(y))
    assert np.all(np.isfinite(g))


def test_hover_on_reference_gives_hover_thrust():
    """At a point on the reference with the nominal derivatives matched, u1 = g + z*'' and
    the errors vanish (hand-derived from eqs. 6-7)."""
    cfg = fj.paper_setup(reference=fj.Setpoint(start=(0.0, 1.0), end=(0.0, 1.0)))
    u = fj.make_controller(cfg)(np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]), 0.0)
    np.testing.assert_allclose(u, [cfg.gravity, 0.0], atol=1e-12)


def _law_case(seed, theta):
    rng = np.random.default_rng(seed)
    y = rng.normal(0.0, 0.5, 6)
    y[1] += 1.0
    y[2] = theta
    ref = rng.normal(0.0, 1.0, (2, 5))
    Kx = np.array([6.0, 11.0, 6.0, 1.0]) * rng.uniform(0.5, 2.0, 4)
    Kz = np.array([2.0, 3.0]) * rng.uniform(0.5, 2.0, 2)
    return [jnp.asarray(a) for a in (y, ref, Kx, Kz, 9.8 + rng.normal(0.0, 0.1))]


@pytest.mark.parametrize("theta,cos_min", [(0.3, 0.0), (-1.2, 0.0), (1.0, 0.6)],
                         ids=["theta0.3", "theta-1.2", "singular-cos"])
def test_hand_written_adjoint_of_the_law_matches_autodiff_and_central_differences(
        theta, cos_min):
    """fas_inputs' hand-written reverse mode (what adjoint="stages" differentiates) against
    JAX's reverse mode of fas_law and against central differences, with respect to the
    state, reference, gains and g, in the stacked and the tuple forms; cos_min = 0.6 > cos(1)
    exercises the singular branch (law flagged invalid, safe denominator)."""
    with jax.enable_x64(True):
        args = _law_case(7, theta)
        lam = jnp.asarray([0.7, -1.3])

        def by_law(*a):
            t = fj.fas_law(*a, cos_min=cos_min)
            return lam[0] * t.u1 + lam[1] * t.u2

        def by_hand(*a):
            u1, u2 = fas_inputs(*a, cos_min, 0.0)
            return lam[0] * u1 + lam[1] * u2

        assert float(by_hand(*args)) == pytest.approx(float(by_law(*args)), rel=1e-14)
        auto = jax.grad(by_law, argnums=range(5))(*args)
        hand = jax.grad(by_hand, argnums=range(5))(*args)
        for a, h in zip(auto, hand, strict=True):
            np.testing.assert_allclose(h, a, rtol=1e-11, atol=1e-11)
        # tuple forms: the state's six rows and the gains as scalars
        rows = [tuple(args[0][i] for i in range(6)), args[1],
                tuple(args[2][i] for i in range(4)), tuple(args[3][i] for i in range(2)),
                args[4]]
        hand_rows = jax.grad(by_hand, argnums=range(5))(*rows)
        for a, h in zip(auto, hand_rows, strict=True):
            np.testing.assert_allclose(jnp.stack(h) if isinstance(h, tuple) else h, a,
                                       rtol=1e-11, atol=1e-11)
        # central differences along random directions of every argument
        rng = np.random.default_rng(3)
        dirs = [jnp.asarray(rng.normal(0.0, 1.0, np.shape(a))) for a in args]
        h = 1e-6
        plus = by_law(*[a + h * d for a, d in zip(args, dirs, strict=True)])
        minus = by_law(*[a - h * d for a, d in zip(args, dirs, strict=True)])
        fd = float(plus - minus) / (2 * h)
        ad = sum(float(jnp.sum(g * d)) for g, d in zip(hand, dirs, strict=True))
        assert ad == pytest.approx(fd, rel=1e-7, abs=1e-9)
        valid = fj.fas_law(*args, cos_min=cos_min).valid
        assert bool(valid) == (cos_min == 0.0)
