"""Lemma 2, Condition 1, P and the compensator gain against independent computations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

import fasjax as fj


def test_lemma2_reproduces_printed_gains_for_the_eigenvalues_one_tenth_of_F():
    g = fj.design(fj.paper_setup(gains="printed"))
    np.testing.assert_allclose(g.x.A, [7.5, 19.25, 17.75, 7.0], rtol=1e-12)
    np.testing.assert_allclose(g.z.A, [1.5, 2.5], rtol=1e-12)


def test_lemma2_for_F_as_stated_gives_the_large_gains():
    g = fj.design(fj.paper_setup(gains="stated"))
    np.testing.assert_allclose(g.x.A, [75000.0, 19250.0, 1775.0, 70.0], rtol=1e-10)
    np.testing.assert_allclose(g.z.A, [150.0, 25.0], rtol=1e-12)


def test_printed_Z1_with_three_entries_is_rejected():
    with pytest.raises(ValueError, match="x_Z must hold 4"):
        fj.paper_setup(x_Z=(1, 1, 1))


distinct_poles = st.lists(st.floats(-30.0, -0.6), min_size=4, max_size=4).filter(
    lambda p: min(abs(a - b) for i, a in enumerate(p) for b in p[i + 1:]) > 0.05)


@settings(max_examples=25, deadline=None)
@given(poles=distinct_poles, z=st.lists(st.floats(0.2, 3.0), min_size=4, max_size=4))
def test_lemma2_equals_characteristic_polynomial_for_single_input(poles, z):
    """For r = 1, A = -Z F^n V^-1 is the characteristic polynomial whatever Z (det V != 0)."""
    a = np.asarray(fj.lemma2_gains(np.asarray(z), np.diag(poles)))
    expected = np.poly(poles)[::-1][:-1]  # numpy, lowest order first
    np.testing.assert_allclose(a, expected, rtol=1e-7)
    np.testing.assert_allclose(np.asarray(fj.characteristic_coefficients(np.asarray(poles))),
                               expected, rtol=1e-10)


def test_companion_has_the_designed_eigenvalues_and_lemma2_factorisation():
    poles = np.array([-1.0, -1.5, -2.0, -2.5])
    A = np.asarray(fj.lemma2_gains(np.ones(4), np.diag(poles)))
    Phi = np.asarray(fj.companion(A))
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(Phi).real), np.sort(poles), rtol=1e-10)
    V = np.asarray(fj.lemma2_V(np.ones(4), np.diag(poles)))
    np.testing.assert_allclose(Phi, V @ np.diag(poles) @ np.linalg.inv(V), atol=1e-10)


def test_complex_pole_pair_gives_real_gains():
    poles = np.array([-2 + 1j, -2 - 1j, -3.0, -4.0])
    A = np.asarray(fj.lemma2_gains(np.ones(4, complex), np.diag(poles)))
    np.testing.assert_allclose(A, np.real(np.poly(poles)[::-1][:-1]), rtol=1e-10)
    cfg = fj.paper_setup(x_poles=(-2 + 1j, -2 - 1j, -3, -4))
    np.testing.assert_allclose(fj.design(cfg).x.A, A, rtol=1e-10)


@pytest.mark.parametrize("mu", [0.2, 1.0, 1.9])
@pytest.mark.parametrize("gains", ["printed", "stated"])
def test_lyapunov_P_solves_the_equation_and_satisfies_eq28(mu, gains):
    cfg = fj.paper_setup(gains=gains, mu=mu)
    g = fj.design(cfg)
    for ch in (g.x, g.z):
        Phi = np.asarray(fj.companion(ch.A))
        n = Phi.shape[0]
        M = Phi + 0.5 * mu * np.eye(n)
        P_ref = scipy.linalg.solve_continuous_lyapunov(M.T, -np.eye(n))
        np.testing.assert_allclose(ch.P, P_ref, rtol=1e-7, atol=1e-12 * np.abs(P_ref).max())
        assert np.all(np.linalg.eigvalsh(ch.P) > 0)
        lhs = Phi.T @ ch.P + ch.P @ Phi + mu * ch.P  # must be <= 0 (eq. 28)
        assert np.max(np.linalg.eigvalsh(0.5 * (lhs + lhs.T))) < 0


@pytest.mark.parametrize("mu", [0.5, 1.99])
def test_eigvec_P_satisfies_eq28_up_to_twice_the_slowest_pole(mu):
    g = fj.design(fj.paper_setup(p_method="eigvec", mu=mu))
    for ch in (g.x, g.z):
        Phi = np.asarray(fj.companion(ch.A))
        V = np.vander(np.asarray(ch.poles), increasing=True).T  # columns (1, l, l^2, ...)
        np.testing.assert_allclose(ch.P, np.linalg.inv(V).T @ np.linalg.inv(V), rtol=1e-10)
        lhs = Phi.T @ ch.P + ch.P @ Phi + mu * ch.P
        assert np.max(np.linalg.eigvalsh(0.5 * (lhs + lhs.T))) <= 1e-10 * np.abs(ch.P).max()


def test_compensator_gain_is_rho_squared_over_four_eps_times_last_column():
    cfg = fj.paper_setup()
    g = fj.design(cfg)
    P = g.z.P
    np.testing.assert_allclose(g.z.K - g.z.A, (0.02**2 / (4 * 1e-5)) * P[:, -1], rtol=1e-12)
    np.testing.assert_allclose(g.x.K - g.x.A, (0.2**2 / (4 * 1e-5)) * g.x.P[:, -1], rtol=1e-12)
    g_off = fj.design(cfg.replace(robust=False))
    np.testing.assert_array_equal(g_off.x.K, g_off.x.A)


def test_theorem1_bound_is_eps_over_mu():
    g = fj.design(fj.paper_setup(mu=0.5, epsilon=1e-4))
    assert float(g.bound) == pytest.approx(1e-4 / 0.5)


def test_design_is_differentiable_in_poles_mu_and_eps():
    def k_sum(p, mu, eps):
        g = fj.design_gains(p, jnp.array([-1.0, -1.5]), mu=mu, epsilon=eps,
                            rho=jnp.array([0.2, 0.02]))
        return jnp.sum(g.x.K)

    p = jnp.array([-1.0, -1.5, -2.0, -2.5])
    grads = jax.grad(k_sum, argnums=(0, 1, 2))(p, 1.0, 1e-5)
    h = 1e-6
    for i in range(4):
        e = jnp.zeros(4).at[i].set(h)
        fd = (k_sum(p + e, 1.0, 1e-5) - k_sum(p - e, 1.0, 1e-5)) / (2 * h)
        assert float(grads[0][i]) == pytest.approx(float(fd), rel=1e-6)
    fd_mu = (k_sum(p, 1.0 + h, 1e-5) - k_sum(p, 1.0 - h, 1e-5)) / (2 * h)
    assert float(grads[1]) == pytest.approx(float(fd_mu), rel=1e-6)
    fd_eps = (k_sum(p, 1.0, 1e-5 * (1 + 1e-6)) - k_sum(p, 1.0, 1e-5 * (1 - 1e-6))) / 2e-11
    assert float(grads[2]) == pytest.approx(float(fd_eps), rel=1e-5)
