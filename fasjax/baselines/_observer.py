"""Linear extended state observers (ESOs) with the bandwidth parametrisation.

An ESO of order n for a signal ``y`` whose (n-1)-th derivative is ``b(t) + sigma(t)`` (``b``
known, ``sigma`` unknown: the "extended" state, the lumped disturbance) carries the estimates
``(y, y', ..., y^(n-2), sigma)`` and runs

    est_i'     = est_{i+1} + l_{i+1} (y - est_0)          (i = 0 .. n-3)
    est_{n-2}' = b + est_{n-1} + l_{n-1} (y - est_0)
    est_{n-1}' = l_n (y - est_0)

With ``b = 0`` the same chain is a tracking differentiator: ``(s, s', ..., s^(n-1))`` of a
measured signal ``s`` whose n-th derivative is unknown. The gains put every observer pole at
``-omega`` (Gao's bandwidth parametrisation, ``(s + omega)^n``): ``l_i = C(n, i) omega^i``;
``omega`` is the observer bandwidth in rad/s.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from ..errors import ConfigError, ConfigTypeError


def check_bandwidth(name: str, value: Any) -> float:
    """``value`` as a float, or ValueError unless it is a finite bandwidth > 0 (rad/s)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigTypeError(f"{name} must be a real number (rad/s), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a finite observer bandwidth > 0 rad/s, got {value!r}")
    return v


def bandwidth_gains(bandwidth: float, order: int) -> np.ndarray:
    """ESO gains ``l_i = C(order, i) omega^i`` (i = 1..order), shape (order,): every pole at
    ``-omega``."""
    omega = check_bandwidth("bandwidth", bandwidth)
    if not isinstance(order, int) or order < 1:
        raise ConfigError(f"order must be a positive integer, got {order!r}")
    return np.array([math.comb(order, i) * omega**i for i in range(1, order + 1)])


def eso(estimate: Array, measurement: Array, drift: Array | float, gains: Array) -> Array:
    """Time derivative (n,) of an ESO's state (see the module docstring).

    Args:
        estimate: (n,) the estimates ``(y, ..., y^(n-2), sigma)``.
        measurement: the measured signal ``y``.
        drift: the known part ``b`` of ``y^(n-1)`` (0 for a tracking differentiator).
        gains: (n,) ``(l_1, ..., l_n)`` from :func:`bandwidth_gains`.
    """
    n = estimate.shape[0]
    err = measurement - estimate[0]
    rates = [estimate[i + 1] + gains[i] * err for i in range(n - 1)]
    rates[n - 2] = rates[n - 2] + drift
    rates.append(gains[n - 1] * err)
    return jnp.stack(rates)
