"""Exact time derivatives of smooth signals by forward-mode autodiff (nested ``jax.jvp``)."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array

from .errors import ConfigError


def time_derivatives(fn: Callable[[Array], Array], t: Array, order: int) -> Array:
    """Stack ``[fn(t), fn'(t), ..., fn^(order)(t)]`` along a new last axis.

    ``fn`` maps a scalar time (s) to an array; the result has shape ``fn(t).shape + (order+1,)``.
    Derivatives are exact up to floating point (automatic differentiation, not differences).
    """
    if order < 0:
        raise ConfigError(f"order must be >= 0, got {order}")
    t = jnp.asarray(t)

    def nth(k: int) -> Callable[[Array], Array]:
        if k == 0:
            return fn
        lower = nth(k - 1)
        return lambda s: jax.jvp(lower, (s,), (jnp.ones_like(s),))[1]

    return jnp.stack([nth(k)(t) for k in range(order + 1)], axis=-1)
