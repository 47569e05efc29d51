"""``Options(adjoint="stages")``: the hand-structured discrete adjoint of RK4 against JAX's own
reverse mode through checkpointed chunks and against central finite differences (float64)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fasjax as fj
from fasjax.baselines import eso_fas_controller

CFG = fj.paper_setup(epsilon=1e-3)
X0S = np.array([[0.1, 0.8, 0.1, 0.9, 0.1, 0.0], [-0.1, 1.1, -0.05, 1.1, 0.0, 0.1],
                [0.05, 0.9, 0.0, 1.0, -0.1, 0.05]])
RNG = np.random.default_rng(3)
AMP = RNG.uniform(0.0, 0.05, (3, 3))
DIST = fj.Sinusoid(amplitude=AMP, frequency=RNG.uniform(0.5, 3.0, (3, 3)),
                   phase=RNG.uniform(0.0, 6.0, (3, 3)), bias=RNG.uniform(-0.02, 0.02, (3, 3)))
PLANTS = fj.PlantParams(mass=np.array([1.0, 1.08, 0.93]), inertia=np.array([1.0, 0.9, 1.1]),
                        gravity=np.full(3, 9.81))
ESO = eso_fas_controller(CFG, derivatives="u1", bandwidth=50.0, derivative_bandwidth=100.0)
P0 = jnp.concatenate([jnp.asarray(CFG.x_poles), jnp.asarray(CFG.z_poles),
                      jnp.log(jnp.asarray([CFG.epsilon]))])


def _loss(p, adjoint, *, amp=AMP, dt=2e-3, ref_amp=1.0, diagnostics="basic", x0s=X0S,
          eso=False, n_steps=500):
    g = fj.design_gains(p[:4], p[4:6], mu=CFG.mu, epsilon=jnp.exp(p[6]),
                        rho=jnp.asarray(CFG.rho))
    controller = None
    if eso:  # the ESO-based FAS baseline: carries its own state, takes the state stacked
        controller = ESO
    shared = fj.make_shared(CFG, dt, gains=g, controller=controller, dtype=np.float64)
    shared = dataclasses.replace(shared, reference=fj.PaperReference(amplitude_x=ref_amp))
    scen = fj.make_scenarios(CFG, x0s, dataclasses.replace(DIST, amplitude=amp), plants=PLANTS,
                             dtype=np.float64)
    opts = fj.Options(n_steps=n_steps, diagnostics=diagnostics, block=2, adjoint=adjoint)
    m, _ = fj.rollout(shared, scen, opts)
    out = m["rms_ex"] ** 2 + m["rms_ez"] ** 2 + 1e-2 * m["max_abs_ez"] + 1e-4 * m["peak_u1"]
    if diagnostics != "basic":
        out = out + 1e-3 * m["V_x_max"]
    return jnp.mean(out)


def _central(f, p, h=1e-6):
    p = jnp.asarray(p, jnp.float64)
    flat = p.reshape(-1)
    out = [(f((flat.at[i].add(h)).reshape(p.shape)) - f((flat.at[i].add(-h)).reshape(p.shape)))
           / (2 * h) for i in range(flat.shape[0])]
    return np.asarray(out).reshape(p.shape)


@pytest.mark.parametrize("diagnostics", ["basic", "lyapunov"])
def test_stages_gradient_matches_checkpoint_and_central_differences(diagnostics):
    """Poles and log eps, per-trajectory disturbances and plant mismatch, metrics of several
    kinds (RMS, maxima, peak input; V_x along the true derivatives with "lyapunov")."""
    def f(p, adjoint):
        return _loss(p, adjoint, diagnostics=diagnostics)

    g_stages = np.asarray(jax.grad(lambda p: f(p, "stages"))(P0))
    g_ckpt = np.asarray(jax.grad(lambda p: f(p, "checkpoint"))(P0))
    np.testing.assert_allclose(g_stages, g_ckpt, rtol=1e-9, atol=1e-13)
    fd = _central(lambda p: f(p, "checkpoint"), P0)
    np.testing.assert_allclose(g_stages, fd, rtol=3e-5, atol=1e-9)
    assert np.all(np.abs(fd) > 0)
    # the forward value is the default rollout's
    np.testing.assert_allclose(f(P0, "stages"), f(P0, "checkpoint"), rtol=1e-12)


def test_stages_gradient_reaches_scenarios_reference_and_step():
    """Cotangents of a per-trajectory leaf (disturbance amplitudes), of a reference parameter
    (through the reference table) and of the step h (through time and RK4's weights)."""
    def f(amp, ref_amp, dt, adjoint):
        return _loss(P0, adjoint, amp=amp, ref_amp=ref_amp, dt=dt)

    # one program per adjoint for the three cotangents, one forward program for the differences
    point = (jnp.asarray(AMP), jnp.float64(1.0), jnp.float64(2e-3))
    g_stages = jax.grad(lambda *a: f(*a, "stages"), argnums=(0, 1, 2))(*point)
    g_ckpt = jax.grad(lambda *a: f(*a, "checkpoint"), argnums=(0, 1, 2))(*point)
    forward = jax.jit(lambda *a: f(*a, "checkpoint"))
    np.testing.assert_allclose(g_stages[0], g_ckpt[0], rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(g_stages[0], _central(lambda a: forward(a, *point[1:]), AMP),
                               rtol=3e-5, atol=1e-9)
    for i, name in ((1, "ref_amp"), (2, "dt")):
        g = g_stages[i]
        np.testing.assert_allclose(g, g_ckpt[i], rtol=1e-9, err_msg=name)
        x0 = float(point[i])
        h = 1e-6 * x0

        def at(v, i=i):
            return forward(*(jnp.float64(v) if k == i else a for k, a in enumerate(point)))

        fd = (at(x0 + h) - at(x0 - h)) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=1e-4, err_msg=name)


def test_stages_gradient_with_a_failing_trajectory_and_a_stateful_controller():
    """A trajectory that fails mid-rollout (frozen from then on) and a controller that carries
    its own state (the ESO-based FAS baseline, which takes the state stacked)."""
    x0s = X0S.copy()
    x0s[2] = [2.0, -1.0, 0.5, 0.0, 0.0, 0.0]  # far off under the stated (x10) gains
    p_stated = P0.at[:6].multiply(10.0)
    g = fj.design_gains(p_stated[:4], p_stated[4:6], mu=CFG.mu, epsilon=CFG.epsilon,
                        rho=jnp.asarray(CFG.rho))
    m, _ = fj.rollout(fj.make_shared(CFG, 2e-3, gains=g, dtype=np.float64),
                      fj.make_scenarios(CFG, x0s, dtype=np.float64),
                      fj.Options(n_steps=500, diagnostics="basic", block=2))
    assert bool(m["failed"][2]) and not bool(m["failed"][0])  # one fails, one survives
    g_s = jax.grad(lambda p: _loss(p, "stages", x0s=x0s))(p_stated)
    g_c = jax.grad(lambda p: _loss(p, "checkpoint", x0s=x0s))(p_stated)
    assert np.all(np.isfinite(np.asarray(g_s)))
    np.testing.assert_allclose(g_s, g_c, rtol=1e-9, atol=1e-13)

    amp = jnp.asarray(AMP)
    gs = jax.grad(lambda a: _loss(P0, "stages", amp=a, eso=True, n_steps=250))(amp)
    gc = jax.grad(lambda a: _loss(P0, "checkpoint", amp=a, eso=True, n_steps=250))(amp)
    np.testing.assert_allclose(gs, gc, rtol=1e-9, atol=1e-13)
    assert np.all(np.abs(np.asarray(gc)) > 0)


@pytest.mark.parametrize("bad, message", [
    (dict(adjoint="manual"), "adjoint must be one of"),
    (dict(adjoint="stages", control_every=2), "control_every"),
    (dict(adjoint="stages", save_every=10), "save_every"),
])
def test_stages_options_are_checked_before_compilation(bad, message):
    shared = fj.make_shared(CFG, 2e-3, dtype=np.float64)
    scen = fj.make_scenarios(CFG, X0S, dtype=np.float64)
    with pytest.raises(ValueError, match=message):
        fj.rollout(shared, scen, fj.Options(n_steps=100, block=2, **bad))
