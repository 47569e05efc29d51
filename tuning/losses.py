"""Composable loss terms, in the spirit of optax: each term is one small piece.

A :class:`Term` maps the per-trajectory metrics of a rollout (``fasjax.METRIC_DOCS``) to one
value per trajectory; :func:`combine` weighs and sums the terms and reduces the batch (mean,
or a smooth maximum). Every term is differentiable in the gains (maxima by subgradient), so
the whole loss can be differentiated through the rollout::

    loss = combine([ise(1.0), input_excess(1.0), negative_thrust(1.0), failure(10.0)])
    value, parts = loss(metrics, context)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import jax.numpy as jnp
from jax import Array

from fasjax import _spec
from fasjax.errors import SpecError, SpecTypeError


class Context(NamedTuple):
    """What terms may need besides the metrics: u_max = (|u1|, |u2|) bounds (m/s^2, rad/s^2);
    the hover thrust per rotor m g / 2 (N), the scale of the thrust penalty; the error scale
    (m) that normalises the tracking terms; each trajectory's squared initial tracking error
    (B,) (m^2); and the factor ``N^(1/p)`` that turns the smooth input peaks (power means
    over N samples) into upper bounds of the peaks."""

    u_max: tuple[float, float] = (50.0, 50.0)
    hover_thrust: float = 4.9
    error_scale: float = 0.01
    initial_error_sq: Any = 0.0
    peak_factor: float = 1.0


class Term(NamedTuple):
    """A weighted loss term: ``weight * fn(metrics, context)`` per trajectory."""

    name: str
    weight: float
    fn: Callable[[Mapping[str, Array], Context], Array]


def _f(metrics: Mapping[str, Array], name: str) -> Array:
    return jnp.asarray(metrics[name]).astype(jnp.float64 if _x64() else jnp.float32)


def _x64() -> bool:
    return jnp.zeros(()).dtype == jnp.float64


def _relu(a: Array) -> Array:
    return jnp.maximum(a, jnp.zeros_like(a))


def ise(weight: float = 1.0) -> Term:
    """Mean squared tracking error rms_ex^2 + rms_ez^2 (m^2): the integrated squared error
    of x and z divided by the horizon."""
    return Term("ise", float(weight),
                lambda m, c: _f(m, "rms_ex") ** 2 + _f(m, "rms_ez") ** 2)


def tail_rms(weight: float = 1.0) -> Term:
    """The post-transient tracking error, normalised: ``(rms_ex_tail^2 + rms_ez_tail^2) /
    error_scale^2`` over [t_settle, T] (dimensionless: 1 for a 1 cm RMS at the default
    scale). What disturbance rejection and steady tracking cost."""
    def fn(m: Mapping[str, Array], c: Context) -> Array:
        return (_f(m, "rms_ex_tail") ** 2 + _f(m, "rms_ez_tail") ** 2) / c.error_scale ** 2
    return Term("tail_rms", float(weight), fn)


def transient(weight: float = 1.0) -> Term:
    """The tracking error over the whole horizon relative to where the trajectory started:
    ``(rms_ex^2 + rms_ez^2) / (e0^2 + error_scale^2)`` with e0 the initial tracking error, so
    that a start 1 m off the reference and a start on it weigh alike (dimensionless)."""
    def fn(m: Mapping[str, Array], c: Context) -> Array:
        scale = jnp.asarray(c.initial_error_sq) + c.error_scale ** 2
        return (_f(m, "rms_ex") ** 2 + _f(m, "rms_ez") ** 2) / scale
    return Term("transient", float(weight), fn)


def tail_ise(weight: float = 1.0) -> Term:
    """Mean squared tracking error over the second half of the horizon (m^2): the
    steady-state part, without the initial transient."""
    return Term("tail_ise", float(weight),
                lambda m, c: _f(m, "rms_ex_tail") ** 2 + _f(m, "rms_ez_tail") ** 2)


def max_error(weight: float = 1.0) -> Term:
    """Largest errors max|x - x*| + max|z - z*| (m) (a maximum: differentiated by its
    subgradient, the value at the worst instant)."""
    return Term("max_error", float(weight),
                lambda m, c: _f(m, "max_abs_ex") + _f(m, "max_abs_ez"))


def input_excess(weight: float = 1.0) -> Term:
    """Squared relative excess of the input peaks over Assumption 2's bounds,
    ``(max(|u1| - 50, 0)/50)^2 + (max(|u2| - 50, 0)/50)^2`` (dimensionless)."""
    def fn(m: Mapping[str, Array], c: Context) -> Array:
        e1 = _relu(_f(m, "peak_u1") - c.u_max[0]) / c.u_max[0]
        e2 = _relu(_f(m, "peak_u2") - c.u_max[1]) / c.u_max[1]
        return e1 * e1 + e2 * e2
    return Term("input_excess", float(weight), fn)


def negative_thrust(weight: float = 1.0) -> Term:
    """Squared relative negative rotor thrust ``(max(-min(f1, f2), 0) / (m g/2))^2``: a rotor
    cannot pull (dimensionless)."""
    def fn(m: Mapping[str, Array], c: Context) -> Array:
        neg = _relu(-_f(m, "min_thrust")) / c.hover_thrust
        return neg * neg
    return Term("negative_thrust", float(weight), fn)


def failure(weight: float = 10.0) -> Term:
    """1 for a failed trajectory (|theta| at its limit, singular law, divergence), else 0. Its
    gradient is zero; it makes failures show in the value and in the comparisons."""
    return Term("failure", float(weight), lambda m, c: _f(m, "failed"))


#: every term by name (the spec's [loss] table names them)
TERMS: dict[str, Callable[[float], Term]] = {
    "tail_rms": tail_rms, "transient": transient, "ise": ise, "tail_ise": tail_ise,
    "max_error": max_error, "input_excess": input_excess, "negative_thrust": negative_thrust,
    "failure": failure,
}


def input_bound_excess(metrics: Mapping[str, Array], ctx: Context) -> Array:
    """The input-bound constraint g <= 0 per trajectory: ``max(P1/u1_max, P2/u2_max) - 1``
    with P the smooth peaks scaled to upper bounds of the peaks (``peak_factor``), so that
    g <= 0 guarantees |u1| <= u1_max and |u2| <= u2_max at every sample."""
    p1 = _f(metrics, "smooth_peak_u1") * ctx.peak_factor / ctx.u_max[0]
    p2 = _f(metrics, "smooth_peak_u2") * ctx.peak_factor / ctx.u_max[1]
    return jnp.maximum(p1, p2) - 1.0


def augmented_lagrangian(g: Array, multipliers: Array, rho: float) -> Array:
    """The Powell-Hestenes-Rockafellar term of the constraints g_i <= 0, averaged:
    ``mean((max(0, lambda_i + rho g_i)^2 - lambda_i^2) / (2 rho))``; with every multiplier 0
    it is the quadratic penalty ``rho/2 mean(max(0, g_i)^2)``."""
    lam = jnp.asarray(multipliers, g.dtype)
    return jnp.mean((_relu(lam + rho * g) ** 2 - lam ** 2) / (2.0 * rho))
REDUCTIONS: tuple[str, ...] = ("mean", "smooth_max")


def get_term(name: str, weight: float) -> Term:
    """The term ``name`` with ``weight`` (ValueError naming the nearest known term)."""
    if name not in TERMS:
        raise _spec.unknown("loss term", name, TERMS)
    try:
        w = float(weight)
    except (TypeError, ValueError):
        raise SpecTypeError(f"loss weight of {name!r} must be a number, got {weight!r}") from None
    if not (w >= 0 and w < float("inf")):
        raise SpecError(f"loss weight of {name!r} must be finite and >= 0, got {weight!r}")
    return TERMS[name](w)


class Loss(NamedTuple):
    """Weighted sum of terms, reduced over the batch.

    ``reduce``: "mean", or "smooth_max" ``T log mean exp(l_i / T)`` with temperature ``T``
    (in loss units): between the mean (T large) and the worst trajectory (T -> 0).
    """

    terms: tuple[Term, ...]
    reduce: str = "mean"
    temperature: float = 0.1

    def per_trajectory(self, metrics: Mapping[str, Array], ctx: Context) -> Array:
        """The loss of each trajectory, shape (B,)."""
        total = self.terms[0].weight * self.terms[0].fn(metrics, ctx)
        for t in self.terms[1:]:
            total = total + t.weight * t.fn(metrics, ctx)
        return total

    def __call__(self, metrics: Mapping[str, Array],
                 ctx: Context) -> tuple[Array, dict[str, Array]]:
        """``(value, parts)``: the scalar loss and each weighted term's batch mean."""
        per = self.per_trajectory(metrics, ctx)
        if self.reduce == "mean":
            value = jnp.mean(per)
        else:
            T = self.temperature
            b = jnp.asarray(per.shape[0], per.dtype)
            value = T * (jax_logsumexp(per / T) - jnp.log(b))
        parts = {t.name: jnp.mean(t.weight * t.fn(metrics, ctx)) for t in self.terms}
        return value, parts


