"""The controller interface: controllers with their own state, singular laws, results API."""

import jax.numpy as jnp
import matplotlib
import numpy as np
import pytest

import fasjax as fj

matplotlib.use("Agg")

A = 0.6  # m/s^3, the ramp rate of the toy controller's state


@fj._pytree.pytree_dataclass
class RampThrust:
    """A toy stateful controller: state c with c' = A, u1 = g + c, u2 = 0. From rest at
    theta = 0 the vertical motion is z'' = c(t) = A t, so z(t) = z0 + A t^3 / 6 exactly."""

    gravity: float = 9.8

    def init(self, y0, t0):
        return {"c": jnp.zeros((), y0.dtype)}

    def step(self, cstate, y, t, ref):
        u = jnp.stack([self.gravity + cstate["c"], jnp.zeros((), y.dtype)])
        return fj.ControlOutput(u, {"c": jnp.full((), A, y.dtype)}, jnp.ones((), bool))


def test_controller_state_is_integrated_with_the_plant():
    cfg = fj.paper_setup(disturbance=None)
    res = fj.simulate(cfg, np.zeros(6), t_final=2.0, dt=1e-2, controller=RampThrust())
    np.testing.assert_allclose(res["z"], A * res.time**3 / 6, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(res["u1"], 9.8 + A * res.time, rtol=1e-12)


def test_controller_state_is_euler_updated_at_the_control_period():
    """Sampled: c_j = A j T is held over [jT, (j+1)T); z'' = c_j piecewise constant."""
    T = 0.1
    cfg = fj.paper_setup(disturbance=None, control_period=T)
    res = fj.simulate(cfg, np.zeros(6), t_final=1.0, dt=1e-2, controller=RampThrust())
    z, v = 0.0, 0.0
    for j in range(10):
        c = A * j * T
        z, v = z + v * T + 0.5 * c * T**2, v + c * T
    assert res["z"][-1] == pytest.approx(z, rel=1e-12)
    np.testing.assert_allclose(res["u1"][:10], 9.8, rtol=1e-12)
    np.testing.assert_allclose(res["u1"][10:20], 9.8 + A * T, rtol=1e-12)


def _free_fall(t):
    return jnp.stack([jnp.zeros_like(t), -4.9 * t * t])


def test_singular_law_R1_zero_is_flagged_not_nan():
    """A reference in free fall (z*'' = -g) started on it gives R1 = 0 at t = 0 (eq. 7): the
    law (eq. 18 divides by R1) is singular, and the trajectory is marked failed at once."""
    cfg = fj.paper_setup(disturbance=None, reference=fj.CallableReference(_free_fall))
    res = fj.simulate(cfg, np.zeros(6), t_final=0.1, dt=1e-3)
    assert res.failed and res.metrics["t_fail"] == pytest.approx(1e-3)
    assert np.all(np.isfinite(res.states)) and np.all(np.isfinite(res.inputs))


def test_results_api_and_plot():
    cfg = fj.paper_setup()
    res = fj.simulate(cfg, np.zeros(6), t_final=1.0, dt=1e-3, save_every=10)
    assert res.time.shape == (101,) and res.states.shape == (101, 6)
    assert res.inputs.shape == (101, 2) and res.reference.shape == (101, 2)
    np.testing.assert_allclose(res.reference[:, 0], np.sin(res.time), atol=1e-6)
    np.testing.assert_allclose(res["f1"] + res["f2"], cfg.mass * res["u1"], rtol=1e-6)
    fig = res.plot(("x", "z", "u2"))
    assert isinstance(fig, matplotlib.figure.Figure) and len(fig.axes) == 3
    assert fig.axes[0].get_ylabel() == "x [m]"
    with pytest.raises(KeyError, match="available"):
        res["nope"]
    assert set(res.metrics) <= set(fj.METRIC_DOCS)
