"""External disturbances d(t) = (d1, d2, d3) acting on equation (1).

A disturbance is any pytree with a ``__call__(t) -> Array[3]`` method: d1 and d2 are
accelerations in m/s^2 (force per unit mass, N/kg), d3 an angular acceleration in rad/s^2.
Its array fields may carry a leading batch axis, so that a whole Monte-Carlo population of
disturbances is one pytree and ``vmap`` runs over it.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._math import cos, sin
from ._pytree import pytree_dataclass


@runtime_checkable
class Disturbance(Protocol):
    """A time-varying disturbance: ``d(t)`` returns ``(d1, d2, d3)``."""

    def __call__(self, t: Array) -> Array:
        """``(d1, d2, d3)``, shape (3,), at the scalar time ``t`` (s)."""
        ...


@pytree_dataclass
class NoDisturbance:
    """d(t) = 0."""

    def __call__(self, t: Array) -> Array:
        return jnp.zeros(3, dtype=jnp.result_type(t))


@pytree_dataclass
class Sinusoid:
    """Per-channel sinusoid ``d_i(t) = amplitude_i sin(frequency_i t + phase_i) + bias_i``.

    Attributes:
        amplitude: shape (3,): m/s^2, m/s^2, rad/s^2.
        frequency: shape (3,): angular frequency in rad/s.
        phase: shape (3,): rad.
        bias: shape (3,): constant offset, same units as the amplitude.
    """

    amplitude: ArrayLike
    frequency: ArrayLike
    phase: ArrayLike = 0.0
    bias: ArrayLike = 0.0

    def __call__(self, t: Array) -> Array:
        amp = jnp.broadcast_to(jnp.asarray(self.amplitude), (3,))
        return amp * sin(self.frequency * t + self.phase) + self.bias


@pytree_dataclass
class Bias:
    """Constant offset ``d(t) = value`` (3,), in the channels' units."""

    value: ArrayLike

    def __call__(self, t: Array) -> Array:
        return jnp.broadcast_to(jnp.asarray(self.value), (3,)) + jnp.zeros_like(t)


@pytree_dataclass
class Step:
    """Per-channel step ``d_i(t) = size_i`` for ``t >= onset_i`` (s), else 0; ``onset`` and
    ``size`` of shape (3,) (or scalars)."""

    onset: ArrayLike
    size: ArrayLike

    def __call__(self, t: Array) -> Array:
        size = jnp.broadcast_to(jnp.asarray(self.size), (3,))
        return jnp.where(t >= self.onset, size, jnp.zeros_like(size))


@pytree_dataclass
class Gust:
    """Per-channel "1 - cos" gust: ``d_i = size_i/2 (1 - cos(2 pi (t - onset_i)/duration_i))``
    for ``onset_i <= t <= onset_i + duration_i`` (s), else 0. It peaks at ``size_i``.
    ``onset``, ``duration`` and ``size`` of shape (3,) (or scalars)."""

    onset: ArrayLike
    duration: ArrayLike
    size: ArrayLike

    def __call__(self, t: Array) -> Array:
        tau = (t - self.onset) / self.duration
        inside = (tau >= 0.0) & (tau <= 1.0)
        shape = 0.5 * (1.0 - cos(2.0 * math.pi * jnp.clip(tau, 0.0, 1.0)))
        size = jnp.broadcast_to(jnp.asarray(self.size), (3,))
        return jnp.where(inside, size * shape, jnp.zeros_like(size))


@pytree_dataclass
class BandLimited:
    """A band-limited random signal per channel: a sum of K sinusoids.

    ``d_i(t) = sum_k amplitude[i, k] sin(frequency[i, k] t + phase[i, k])``, shapes (3, K);
    frequencies in rad/s. Drawn reproducibly by :func:`fasjax.families.sample_band_limited`.
    """

    amplitude: ArrayLike
    frequency: ArrayLike
    phase: ArrayLike

    def __call__(self, t: Array) -> Array:
        return jnp.sum(self.amplitude * sin(self.frequency * t + self.phase), axis=-1)


@pytree_dataclass
class SumOf:
    """The sum of several disturbances (a tuple of pytrees)."""

    terms: tuple

    def __call__(self, t: Array) -> Array:
        total = self.terms[0](t)
        for term in self.terms[1:]:
            total = total + term(t)
        return total


@pytree_dataclass
class FourierSeries:
    """Per-channel Fourier series on given frequencies:
    ``d_i(t) = bias_i + sum_k (sin_ik sin(w_k t) + cos_ik cos(w_k t))``.

    The search space of ``fasjax falsify`` (:mod:`fasjax.falsify`); any point of it is one.

    Attributes:
        frequencies: (K,) angular frequencies w_k in rad/s, shared by the three channels.
        sin, cos: (3, K) coefficients of sin(w_k t), cos(w_k t): m/s^2 (d1, d2), rad/s^2 (d3).
        bias: (3,) constant offsets, in the same units.
    """

    frequencies: ArrayLike
    sin: ArrayLike
    cos: ArrayLike
    bias: ArrayLike

    def __call__(self, t: Array) -> Array:
        wt = jnp.asarray(self.frequencies) * t
        terms = jnp.asarray(self.sin) * sin(wt) + jnp.asarray(self.cos) * cos(wt)
        return jnp.asarray(self.bias) + jnp.sum(terms, axis=-1)


def paper_disturbance(amplitude: float = 0.02, frequency: float = math.pi) -> Sinusoid:
    """The disturbance of the paper's Section 5: ``d1 = d2 = d3 = 0.02 sin(pi t)``."""
    # NumPy leaves: building a Config must not start JAX (jax.distributed needs that)
    return Sinusoid(amplitude=np.full(3, amplitude), frequency=np.full(3, frequency),
                    phase=np.zeros(3), bias=np.zeros(3))
