"""Measurement models: what the controller sees instead of the true state."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ._pytree import pytree_dataclass


@pytree_dataclass
class SensorNoise:
    """Additive Gaussian noise, drawn afresh each sample period and held in between.

    ``y = s + sigma * n_k`` with ``n_k ~ N(0, I_6)`` drawn from ``fold_in(key, k)``,
    ``k = floor(t / period)``: reproducible, and the same whatever the batch layout.

    Attributes:
        key: a legacy ``jax.random.PRNGKey`` (uint32, shape (2,)).
        sigma: (6,) standard deviations in the state's units (m, m, rad, m/s, m/s, rad/s).
        period: s, the sample period of the noise (use the control period).
    """

    key: ArrayLike
    sigma: ArrayLike
    period: ArrayLike

    def measure(self, state: Array, t: Array) -> Array:
        """The measured state (6,): the true ``state`` (6,) plus this sample period's noise
        at the scalar time ``t`` (s)."""
        k = jnp.floor(t / self.period + 1e-3).astype(jnp.uint32)
        noise = jax.random.normal(jax.random.fold_in(jnp.asarray(self.key), k), (6,),
                                  dtype=state.dtype)
        return state + self.sigma * noise
