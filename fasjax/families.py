"""Seeded samplers of the scenario families used by sweeps and tuning.

Every sampler takes a JAX PRNG key and a count ``n`` and returns a pytree whose leaves have a
leading axis ``n`` (ready for :func:`fasjax.simulate_batch`). Ranges are ``(low, high)``
pairs, uniform; a per-channel range is either one pair for all three channels or three pairs.
The same key always gives the same draws.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ._disturbance import BandLimited, Bias, Gust, Sinusoid, Step
from ._plant import PlantParams
from ._sensor import SensorNoise, stream_keys
from .errors import ConfigError

Range = Sequence[float] | Sequence[Sequence[float]]


def _range(name: str, value: Range, channels: int = 3, *, positive: bool = False,
           nonnegative: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) arrays of shape (channels,), validated."""
    a = np.asarray(value, dtype=float)
    if a.shape == (2,):
        a = np.tile(a, (channels, 1))
    if a.shape != (channels, 2):
        raise ConfigError(f"{name} must be a (low, high) pair or {channels} such pairs, got "
                          f"{value!r}")
    low, high = a[:, 0], a[:, 1]
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if np.any(high < low):
        raise ConfigError(f"{name}: each range needs low <= high, got {value!r}")
    if positive and np.any(low <= 0):
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    if nonnegative and np.any(low < 0):
        raise ConfigError(f"{name} must be >= 0, got {value!r}")
    return low, high


def _count(n: Any) -> int:
    if not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"n (the number of samples) must be a positive integer, got {n!r}")
    return int(n)


