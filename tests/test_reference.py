"""Reference trajectories: exact derivatives by autodiff against hand-derived ones."""

import jax.numpy as jnp
import numpy as np
import pytest

import fasjax as fj


@pytest.mark.parametrize("t", [0.0, 0.7, 3.1, 12.0])
def test_paper_reference_derivatives_are_those_of_sin_and_cos(t):
    r = np.asarray(fj.reference_derivatives(fj.PaperReference(), t))
    np.testing.assert_allclose(r[0], [np.sin(t), np.cos(t), -np.sin(t), -np.cos(t), np.sin(t)],
                               atol=1e-14)
    np.testing.assert_allclose(r[1], [np.cos(t), -np.sin(t), -np.cos(t), np.sin(t), np.cos(t)],
                               atol=1e-14)


def test_figure_eight_derivatives_match_the_closed_form():
    ref = fj.FigureEight(amplitude_x=1.2, amplitude_z=0.6, frequency=0.8, center=(0.5, 1.0))
    t, w = 1.3, 0.8
    r = np.asarray(fj.reference_derivatives(ref, t))
    # z = cz + (b/2) sin(2wt): k-th derivative (b/2)(2w)^k sin(2wt + k pi/2)
    for k in range(5):
        assert r[0, k] == pytest.approx(1.2 * w**k * np.sin(w * t + k * np.pi / 2)
                                        + (0.5 if k == 0 else 0), abs=1e-12)
        assert r[1, k] == pytest.approx(0.3 * (2 * w)**k * np.sin(2 * w * t + k * np.pi / 2)
                                        + (1.0 if k == 0 else 0), abs=1e-12)


def test_setpoint_is_c4_and_reaches_its_target():
    ref = fj.Setpoint(start=(0.0, 0.0), end=(2.0, -1.0), t_start=1.0, duration=2.0)
    for t in (1.0, 3.0):  # both ends of the transition: derivatives 1..4 vanish on both sides
        for side in (t - 1e-9, t + 1e-9):
            r = np.asarray(fj.reference_derivatives(ref, side))
            np.testing.assert_allclose(r[:, 1:], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ref(jnp.asarray(5.0))), [2.0, -1.0])
    np.testing.assert_allclose(np.asarray(ref(jnp.asarray(2.0))), [1.0, -0.5], atol=1e-12)
    # mid-transition velocity: smoothstep'(1/2) = 315/128 per unit of tau
    r = np.asarray(fj.reference_derivatives(ref, 2.0))
    np.testing.assert_allclose(r[:, 1], np.array([2.0, -1.0]) * (315 / 128) / 2.0, rtol=1e-12)


def _my_reference(t):
    return jnp.stack([0.5 * t**2, jnp.exp(-t)])


def test_callable_reference_is_differentiated_exactly():
    r = np.asarray(fj.reference_derivatives(fj.CallableReference(_my_reference), 0.4))
    np.testing.assert_allclose(r[0], [0.08, 0.4, 1.0, 0.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(r[1], np.exp(-0.4) * np.array([1, -1, 1, -1, 1]), rtol=1e-13)
