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
from jax import Array
from jax.typing import ArrayLike

from ._pytree import pytree_dataclass


@runtime_checkable
class Disturbance(Protocol):
    """A time-varying disturbance: ``d(t)`` returns ``(d1, d2, d3)``."""

    def __call__(self, t: Array) -> Array: ...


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
        return amp * jnp.sin(self.frequency * t + self.phase) + self.bias


@pytree_dataclass
class SumOf:
    """The sum of several disturbances (a tuple of pytrees)."""

    terms: tuple

    def __call__(self, t: Array) -> Array:
        total = self.terms[0](t)
        for term in self.terms[1:]:
            total = total + term(t)
        return total


def paper_disturbance(amplitude: float = 0.02, frequency: float = math.pi) -> Sinusoid:
    """The disturbance of the paper's Section 5: ``d1 = d2 = d3 = 0.02 sin(pi t)``."""
    return Sinusoid(amplitude=jnp.full(3, amplitude), frequency=jnp.full(3, frequency),
                    phase=jnp.zeros(3), bias=jnp.zeros(3))
