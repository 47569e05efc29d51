"""Loss terms against hand computations on given metrics."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from tuning import losses

METRICS = {
    "rms_ex": np.array([0.1, 0.3]), "rms_ez": np.array([0.2, 0.0]),
    "rms_ex_tail": np.array([0.01, 0.02]), "rms_ez_tail": np.array([0.03, 0.0]),
    "max_abs_ex": np.array([0.5, 0.7]), "max_abs_ez": np.array([1.0, 0.1]),
    "peak_u1": np.array([40.0, 60.0]), "peak_u2": np.array([75.0, 20.0]),
    "min_thrust": np.array([1.0, -2.45]), "failed": np.array([False, True]),
}
CTX = losses.Context(u_max=(50.0, 50.0), hover_thrust=4.9)


@pytest.mark.parametrize("name,expected", [
    ("ise", [0.01 + 0.04, 0.09]),
    ("tail_ise", [0.0001 + 0.0009, 0.0004]),
    ("max_error", [1.5, 0.8]),
    ("input_excess", [0.25, 0.04]),          # (25/50)^2 ; (10/50)^2
    ("negative_thrust", [0.0, 0.25]),        # (2.45/4.9)^2
    ("failure", [0.0, 1.0]),
])
def test_each_term(name, expected):
    term = losses.get_term(name, 2.0)
    m = {k: jnp.asarray(v) for k, v in METRICS.items()}
    np.testing.assert_allclose(np.asarray(term.fn(m, CTX)), expected, rtol=1e-12)
    assert term.weight == 2.0


def test_combined_mean_and_smooth_max():
    m = {k: jnp.asarray(v) for k, v in METRICS.items()}
    loss = losses.from_weights({"ise": 1.0, "failure": 3.0, "max_error": 0.0})
    per = np.array([0.05, 0.09 + 3.0])
    value, parts = loss(m, CTX)
    assert float(value) == pytest.approx(per.mean(), rel=1e-12)
    assert set(parts) == {"ise", "failure"}  # zero weights are dropped
    assert float(parts["failure"]) == pytest.approx(1.5)
    for T in (10.0, 0.5, 0.01):
        soft = losses.from_weights({"ise": 1.0, "failure": 3.0}, "smooth_max", T)
        v = float(soft(m, CTX)[0])
        assert v == pytest.approx(T * math.log(np.mean(np.exp(per / T))), rel=1e-12)
        assert per.mean() <= v <= per.max()
    assert float(losses.from_weights({"ise": 1.0, "failure": 3.0}, "smooth_max", 1e-3)(
        m, CTX)[0]) == pytest.approx(per.max() - 1e-3 * math.log(2), rel=1e-9)


def test_loss_errors():
    with pytest.raises(ValueError, match="unknown loss term 'ISE'; did you mean 'ise'"):
        losses.get_term("ISE", 1.0)
    with pytest.raises(ValueError, match="at least one term"):
        losses.from_weights({"ise": 0.0})
    with pytest.raises(ValueError, match="appear once"):
        losses.combine([losses.ise(), losses.ise(2.0)])
    with pytest.raises(ValueError, match="temperature must be"):
        losses.combine([losses.ise()], "smooth_max", 0.0)