def jax_logsumexp(a: Array) -> Array:
    """log sum exp, stable."""
    m = jnp.max(a)
    return m + jnp.log(jnp.sum(jnp.exp(a - m)))


def combine(terms: Sequence[Term], reduce: str = "mean", temperature: float = 0.1) -> Loss:
    """Combine terms into a :class:`Loss` (``reduce`` in :data:`REDUCTIONS`)."""
    terms = tuple(terms)
    if not terms:
        raise SpecError("the loss needs at least one term; known terms: " + ", ".join(TERMS))
    if len({t.name for t in terms}) != len(terms):
        raise SpecError(f"each loss term may appear once, got {[t.name for t in terms]}")
    if reduce not in REDUCTIONS:
        raise _spec.unknown("loss reduction", reduce, REDUCTIONS)
    if not (isinstance(temperature, int | float) and 0 < temperature < float("inf")):
        raise SpecError(f"temperature must be a number > 0, got {temperature!r}")
    return Loss(terms, reduce, float(temperature))


def from_weights(weights: Mapping[str, Any], reduce: str = "mean",
                 temperature: float = 0.1) -> Loss:
    """A loss from ``{term name: weight}`` (terms with weight 0 are dropped)."""
    terms = [get_term(k, v) for k, v in weights.items()]
    return combine([t for t in terms if t.weight > 0], reduce, temperature)
