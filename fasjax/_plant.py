"""The planar (3-DOF) quadrotor: equations (1) and (2) of the paper.

State ``s = (x, z, theta, xdot, zdot, thetadot)`` in m, m, rad, m/s, m/s, rad/s.
Inputs ``u1 = (f1 + f2)/m`` (normalised thrust, m/s^2) and ``u2 = (f2 - f1)/J``
(normalised torque, rad/s^2). Disturbances ``d = (d1, d2, d3)`` in m/s^2, m/s^2, rad/s^2.
"""

from __future__ import annotations

from typing import Any, cast

import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._math import sincos
from ._pytree import pytree_dataclass
from .errors import ConfigError, ConfigTypeError

STATE_NAMES: tuple[str, ...] = ("x", "z", "theta", "xdot", "zdot", "thetadot")
INPUT_NAMES: tuple[str, ...] = ("u1", "u2")


@pytree_dataclass
class PlantParams:
    """Physical parameters of the quadrotor.

    Attributes:
        mass: vehicle mass m in kg.
        inertia: pitch moment of inertia J in kg m^2 (the arm length is absorbed, as in eq. 1).
        gravity: gravitational acceleration g in m/s^2.

    Each field may be a scalar or an array with a leading batch axis (model mismatch sweeps).
    Given as Python numbers or NumPy arrays, each must be finite and > 0 everywhere
    (:class:`~fasjax.errors.ConfigError` otherwise, as for :class:`fasjax.Config`); traced
    and JAX-array values are not inspected.
    """

    mass: ArrayLike = 1.0
    inertia: ArrayLike = 0.01
    gravity: ArrayLike = 9.8

    def __post_init__(self) -> None:
        for name, unit in (("mass", "kg"), ("inertia", "kg m^2"), ("gravity", "m/s^2")):
            _check_positive(name, getattr(self, name), unit)


def _check_positive(name: str, value: Any, unit: str) -> None:
    """Refuse a concrete (Python or NumPy) value that is not finite and > 0 everywhere;
    anything else (a tracer, a JAX array, a placeholder leaf of a tree operation) passes."""
    if isinstance(value, bool) or isinstance(value, np.ndarray | np.generic) and \
            value.dtype == np.bool_:
        raise ConfigTypeError(f"PlantParams.{name} must be a number in {unit}, got {value!r}")
    if isinstance(value, int | float):
        try:
            arr = np.asarray(float(value))
        except OverflowError:
            arr = np.asarray(np.inf)
    elif isinstance(value, np.ndarray | np.generic) and (
            np.issubdtype(value.dtype, np.integer) or np.issubdtype(value.dtype, np.floating)):
        arr = np.asarray(value)
    else:
        return
    bad = ~(np.isfinite(arr) & (arr > 0))
    if np.any(bad):
        where = f" (entry {np.argwhere(bad)[0].tolist()})" if arr.ndim else ""
        raise ConfigError(f"PlantParams.{name} must be finite and > 0 {unit} everywhere, got "
                          f"{float(arr[bad].ravel()[0])!r}{where}")


def thrusts_from_inputs(u: Array, mass: ArrayLike, inertia: ArrayLike) -> tuple[Array, Array]:
    """Rotor thrusts (f1, f2) in N, each of shape ``u.shape[:-1]``, for normalised inputs
    u = (u1, u2) of shape (..., 2).

    Inverts the definitions below eq. (1): ``f1 = (m u1 - J u2)/2``, ``f2 = (m u1 + J u2)/2``.
    """
    return thrusts_from_u1_u2(u[..., 0], u[..., 1], mass, inertia)


def thrusts_from_u1_u2(u1: Array, u2: Array, mass: ArrayLike,
                       inertia: ArrayLike) -> tuple[Array, Array]:
    """:func:`thrusts_from_inputs` on the two inputs as separate arrays (N)."""
    # NumPy's stubs type a NumPy scalar times a JAX array as an ndarray; it is a JAX array
    thrust = cast(Array, mass * u1)
    torque = cast(Array, inertia * u2)
    return 0.5 * (thrust - torque), 0.5 * (thrust + torque)


def inputs_from_thrusts(f1: ArrayLike, f2: ArrayLike, mass: ArrayLike,
                        inertia: ArrayLike) -> Array:
    """Normalised inputs (u1, u2), shape ``f1.shape + (2,)``, for rotor thrusts f1, f2 in N
    (definitions below eq. 1)."""
    f1 = jnp.asarray(f1)
    f2 = jnp.asarray(f2)
    return jnp.stack([(f1 + f2) / mass, (f2 - f1) / inertia], axis=-1)


def plant_rhs_thrusts(state: Array, f1: Array, f2: Array, d: Array,
                      plant: PlantParams) -> Array:
    """Time derivative (6,) of the state (6,) under rotor thrusts f1, f2 (N) and disturbance
    ``d`` (3,): equation (1).

    ``xddot = (f1+f2)/m sin(theta) + d1``, ``zddot = (f1+f2)/m cos(theta) - g + d2``,
    ``thetaddot = (f2-f1)/J + d3``. ``plant`` holds the *true* mass, inertia and gravity.
    """
    return jnp.stack(plant_rows_thrusts(state, f1, f2, d, plant))


def plant_rows_thrusts(state: Any, f1: Array, f2: Array, d: Array,
                       plant: PlantParams) -> tuple[Array, ...]:
    """Equation (1) as six separate rows: ``state`` is any sequence of the six components
    (e.g. a tuple of batch rows); returns (xdot, zdot, thetadot, xddot, zddot, thetaddot)."""
    return plant_rows_collective(state, f1 + f2, f2 - f1, d, plant)


def plant_rows_collective(state: Any, thrust: Array, torque: Array, d: Array,
                          plant: PlantParams) -> tuple[Array, ...]:
    """Equation (1) in the rotors' collective thrust ``f1 + f2`` (N) and differential thrust
    ``f2 - f1`` (N, the pitch torque with the arm absorbed), as six rows (see
    :func:`plant_rows_thrusts`).

    Under the thrusts that the nominal model allocates for commanded (u1, u2)
    (:func:`thrusts_from_u1_u2`) these are ``m_nominal u1`` and ``J_nominal u2``: the
    closed loop passes them directly instead of forming f1 and f2 and adding them again
    (the same values up to rounding; the structured adjoint's backward step reads fewer arrays).
    """
    sin_t, cos_t = sincos(state[2])
    a_thrust = thrust / plant.mass
    return (
        state[3],
        state[4],
        state[5],
        a_thrust * sin_t + d[0],
        a_thrust * cos_t - plant.gravity + d[1],
        torque / plant.inertia + d[2],
    )


def plant_rhs(state: Array, u: Array, d: Array, gravity: ArrayLike) -> Array:
    """Time derivative (6,) of the state (6,) under normalised inputs u = (u1, u2) and
    disturbance ``d`` (3,): equation (2)."""
    sin_t, cos_t = sincos(state[2])
    return jnp.stack([
        state[3],
        state[4],
        state[5],
        u[0] * sin_t + d[0],
        u[0] * cos_t - gravity + d[1],
        u[1] + d[2],
    ])
