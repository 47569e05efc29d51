"""Extended state observers (ESOs) with the bandwidth parametrisation, and their checks.

A third-order ESO for a signal ``y`` with ``y'' = b(t) + sigma(t)`` (``b`` known, ``sigma``
unknown, the "extended" state) carries ``(y_hat, y_hat', sigma_hat)``:

    y_hat'     = y_hat' + l1 (y - y_hat)
    y_hat''    = b + sigma_hat + l2 (y - y_hat)
    sigma_hat' = l3 (y - y_hat)

With ``b = 0`` the same chain is a tracking differentiator: ``(s, s', s'')`` of a measured
signal ``s`` whose third derivative is unknown. The gains put the three observer poles at
``-omega`` (Gao's bandwidth parametrisation): ``(s + omega)^3``, i.e.
``l = (3 omega, 3 omega^2, omega^3)``; ``omega`` is the observer bandwidth in rad/s.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array


def check_bandwidth(name: str, value: Any) -> float:
    """``value`` as a float, or ValueError unless it is a finite bandwidth > 0 (rad/s)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number (rad/s), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite observer bandwidth > 0 rad/s, got {value!r}")
    return v


def bandwidth_gains(bandwidth: float, order: int = 3) -> np.ndarray:
    """ESO gains ``l_i = C(order, i) omega^i`` (i = 1..order): every pole at ``-omega``."""
    omega = check_bandwidth("bandwidth", bandwidth)
    return np.array([math.comb(order, i) * omega**i for i in range(1, order + 1)])


def eso3(estimate: Array, measurement: Array, drift: Array | float, gains: Array) -> Array:
    """Time derivative of a third-order ESO's state (see the module docstring).

    Args:
        estimate: (3,) ``(y_hat, y_hat', sigma_hat)`` in the signal's units and their rates.
        measurement: the measured signal ``y``.
        drift: the known part ``b`` of ``y''`` (0 for a tracking differentiator).
        gains: (3,) ``(l1, l2, l3)`` from :func:`bandwidth_gains`.
    """
    err = measurement - estimate[0]
    return jnp.stack([estimate[1] + gains[0] * err,
                      drift + estimate[2] + gains[1] * err,
                      gains[2] * err])


def eso3_rate_of_extended_state(estimate: Array, measurement: Array, gains: Array) -> Array:
    """``sigma_hat'`` = ``l3 (y - y_hat)``: the observer's own estimate of sigma's rate."""
    return gains[2] * (measurement - estimate[0])
