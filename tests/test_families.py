"""Scenario families: hand-derived values and reproducible draws."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fasjax as fj


def test_step_and_gust_have_their_defining_shape():
    step = fj.Step(onset=np.array([1.0, 2.0, 3.0]), size=np.array([0.1, -0.2, 0.3]))
    np.testing.assert_allclose(step(jnp.asarray(2.5)), [0.1, -0.2, 0.0])
    gust = fj.Gust(onset=np.full(3, 1.0), duration=np.full(3, 2.0), size=np.array([1., 2, 3]))
    np.testing.assert_allclose(gust(jnp.asarray(2.0)), [1.0, 2.0, 3.0])  # peak mid-gust
    np.testing.assert_allclose(gust(jnp.asarray(1.5)), 0.5 * np.array([1.0, 2, 3]), atol=1e-12)
    np.testing.assert_allclose(gust(jnp.asarray(3.5)), 0.0)


def test_band_limited_has_the_requested_rms_and_band():
    d = fj.families.sample_band_limited(jax.random.PRNGKey(3), 2, rms=[0.02, 0.04, 0.01],
                                        cutoff=3.0, components=16)
    assert np.all(d.frequency > 0) and np.all(d.frequency <= 3.0)
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a[0]), d)
    t = jnp.linspace(0.0, 4000.0, 400001)
    values = np.asarray(jax.vmap(one)(t))
    # analytic RMS of a sum of sinusoids with distinct frequencies: sqrt(sum a^2 / 2)
    np.testing.assert_allclose(np.sqrt(np.mean(values**2, axis=0)), [0.02, 0.04, 0.01],
                               rtol=0.05)


def test_samplers_are_reproducible_and_within_range():
    k = jax.random.PRNGKey(7)
    a = fj.families.sample_sinusoids(k, 50, amplitude=(0.01, 0.03), frequency=(1.0, 2.0))
    b = fj.families.sample_sinusoids(k, 50, amplitude=(0.01, 0.03), frequency=(1.0, 2.0))
    np.testing.assert_array_equal(a.amplitude, b.amplitude)
    assert a.amplitude.shape == (50, 3)
    assert a.amplitude.min() >= 0.01 and a.amplitude.max() <= 0.03
    c = fj.families.sample_sinusoids(jax.random.PRNGKey(8), 50)
    assert not np.allclose(a.phase, c.phase)
    p = fj.families.sample_plants(k, 20, mass=(0.8, 1.2))
    assert p.mass.shape == (20,) and 0.8 <= p.mass.min() and p.mass.max() <= 1.2
    np.testing.assert_allclose(p.inertia, 0.01)


def test_sensor_noise_is_held_over_a_period_and_has_its_sigma():
    noise = fj.families.sample_sensor_noise(jax.random.PRNGKey(0), 1, [0.1] * 6, period=0.01)
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a[0]), noise)
    s = jnp.zeros(6)
    y1 = one.measure(s, jnp.asarray(0.020))
    y2 = one.measure(s, jnp.asarray(0.0295))
    y3 = one.measure(s, jnp.asarray(0.030))
    np.testing.assert_array_equal(y1, y2)
    assert not np.allclose(y1, y3)
    draws = np.asarray(jax.vmap(lambda t: one.measure(s, t))(jnp.arange(4000.0) * 0.01))
    assert np.std(draws) == pytest.approx(0.1, rel=0.05)


def test_a_sweep_over_mixed_families_runs_and_flags_per_trajectory():
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    n = 6
    dist = fj.SumOf((fj.families.sample_gusts(k[0], n), fj.families.sample_steps(k[1], n),
                     fj.families.sample_band_limited(k[2], n)))
    x0 = fj.families.perturb_states(k[3], n, [0.0, 1.0, 0.0, 1.0, 0.0, 0.0], [0.05] * 6)
    out = fj.simulate_batch(fj.paper_setup(), x0, dist, t_final=1.0, dt=1e-3)
    assert out.metrics["max_abs_ex"].shape == (n,)
    assert np.all(np.isfinite(out.metrics["max_abs_ex"]))
