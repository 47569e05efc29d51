"""The properties ``fasjax falsify`` tries to break, each a margin computed from the
rollout's metrics: the search maximises ``objective = value / threshold``, and a
trajectory falsifies the property when its exact objective exceeds 1 (or when it fails:
|theta| at its limit, a singular law, divergence).

Each property has two values per trajectory: the exact one (the maximum over the window, as
the report gives it) and a smooth one for the gradient (the power mean of
``Options.smooth_p``; :func:`fasjax._metrics.smooth_max_value`), which is below the exact
maximum and tends to it as the exponent grows.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax.numpy as jnp
from jax import Array

#: name -> (what it measures, unit of its value ("" for a ratio), diagnostics level it needs)
PROPERTIES: dict[str, tuple[str, str, str]] = {
    "max_abs_ex": ("max |x - x*| over t >= t_start", "m", "basic"),
    "max_abs_ez": ("max |z - z*| over t >= t_start", "m", "basic"),
    "rms_ex": ("RMS of x - x* over t >= t_start", "m", "basic"),
    "rms_ez": ("RMS of z - z* over t >= t_start", "m", "basic"),
    "input_bound": ("max(peak |u1| / u1_max, peak |u2| / u2_max) over the horizon", "",
                    "basic"),
    "theorem1_z": ("max_t V_z(t) / envelope_z(t) of eq. (34)", "", "basic"),
    "theorem1_x": ("max_t V_x(t) / envelope_x(t) of eq. (34)", "", "lyapunov"),
    "divergence": ("max |theta| / theta_limit over the horizon", "", "basic"),
}
#: the channel whose Assumption 2 term a Theorem 1 property restricts
ASSUMPTION2_CHANNEL: dict[str, str] = {"theorem1_z": "z", "theorem1_x": "x"}


@dataclasses.dataclass(frozen=True)
class Property:
    """One property to falsify.

    Attributes:
        name: one of :data:`PROPERTIES`.
        threshold: the bound the property claims, in the value's unit (m for errors; 1 for
            the ratios, the input bound and divergence).
        t_start: s, where the window of the error properties begins (after the transient).
        assumption2: for a Theorem 1 property, search only disturbances that satisfy
            Assumption 2 along their own trajectory in the property's channel
            (``psi_z_max <= rho2``, ``psi_x_max <= rho1``): by a penalty in the search, checked
            exactly for the report; the vehicle is then the nominal one (model mismatch lies
            outside the theorem's premises).
        penalty: weight of the Assumption 2 penalty (per unit of relative excess).
    """

    name: str
    threshold: float
    t_start: float = 0.0
    assumption2: bool = False
    penalty: float = 10.0

    @property
    def diagnostics(self) -> str:
        level = PROPERTIES[self.name][2]
        if self.assumption2 and ASSUMPTION2_CHANNEL.get(self.name) == "x":
            return "lyapunov"
        return level

    @property
    def label(self) -> str:
        return self.name + ("_assumption2" if self.assumption2 else "")

    @property
    def unit(self) -> str:
        return PROPERTIES[self.name][1]


def property_values(prop: Property, metrics: Mapping[str, Array], u_max: Array,
                    theta_limit: Array) -> tuple[Array, Array]:
    """``(smooth, exact)`` values of the property per trajectory, in its unit."""
    m = metrics
    if prop.name in ("max_abs_ex", "max_abs_ez"):
        return m[f"smooth_{prop.name}_tail"], m[f"{prop.name}_tail"]
    if prop.name in ("rms_ex", "rms_ez"):
        return m[f"{prop.name}_tail"], m[f"{prop.name}_tail"]
    if prop.name == "input_bound":
        smooth = jnp.maximum(m["smooth_peak_u1"] / u_max[0], m["smooth_peak_u2"] / u_max[1])
        exact = jnp.maximum(m["peak_u1"] / u_max[0], m["peak_u2"] / u_max[1])
        return smooth, exact
    if prop.name in ("theorem1_z", "theorem1_x"):
        key = f"theorem1_ratio_{prop.name[-1]}"
        return m[key], m[key]
    if prop.name == "divergence":
        v = m["max_abs_theta"] / theta_limit
        return v, v
    raise KeyError(prop.name)


def assumption2_excess(prop: Property, metrics: Mapping[str, Array],
                       rho: Array) -> Array:
    """The relative excess of Assumption 2's term in the property's channel over its bound
    (0 where the assumption holds along the trajectory), per trajectory."""
    channel = ASSUMPTION2_CHANNEL[prop.name]
    psi = metrics["psi_z_max"] if channel == "z" else metrics["psi_x_max"]
    bound = rho[1] if channel == "z" else rho[0]
    return jnp.maximum(psi / bound - 1.0, jnp.zeros_like(psi))


def objectives(prop: Property, metrics: Mapping[str, Array], u_max: Array, rho: Array,
               theta_limit: Array) -> tuple[Array, Array, Array]:
    """``(smooth, exact, admissible)`` objectives per trajectory: value / threshold; the
    smooth one minus the Assumption 2 penalty; the exact one +inf for a failed trajectory
    (a counterexample whatever the margin). ``admissible``: the trajectory's disturbance is
    one the search may report (Assumption 2 holds where the property asks for it)."""
    smooth, exact = property_values(prop, metrics, u_max, theta_limit)
    t = jnp.asarray(prop.threshold, smooth.dtype)
    smooth, exact = smooth / t, exact / t
    failed = metrics["failed"]
    exact = jnp.where(failed, jnp.inf, exact)
    admissible = jnp.ones_like(failed)
    if prop.assumption2:
        excess = assumption2_excess(prop, metrics, rho)
        smooth = smooth - prop.penalty * excess
        admissible = excess <= 0
    return smooth, exact, admissible