def _uniform(key: Array, n: int, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    u = np.asarray(jax.random.uniform(key, (n, low.shape[0]), dtype=jnp.float32), float)
    return low + (high - low) * u


def sample_sinusoids(key: Array, n: int, amplitude: Range = (0.0, 0.05),
                     frequency: Range = (0.5, 2 * math.pi), phase: Range = (0.0, 2 * math.pi),
                     bias: Range = (0.0, 0.0)) -> Sinusoid:
    """Per-channel sinusoids: amplitude (m/s^2, m/s^2, rad/s^2), frequency (rad/s), phase
    (rad), bias; each drawn uniformly in its range, shape (n, 3)."""
    n = _count(n)
    lo_a, hi_a = _range("amplitude", amplitude, nonnegative=True)
    lo_f, hi_f = _range("frequency", frequency, positive=True)
    lo_p, hi_p = _range("phase", phase)
    lo_b, hi_b = _range("bias", bias)
    k = jax.random.split(key, 4)
    return Sinusoid(amplitude=_uniform(k[0], n, lo_a, hi_a),
                    frequency=_uniform(k[1], n, lo_f, hi_f),
                    phase=_uniform(k[2], n, lo_p, hi_p), bias=_uniform(k[3], n, lo_b, hi_b))


def sample_steps(key: Array, n: int, onset: Range = (0.0, 10.0),
                 size: Range = (-0.05, 0.05)) -> Step:
    """Per-channel steps with onset (s) and size drawn uniformly, each of shape (n, 3)."""
    n = _count(n)
    lo_o, hi_o = _range("onset", onset, nonnegative=True)
    lo_s, hi_s = _range("size", size)
    k = jax.random.split(key, 2)
    return Step(onset=_uniform(k[0], n, lo_o, hi_o), size=_uniform(k[1], n, lo_s, hi_s))


def sample_gusts(key: Array, n: int, onset: Range = (0.0, 10.0), duration: Range = (0.5, 3.0),
                 size: Range = (-0.1, 0.1)) -> Gust:
    """Per-channel 1 - cos gusts with onset (s), duration (s) and peak size drawn uniformly,
    each of shape (n, 3)."""
    n = _count(n)
    lo_o, hi_o = _range("onset", onset, nonnegative=True)
    lo_d, hi_d = _range("duration", duration, positive=True)
    lo_s, hi_s = _range("size", size)
    k = jax.random.split(key, 3)
    return Gust(onset=_uniform(k[0], n, lo_o, hi_o), duration=_uniform(k[1], n, lo_d, hi_d),
                size=_uniform(k[2], n, lo_s, hi_s))


def sample_band_limited(key: Array, n: int, rms: Sequence[float] | float = 0.02,
                        cutoff: float = 2 * math.pi, components: int = 8) -> BandLimited:
    """Band-limited random disturbances: ``components`` sinusoids per channel with
    frequencies uniform in (0, cutoff] rad/s, uniform phases, and equal amplitudes
    ``rms * sqrt(2 / components)``, so that each channel's RMS is ``rms`` (a scalar or (3,)).
    Amplitudes, frequencies and phases have shape (n, 3, components)."""
    n = _count(n)
    rms_a = np.broadcast_to(np.asarray(rms, dtype=float), (3,))
    if np.any(rms_a < 0) or not np.all(np.isfinite(rms_a)):
        raise ConfigError(f"rms must be finite and >= 0, got {rms!r}")
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ConfigError(f"cutoff must be a frequency > 0 in rad/s, got {cutoff!r}")
    if not isinstance(components, int) or components < 1:
        raise ConfigError(f"components must be a positive integer, got {components!r}")
    k = jax.random.split(key, 2)
    shape = (n, 3, components)
    freq = cutoff * (1.0 - np.asarray(jax.random.uniform(k[0], shape, jnp.float32), float))
    phase = 2 * math.pi * np.asarray(jax.random.uniform(k[1], shape, jnp.float32), float)
    amp = np.broadcast_to((rms_a * math.sqrt(2.0 / components))[None, :, None], shape).copy()
    return BandLimited(amplitude=amp, frequency=freq, phase=phase)


def sample_biases(key: Array, n: int, size: Range = (-0.02, 0.02)) -> Bias:
    """Constant per-channel biases drawn uniformly, shape (n, 3)."""
    n = _count(n)
    lo, hi = _range("size", size)
    return Bias(value=_uniform(key, n, lo, hi))


def perturb_states(key: Array, n: int, base: Sequence[float] | np.ndarray,
                   scale: Sequence[float] | np.ndarray, theta_limit: float = 1.5) -> np.ndarray:
    """Initial states ``base + scale * N(0, 1)`` (n, 6) from ``base`` (6,) and ``scale`` (6,)
    or a scalar; theta is clipped to 0.95 theta_limit."""
    n = _count(n)
    base_a = np.asarray(base, dtype=float)
    scale_a = np.broadcast_to(np.asarray(scale, dtype=float), (6,))
    if base_a.shape != (6,):
        raise ConfigError(f"base must be a state of 6 entries, got {base!r}")
    if np.any(scale_a < 0) or not np.all(np.isfinite(scale_a)):
        raise ConfigError(f"scale must be finite and >= 0, got {scale!r}")
    z = np.asarray(jax.random.normal(key, (n, 6), jnp.float32), float)
    x0 = base_a + scale_a * z
    x0[:, 2] = np.clip(x0[:, 2], -0.95 * theta_limit, 0.95 * theta_limit)
    return x0


def sample_plants(key: Array, n: int, mass: Sequence[float] = (1.0, 1.0),
                  inertia: Sequence[float] = (0.01, 0.01),
                  gravity: Sequence[float] = (9.8, 9.8)) -> PlantParams:
    """True vehicle parameters drawn uniformly (kg, kg m^2, m/s^2) for model mismatch, each of
    shape (n,)."""
    n = _count(n)
    out = []
    for i, (name, rng) in enumerate((("mass", mass), ("inertia", inertia),
                                     ("gravity", gravity))):
        lo, hi = _range(name, rng, channels=1, positive=True)
        out.append(_uniform(jax.random.fold_in(key, i), n, lo, hi)[:, 0])
    return PlantParams(mass=out[0], inertia=out[1], gravity=out[2])


def sample_sensor_noise(key: Array, n: int, sigma: Sequence[float],
                        period: float) -> SensorNoise:
    """One independent noise stream per trajectory (see :class:`fasjax.SensorNoise`): the
    trajectories' keys (n, 2) are derived from ``key`` by the noise's own counter-based hash
    (:func:`fasjax._sensor.stream_keys`), ``sigma`` (6,) or a scalar broadcast to (n, 6),
    ``period`` (s) to (n,)."""
    n = _count(n)
    sig = np.broadcast_to(np.asarray(sigma, dtype=float), (6,))
    if np.any(sig < 0) or not np.all(np.isfinite(sig)):
        raise ConfigError(f"sigma must be 6 finite values >= 0, got {sigma!r}")
    if not (math.isfinite(period) and period > 0):
        raise ConfigError(f"period must be > 0 s, got {period!r}")
    if jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    keys = stream_keys(np.asarray(key, np.uint32), n)
    return SensorNoise(key=keys, sigma=np.broadcast_to(sig, (n, 6)).copy(),
                       period=np.full(n, float(period)))
