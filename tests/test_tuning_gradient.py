"""The tuning gradient against central finite differences of the loss (float64 rollouts)."""

import jax
import numpy as np
import pytest

from tuning import build_problem, spec_from_dict


def _spec(params=None):
    return spec_from_dict({
        "params": dict(params or {}, epsilon=1e-5),
        "simulation": {"t_final": 0.4, "dt": 0.004, "control_period": 0.004,
                       "precision": "float64"},
        "train": {"batch": 3, "seed": 5}, "scenarios": {"on_reference": 0.0},
        "loss": {"weights": {"ise": 1.0, "input_excess": 1.0, "max_error": 0.1}}})


def _central_differences(f, theta, h=1e-5):
    cols = []
    for i in range(theta.size):
        e = np.zeros_like(theta)
        e[i] = h
        cols.append((np.asarray(f(theta + e)) - np.asarray(f(theta - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_gradient_matches_central_differences_in_every_mode():
    prob = build_problem(_spec())
    theta = prob.theta0 + np.linspace(-0.1, 0.1, prob.theta0.size)
    fd = _central_differences(lambda th: prob.value(th)[0], theta)
    for mode in ("forward_K", "forward", "reverse"):
        value, grad, parts = prob.value_and_grad(theta, mode)
        assert value == pytest.approx(prob.value(theta)[0], rel=1e-12)
        assert parts["input_excess"] > 0  # the penalty is active: its gradient is checked too
        np.testing.assert_allclose(grad, fd, rtol=2e-6, atol=1e-9 * np.max(np.abs(fd)),
                                   err_msg=mode)


def test_gain_jacobian_with_complex_pairs_matches_central_differences():
    # forward_K chains dloss/dK with dK/dtheta; here dK/dtheta through complex eigenvalues
    prob = build_problem(_spec({"x_poles": [[-1.5, 1.0], [-1.5, -1.0], [-3.0, 0.5],
                                            [-3.0, -0.5]], "x_form": "complex",
                                "z_poles": ["-2+1j", "-2-1j"], "z_form": "complex"}))
    theta = prob.theta0 + np.linspace(-0.3, 0.3, prob.theta0.size)
    with jax.enable_x64(True):
        k_of = jax.jit(prob.feedback_gains)
        jac = np.asarray(jax.jit(jax.jacfwd(prob.feedback_gains))(theta))
        fd = _central_differences(k_of, theta, h=1e-6)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))
