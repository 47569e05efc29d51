"""Reference trajectories t -> (x*, z*) in metres, with exact derivatives up to the 4th.

A reference is any pytree (or plain callable) mapping a scalar time in s to ``[x*, z*]``.
The controller needs ``x*`` up to its 4th and ``z*`` up to its 4th derivative; they are
obtained by automatic differentiation (:func:`reference_derivatives`), never typed by hand.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._derivatives import time_derivatives
from ._pytree import pytree_dataclass, static

#: number of derivatives of the reference the FAS controller needs (x^(4) and z^(4))
REFERENCE_ORDER = 4


def reference_derivatives(reference: Callable[[Array], Array], t: ArrayLike,
                          order: int = REFERENCE_ORDER) -> Array:
    """Array of shape (2, order+1) at the scalar time ``t`` (s): row 0 is x* and its
    derivatives, row 1 is z*.

    Column k holds the k-th time derivative (m/s^k).
    """
    return time_derivatives(lambda s: jnp.asarray(reference(s)), jnp.asarray(t), order)


@pytree_dataclass
class PaperReference:
    """The paper's Section 5 reference ``x* = sin t``, ``z* = cos t`` (m).

    Generalised to ``x* = a_x sin(w t)``, ``z* = a_z cos(w t)`` (amplitudes in m, w in rad/s).
    """

    amplitude_x: ArrayLike = 1.0
    amplitude_z: ArrayLike = 1.0
    frequency: ArrayLike = 1.0

    def __call__(self, t: Array) -> Array:
        """``[x*, z*]`` (2,) in m at the scalar time ``t`` (s)."""
        wt = self.frequency * t
        return jnp.stack([self.amplitude_x * jnp.sin(wt), self.amplitude_z * jnp.cos(wt)])


def smoothstep_c4(tau: Array) -> Array:
    """Degree-9 polynomial going 0 -> 1 on [0, 1] whose first four derivatives vanish at
    both ends (so a setpoint change built from it is C^4); clamped outside [0, 1].
    Elementwise: the result has the shape of ``tau``."""
    s = jnp.clip(tau, 0.0, 1.0)
    return s**5 * (126.0 + s * (-420.0 + s * (540.0 + s * (-315.0 + s * 70.0))))


@pytree_dataclass
class Setpoint:
    """A move from ``start`` to ``end`` (each (x, z) in m) beginning at ``t_start`` (s) and
    lasting ``duration`` (s), along a C^4 smoothstep; constant before and after."""

    start: ArrayLike | tuple[float, float] = (0.0, 0.0)
    end: ArrayLike | tuple[float, float] = (1.0, 1.0)
    t_start: ArrayLike = 1.0
    duration: ArrayLike = 3.0

    def __call__(self, t: Array) -> Array:
        """``[x*, z*]`` (2,) in m at the scalar time ``t`` (s)."""
        start = jnp.asarray(self.start)
        end = jnp.asarray(self.end)
        blend = smoothstep_c4((t - self.t_start) / self.duration)
        return start + (end - start) * blend


@pytree_dataclass
class FigureEight:
    """A figure-eight (lemniscate of Gerono) centred at ``center`` (m):
    ``x* = cx + a sin(w t)``, ``z* = cz + b sin(w t) cos(w t)``; a, b in m, w in rad/s."""

    amplitude_x: ArrayLike = 1.0
    amplitude_z: ArrayLike = 0.5
    frequency: ArrayLike = 0.5
    center: ArrayLike | tuple[float, float] = (0.0, 0.0)

    def __call__(self, t: Array) -> Array:
        """``[x*, z*]`` (2,) in m at the scalar time ``t`` (s)."""
        wt = self.frequency * t
        c = jnp.asarray(self.center)
        return jnp.stack([c[0] + self.amplitude_x * jnp.sin(wt),
                          c[1] + self.amplitude_z * jnp.sin(wt) * jnp.cos(wt)])


@pytree_dataclass
class CallableReference:
    """Wraps a user function ``fn(t) -> (x*, z*)`` written with ``jax.numpy``.

    ``fn`` must be hashable (a module-level function or a ``functools.partial`` of one) and
    differentiable four times; it is static metadata of the pytree.
    """

    fn: Any = static()

    def __call__(self, t: Array) -> Array:
        """``fn(t)``: ``[x*, z*]`` (2,) in m at the scalar time ``t`` (s)."""
        return jnp.asarray(self.fn(t))


def state_on_reference(reference: Any, gravity: float, t: float = 0.0) -> np.ndarray:
    """The state (6,) that lies exactly on ``reference`` at time ``t`` (s), attitude included.

    Differential flatness of eqs. (1)-(2) with d = 0: ``u1 sin(theta) = x*''``,
    ``u1 cos(theta) = g + z*''``, so ``theta* = atan2(x*'', g + z*'')`` and
    ``theta*' = (x*''' (g + z*'') - x*'' z*''') / ((g + z*'')^2 + x*''^2)``.
    """
    with jax.enable_x64(True):
        r = np.asarray(reference_derivatives(reference, np.float64(t)), dtype=float)
    ax, az = r[0, 2], gravity + r[1, 2]
    theta = math.atan2(ax, az)
    theta_dot = (r[0, 3] * az - ax * r[1, 3]) / (az * az + ax * ax)
    return np.array([r[0, 0], r[1, 0], theta, r[0, 1], r[1, 1], theta_dot])
