"""The sensor-noise generator: its parts against independent NumPy computations, the moments,
correlations and distribution of its normals against their exact values, and the noise the
controller sees in a rollout (held over each period, fresh at each boundary).

Statistical checks use fixed keys, so they pass or fail reproducibly; each bound is the one
a true N(0, 1) generator exceeds with probability about 1e-6 (|z| > 4.9 for a statistic whose
null distribution is normal, a p-value above 1e-6 otherwise).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import fasjax as fj
from fasjax._pytree import pytree_dataclass
from fasjax._sensor import (
    _neg_two_log_unit,
    box_muller,
    counter_words,
    mix32,
    standard_normals,
    stream_keys,
)

Z = 4.9  # two-sided normal quantile of probability ~1e-6
N_TRAJ, N_PER = 4000, 50  # 4000 streams x 50 periods x 6 channels = 1.2e6 normals


def _np_mix32(x: np.ndarray) -> np.ndarray:
    """lowbias32 in NumPy uint32 arithmetic (wrapping products)."""
    x = x.astype(np.uint64)
    m = np.uint64(0xFFFFFFFF)
    x ^= x >> np.uint64(16)
    x = (x * np.uint64(0x7FEB352D)) & m
    x ^= x >> np.uint64(15)
    x = (x * np.uint64(0x846CA68B)) & m
    x ^= x >> np.uint64(16)
    return x.astype(np.uint32)


@pytest.fixture(scope="module")
def normals() -> np.ndarray:
    """(N_TRAJ, N_PER, 6) normals of the streams the sampler gives N_TRAJ trajectories."""
    noise = fj.families.sample_sensor_noise(jax.random.PRNGKey(3), N_TRAJ, [1.0] * 6, 0.01)
    keys = jnp.asarray(noise.key)
    periods = jnp.arange(N_PER, dtype=jnp.uint32)
    draw = jax.jit(jax.vmap(jax.vmap(lambda k, n: jnp.stack(standard_normals(k, n)),
                                     in_axes=(None, 0)), in_axes=(0, None)))
    return np.asarray(draw(keys, periods), np.float64)


def test_the_hash_and_the_words_match_an_independent_computation():
    rng = np.random.default_rng(0)
    x = rng.integers(0, 2**32, 10_000, dtype=np.uint64).astype(np.uint32)
    np.testing.assert_array_equal(np.asarray(mix32(jnp.asarray(x))), _np_mix32(x))
    key = np.array([0x12345678, 0x9ABCDEF0], np.uint32)
    index = np.arange(1000, dtype=np.uint32)
    words = np.stack([np.asarray(w) for w in counter_words(key, index)], axis=-1)
    for i in range(6):
        counter = (index.astype(np.uint64) * 6 + i + int(key[0])) & 0xFFFFFFFF
        expected = _np_mix32(_np_mix32(counter.astype(np.uint32)) ^ key[1])
        np.testing.assert_array_equal(words[:, i], expected)
    # a bijection of the counter 6 n + i: no word repeats within a stream
    assert np.unique(words).size == words.size
    # the trajectories' keys: the words of the counters 2 j + g, 2 j + 1 + g
    c = (np.arange(100, dtype=np.uint64) + int(key[0]) + 0x9E3779B9) & 0xFFFFFFFF
    expected = _np_mix32(_np_mix32(c.astype(np.uint32)) ^ key[1]).reshape(50, 2)
    np.testing.assert_array_equal(stream_keys(key, 50), expected)


def test_box_muller_matches_numpy_on_the_same_uniforms():
    rng = np.random.default_rng(1)
    w = rng.integers(0, 2**32, (2, 200_000), dtype=np.uint64).astype(np.uint32)
    z0, z1 = (np.asarray(v, np.float64) for v in jax.jit(box_muller)(w[0], w[1]))
    u1 = ((w[0] >> 8).astype(np.float64) + 1.0) / 2**24
    a = 2 * np.pi * ((w[1] >> 8).astype(np.float64) + 0.5) / 2**24 - np.pi
    r = np.sqrt(-2.0 * np.log(u1))
    np.testing.assert_allclose(z0, r * np.cos(a), rtol=0, atol=3e-6)
    np.testing.assert_allclose(z1, r * np.sin(a), rtol=0, atol=3e-6)
    # the radius squared over the whole range of the 24-bit integer, ends included
    m = np.concatenate([np.arange(0, 2**24, 997), [2**24 - 1]]).astype(np.uint32)
    got = np.asarray(jax.jit(_neg_two_log_unit)(m), np.float64)
    want = -2.0 * np.log((m.astype(np.float64) + 1.0) / 2**24)
    np.testing.assert_allclose(got, want, rtol=3e-7, atol=0)


def test_moments_are_those_of_a_standard_normal(normals):
    z = normals.reshape(-1, 6)
    n = z.shape[0]
    for c in range(6):
        zc = z[:, c]
        # E z = 0 (var 1), E z^2 = 1 (var 2), E z^3 = 0 (var 15), E z^4 = 3 (var 96)
        for power, mean, var in ((1, 0.0, 1.0), (2, 1.0, 2.0), (3, 0.0, 15.0),
                                 (4, 3.0, 96.0)):
            stat = (np.mean(zc**power) - mean) / math.sqrt(var / n)
            assert abs(stat) < Z, (c, power, stat)


def test_the_distribution_is_standard_normal(normals):
    z = normals.reshape(-1)
    assert stats.kstest(z, "norm").pvalue > 1e-6
    # the tails, by binomial counts against the exact probabilities
    for level in (1.0, 2.0, 3.0, 4.0):
        p = 2 * stats.norm.sf(level)
        k = np.count_nonzero(np.abs(z) > level)
        assert abs(k - z.size * p) < Z * math.sqrt(z.size * p * (1 - p)), (level, k)


def _corr_stat(a: np.ndarray, b: np.ndarray) -> float:
    """sqrt(n) times the sample correlation of independent N(0, 1) pairs: ~N(0, 1)."""
    return float(np.mean(a * b) * math.sqrt(a.size))


def test_periods_channels_and_trajectories_are_uncorrelated(normals):
    # between periods: lags 1, 2, 3 and 7 within each stream and channel
    for lag in (1, 2, 3, 7):
        assert abs(_corr_stat(normals[:, lag:], normals[:, :-lag])) < Z, lag
    # between channels of one period: all 15 pairs, the Box-Muller partners (0, 1), (2, 3),
    # (4, 5) among them
    for i in range(6):
        for j in range(i + 1, 6):
            assert abs(_corr_stat(normals[..., i], normals[..., j])) < Z, (i, j)
            # dependence that correlation misses: of the squares (var of z^2 - 1 is 2)
            sq = _corr_stat(normals[..., i] ** 2 - 1, normals[..., j] ** 2 - 1) / 2
            assert abs(sq) < Z, (i, j)
    # between trajectories (neighbouring keys of one split), same period and channel
    for shift in (1, 2, 17):
        assert abs(_corr_stat(normals[shift:], normals[:-shift])) < Z, shift
    # channel i of one period against channel j of the next
    assert abs(_corr_stat(normals[:, 1:, 0], normals[:, :-1, 5])) < Z


def test_the_controller_sees_noise_held_over_each_period_and_fresh_at_each_boundary():
    """A controller that commands u2 = measured x and no thrust: the true x stays 0, so u2 is
    the noise itself, and theta'' = u2 integrates it. Every RK4 stage of a step sees the
    step's sample: theta' grows by exactly dt u2 per step."""
    cfg = fj.paper_setup(disturbance=None)
    dt, period, n_steps = 1e-3, 3e-3, 60
    noise = fj.families.sample_sensor_noise(jax.random.PRNGKey(5), 2, [0.1, 0, 0, 0, 0, 0],
                                            period)
    x0 = np.tile([0.0, 1.0, 0.0, 0.0, 0.0, 0.0], (2, 1))
    out = fj.simulate_batch(cfg, x0, t_final=n_steps * dt, dt=dt, sensors=noise,
                            controller=_EchoX(), metrics_only=False, diagnostics="basic")
    u2 = out.trajectories["inputs_raw"][:, :-1, 1]  # at each step's start
    thetadot = out.trajectories["states"][:, :, 5]
    assert np.all(out.trajectories["states"][:, :, 0] == 0.0)
    k = np.arange(n_steps)
    for j in range(2):
        one = jax.tree_util.tree_map(lambda a, j=j: jnp.asarray(a[j]), noise)
        expected = np.array([float(one.normals(jnp.asarray(i * dt))[0]) for i in k]) * 0.1
        np.testing.assert_allclose(u2[j], expected, rtol=1e-5, atol=1e-7)
        blocks = u2[j].reshape(-1, 3)  # the 20 periods of 3 steps
        assert np.all(blocks == blocks[:, :1])  # held: the same bits within a period
        assert np.all(np.diff(blocks[:, 0]) != 0)  # fresh at every boundary
        np.testing.assert_allclose(np.diff(thetadot[j]), dt * u2[j], rtol=1e-4, atol=1e-12)
    assert not np.allclose(u2[0], u2[1])  # each trajectory its own stream


@pytree_dataclass
class _EchoX:
    """No thrust, and the pitch acceleration commanded equal to the measured x (a test
    controller with the fasjax.Controller interface)."""

    def init(self, y0, t0):
        return ()

    def step(self, cstate, y, t, ref):
        return fj.ControlOutput(jnp.stack([jnp.zeros_like(y[0]), y[0]]), (),
                                jnp.ones((), bool))


def test_sampled_control_measures_at_its_samples():
    """With a control period the controller measures once per sample: its u2 (= the noise,
    as above) is the noise of the sample's period."""
    cfg = fj.paper_setup(disturbance=None, control_period=2e-3)
    noise = fj.families.sample_sensor_noise(jax.random.PRNGKey(6), 1, [0.1, 0, 0, 0, 0, 0],
                                            2e-3)
    out = fj.simulate_batch(cfg, np.array([[0.0, 1.0, 0.0, 0.0, 0.0, 0.0]]), t_final=0.02,
                            dt=1e-3, sensors=noise, controller=_EchoX(), metrics_only=False,
                            diagnostics="basic")
    u2 = out.trajectories["inputs_raw"][0, :-1, 1]
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a[0]), noise)
    expected = [0.1 * float(one.normals(jnp.asarray(2e-3 * (i // 2)))[0]) for i in range(20)]
    np.testing.assert_allclose(u2, expected, rtol=1e-5, atol=1e-7)
