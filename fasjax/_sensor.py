"""Measurement models: what the controller sees instead of the true state.

The noise generator is counter-based: the six standard normals of sample period ``n`` of a
trajectory are a pure function of (the trajectory's 64-bit key, n), so they do not depend on
the batch layout, the device count, the number of processes or the order of evaluation, and
there is no generator state to carry. It is written as elementwise uint32 and float32
arithmetic that vectorises over the batch and fuses into the closed loop's step, a few tens
of vector instructions per normal (``jax.random``'s Threefry lowers to a loop of its own per
call on a CPU, and with its 20 rounds per pair of words cost more than the closed loop's
whole step).

Word ``i`` (0..5) of period ``n`` is ``mix(mix(6 n + i + k0) ^ k1)``, where ``(k0, k1)`` is
the trajectory's key and ``mix`` the bijective "lowbias32" integer hash (xorshift-multiply
with two multiplications, found by C. Wellons' hash prospector for near-ideal avalanche).
For a fixed key the map from the counter ``6 n + i`` to the word is a bijection, so no word
repeats within a trajectory (for ``n < 2^32 / 6``), and the 64-bit key enters before and
between the two rounds, so that different trajectories are not shifted copies of one
stream. Each pair of words becomes two normals by the Box-Muller transform, the uniforms
taken from the top 24 bits of each word. ``tests/test_sensor_noise.py`` checks the moments,
the correlations between periods, channels and trajectories, and the distribution against
their exact values.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._pytree import pytree_dataclass

#: lowbias32's shifts and odd multipliers
_MIX = (16, 0x7FEB352D, 15, 0x846CA68B, 16)
#: ln(1 + g) = g + g^2 Q(g) on [sqrt(1/2) - 1, sqrt(2) - 1]: Q's coefficients, constant first
#: (a Chebyshev fit, |error| < 3e-8 on that interval)
_LOG1P_Q = (-0.49999994039535522, 0.33333659172058105, -0.25001609325408936,
            0.19973105192184448, -0.16575044393539429, 0.14806465804576874,
            -0.14257828891277313, 0.090042240917682648)
#: Taylor coefficients of sin(g)/g and cos(g) in g^2, seven terms each: errors below 1e-9
#: on [0, pi/2]
_SIN_TERMS = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(7))
_COS_TERMS = tuple((-1) ** k / math.factorial(2 * k) for k in range(7))


def mix32(x: Array) -> Array:
    """The lowbias32 integer hash of uint32 ``x``: a bijection of the 32-bit words."""
    s1, m1, s2, m2, s3 = _MIX
    x = x ^ (x >> np.uint32(s1))
    x = x * np.uint32(m1)
    x = x ^ (x >> np.uint32(s2))
    x = x * np.uint32(m2)
    return x ^ (x >> np.uint32(s3))


def stream_keys(key: ArrayLike, n: int) -> np.ndarray:
    """n trajectory keys (uint32 (n, 2)) derived from ``key`` (uint32 (2,), e.g. a legacy
    ``jax.random.PRNGKey``) by the same keyed hash: key j is the words of the counters
    2 j + g and 2 j + 1 + g, ``mix(mix(c + k0) ^ k1)``, with g = 0x9E3779B9 (so that the
    all-zero key, mix's fixed point, gives no zero word). Computed with NumPy (nothing to
    compile)."""
    k0, k1 = (np.uint64(v) for v in np.asarray(key, np.uint32).reshape(2))
    c = np.arange(2 * n, dtype=np.uint64) + k0 + np.uint64(0x9E3779B9)
    words = _np_mix32(_np_mix32(c & np.uint64(0xFFFFFFFF)) ^ k1)
    return words.astype(np.uint32).reshape(n, 2)


def _np_mix32(x: np.ndarray) -> np.ndarray:
    """:func:`mix32` in NumPy, on uint64 arrays holding 32-bit values."""
    s1, m1, s2, m2, s3 = (np.uint64(v) for v in _MIX)
    mask = np.uint64(0xFFFFFFFF)
    x = x ^ (x >> s1)
    x = (x * m1) & mask
    x = x ^ (x >> s2)
    x = (x * m2) & mask
    return x ^ (x >> s3)


def counter_words(key: ArrayLike, index: ArrayLike) -> tuple[Array, ...]:
    """The six uint32 words of sample period ``index`` (uint32) of the stream ``key``
    (uint32 (2,), e.g. a legacy ``jax.random.PRNGKey``): ``mix(mix(6 index + i + k0) ^ k1)``,
    i = 0..5."""
    key = jnp.asarray(key, jnp.uint32)
    k0, k1 = key[0], key[1]
    base = jnp.asarray(index, jnp.uint32) * np.uint32(6) + k0
    return tuple(mix32(mix32(base + np.uint32(i)) ^ k1) for i in range(6))


def _poly(x: Array, coeffs: tuple[float, ...]) -> Array:
    """sum_k coeffs[k] x^k (Horner)."""
    acc = jnp.full_like(x, coeffs[-1])
    for c in reversed(coeffs[:-1]):
        acc = acc * x + c
    return acc


def _neg_two_log_unit(m: Array) -> Array:
    """-2 ln u for u = (m + 1) / 2^24, m the integer in [0, 2^24) of uint32 ``m`` (float32):
    the Box-Muller radius squared, in [0, 48 ln 2]. The logarithm is taken from u's exponent
    and a polynomial of its mantissa, which costs a fraction of a general ``log``; with u's
    mantissa centred on 1 there is no cancellation, so the error is about 1e-7 relative to
    the radius squared (and 1e-7 absolute near u = 1)."""
    u = (m + np.uint32(1)).astype(jnp.float32) * (1.0 / (1 << 24))  # (0, 1], exact
    bits = jax.lax.bitcast_convert_type(u, jnp.int32)
    e = (bits >> 23) - 127
    f = jax.lax.bitcast_convert_type((bits & 0x7FFFFF) | 0x3F800000, jnp.float32)  # [1, 2)
    high = f > math.sqrt(2.0)
    f = jnp.where(high, 0.5 * f, f)  # [sqrt(1/2), sqrt(2)): u = f 2^e
    e = jnp.where(high, e + 1, e).astype(jnp.float32)
    g = f - 1.0  # exact
    return -2.0 * (e * math.log(2.0) + (g + g * g * _poly(g, _LOG1P_Q)))


def box_muller(word_r: Array, word_a: Array) -> tuple[Array, Array]:
    """Two independent standard normals (float32) from two uint32 words (Box-Muller):
    ``r cos(a)`` and ``r sin(a)`` with the radius ``r = sqrt(-2 ln u1)`` and the angle
    ``a = 2 pi u2 - pi``, u1 and u2 uniform from each word's top 24 bits (u1 on (0, 1], so
    that the radius is at most sqrt(48 ln 2) = 5.77; u2 at the centres of 2^24 cells).

    cos and sin are Taylor polynomials of the angle folded onto [0, pi/2] (below float32's
    rounding there), each normal computing only the one it needs.
    """
    r = jnp.sqrt(_neg_two_log_unit(word_r >> np.uint32(8)))
    m = (word_a >> np.uint32(8)).astype(jnp.float32)
    a = (m + 0.5) * (2.0 * math.pi / (1 << 24)) - math.pi  # (-pi, pi)
    h = jnp.abs(a)
    g = jnp.minimum(h, math.pi - h)  # [0, pi/2]: cos a = +-cos g, sin a = +-sin g
    g2 = g * g
    cos_a = _poly(g2, _COS_TERMS)
    cos_a = jnp.where(h > 0.5 * math.pi, -cos_a, cos_a)
    sin_a = g * _poly(g2, _SIN_TERMS)
    sin_a = jnp.where(a < 0, -sin_a, sin_a)
    return r * cos_a, r * sin_a


def standard_normals(key: ArrayLike, index: ArrayLike) -> tuple[Array, ...]:
    """The six independent standard normals (float32) of sample period ``index`` (uint32)
    of the stream ``key`` (uint32 (2,)): :func:`box_muller` of the word pairs (0, 1), (2, 3)
    and (4, 5) of :func:`counter_words`."""
    w = counter_words(key, index)
    out: list[Array] = []
    for p in range(3):
        out.extend(box_muller(w[2 * p], w[2 * p + 1]))
    return tuple(out)


def _computed_once(v: Array) -> Array:
    """``v`` divided by one: the same value, which XLA's CPU compiler computes once and
    stores instead of copying the generator into each of its consumers (it copies cheap
    elementwise code, not a division; see ``fasjax._math._computed_once``)."""
    return v / jnp.where(jnp.isnan(v), jnp.nan, 1.0).astype(v.dtype)


@pytree_dataclass
class HeldNoise:
    """A measurement offset held fixed: ``y = s + offset`` whatever the time.

    What :meth:`SensorNoise.held` returns for one RK4 step: the rollout measures every stage
    of the step with it. ``offset`` holds the six channels as separate arrays (m, m, rad,
    m/s, m/s, rad/s), and each measured channel is formed as ``s[i] + offset[i]`` (stacked
    afterwards where the state comes stacked), so that a state given as six rows stays six
    rows and the measured pitch is the same expression wherever it is formed (the rollout's
    plant reads the controller's sine and cosine of it).
    """

    offset: tuple[Array, ...]
    #: ``measure`` takes the state as six rows too (and returns six rows)
    takes_rows = True

    def measure(self, state: Array | tuple[Array, ...], t: Array) -> Array | tuple[Array, ...]:
        """The measured state: ``state + offset`` (``t`` is not used)."""
        rows = tuple(state[i] + self.offset[i] for i in range(6))
        return rows if isinstance(state, tuple) else jnp.stack(rows)


@pytree_dataclass
class SensorNoise:
    """Additive Gaussian noise, drawn afresh each sample period and held in between.

    ``y = s + sigma * n_k`` with ``n_k ~ N(0, I_6)`` the :func:`standard_normals` of
    ``(key, k)``, ``k = floor(t / period)`` (with a tolerance of 1e-3 periods, so that a time
    on a period boundary counts in the new period): reproducible, independent between
    periods, channels and trajectories, and the same whatever the batch layout. The normals
    are computed in float32 whatever the rollout's precision.

    In a rollout the noise is sampled at the start of each RK4 step and held over its four
    stages (as a sample-and-hold measurement is), so a period boundary inside a step takes
    effect at the next step's start; with a period that is a multiple of the step, the noise
    changes exactly at the period boundaries.

    Attributes:
        key: uint32, shape (2,): the trajectory's stream (e.g. a legacy
            ``jax.random.PRNGKey``; :func:`fasjax.families.sample_sensor_noise` splits one).
        sigma: (6,) standard deviations in the state's units (m, m, rad, m/s, m/s, rad/s).
        period: s, the sample period of the noise (use the control period).
    """

    key: ArrayLike
    sigma: ArrayLike
    period: ArrayLike

    def index(self, t: Array) -> Array:
        """The sample period (uint32) that the time ``t`` (s) falls in."""
        return jnp.floor(t / self.period + 1e-3).astype(jnp.uint32)

    def normals(self, t: Array) -> tuple[Array, ...]:
        """The six standard normals (float32) of the period containing ``t`` (s)."""
        return standard_normals(self.key, self.index(t))

    def measure(self, state: Array, t: Array) -> Array:
        """The measured state (6,): the true ``state`` (6,) plus this sample period's noise
        at the scalar time ``t`` (s), ``state + sigma * n_k``."""
        noise = jnp.stack(self.normals(t)).astype(state.dtype)
        return state + jnp.asarray(self.sigma, state.dtype) * noise

    def held(self, t: Array) -> HeldNoise:
        """The offset ``sigma * n_k`` of the period containing ``t`` (s), held fixed."""
        sigma = jnp.asarray(self.sigma)
        z = self.normals(t)
        return HeldNoise(offset=tuple(_computed_once(sigma[i] * z[i].astype(sigma.dtype))
                                      for i in range(6)))
