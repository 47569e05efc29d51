"""Gradients of a rollout loss with respect to the poles and eps against central finite
differences (float64), in reverse and forward mode."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fasjax as fj

CFG = fj.paper_setup(epsilon=1e-3)
X0S = np.array([[0.1, 0.8, 0.1, 0.9, 0.1, 0.0], [-0.1, 1.1, -0.05, 1.1, 0.0, 0.1]])


def _loss(params, control_every=0):
    x_poles, z_poles, log_eps = params[:4], params[4:6], params[6]
    g = fj.design_gains(x_poles, z_poles, mu=CFG.mu, epsilon=jnp.exp(log_eps),
                        rho=jnp.asarray(CFG.rho))
    shared = fj.make_shared(CFG, 2e-3, gains=g, dtype=np.float64)
    scen = fj.make_scenarios(CFG, X0S, dtype=np.float64)
    opts = fj.Options(n_steps=750, control_every=control_every, diagnostics="basic", block=2)
    m, _ = fj.rollout(shared, scen, opts)
    return jnp.mean(m["rms_ex"] ** 2 + m["rms_ez"] ** 2 + 1e-4 * m["peak_u1"])


P0 = jnp.concatenate([jnp.asarray(CFG.x_poles), jnp.asarray(CFG.z_poles),
                      jnp.log(jnp.asarray([CFG.epsilon]))])


def _central_differences(f, p, h=1e-6):
    out = []
    for i in range(p.shape[0]):
        e = jnp.zeros_like(p).at[i].set(h)
        out.append((f(p + e) - f(p - e)) / (2 * h))
    return np.asarray(out)


@pytest.mark.parametrize("control_every", [0, 2])
def test_reverse_and_forward_gradients_match_central_differences(control_every):
    def f(p):
        return _loss(p, control_every)

    g_rev = np.asarray(jax.grad(f)(P0))
    g_fwd = np.asarray(jax.jacfwd(f)(P0))
    fd = _central_differences(f, P0)
    np.testing.assert_allclose(g_rev, fd, rtol=2e-5, atol=1e-9)
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(fd) > 0)  # every parameter really matters
