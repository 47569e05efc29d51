"""Vectorisable sine and cosine for the rollout's inner loop.

XLA's CPU ``sin``/``cos`` cost several times a polynomial's evaluation, and the closed loop
evaluates some thirty of them per trajectory-step, so they would dominate the rollout's time.
These versions reduce the argument by the nearest multiple of 2 pi (Cody-Waite, 2 pi
split in three parts) and evaluate Taylor polynomials on [-pi, pi] of a degree chosen for the
dtype: errors of a few ulp for |x| up to ~1e4 (the tests compare them with NumPy's).

There are deliberately no quadrant branches: the compiler may duplicate the reduction into
several fused loops and round a tie differently in each; with one polynomial valid a little
beyond [-pi, pi], either choice of the multiple gives the same value. The functions are
ordinary jax.numpy code, so they batch like any other operation; they differentiate by the
rule d sin = cos dx, d cos = -sin dx (``jax.custom_jvp``, at every order, in forward and
reverse mode) instead of through the polynomials, whose Horner steps each tangent would
otherwise traverse and reverse mode would store.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

# 2 pi = P1 + P2 + P3, P1 and P2 with few significant bits so that k * P1 and k * P2 are exact
# for the |k| that occur (float64: 2 x fdlibm's pi/2 split; float32: 9 and 12 bits)
_SPLIT = {
    "float64": (6.28318530693650245667, 2.43084020252158639064e-10,
                8.08906499484466582320e-21),
    "float32": (6.28125, 1.9354820251464844e-3, -1.748455600074497e-7),
}
#: Taylor terms: the first omitted one, at |r| = pi + 0.01, is below 1/100 of the dtype's eps
_N_TERMS = {"float64": 15, "float32": 10}


def _taylor(r2: Array, n: int, odd: bool) -> Array:
    """sum_k (-1)^k r^(2k) / (2k + odd)!, k = 0..n-1 (Horner in r^2)."""
    coeffs = [(-1.0) ** k / math.factorial(2 * k + (1 if odd else 0)) for k in range(n)]
    acc = jnp.full_like(r2, coeffs[-1])
    for c in reversed(coeffs[:-1]):
        acc = acc * r2 + c
    return acc


def _reduce(x: Array) -> tuple[Array, str]:
    name = "float64" if x.dtype == jnp.float64 else "float32"
    p1, p2, p3 = _SPLIT[name]
    k = jnp.round(x * (1.0 / (2.0 * math.pi)))
    return ((x - k * p1) - k * p2) - k * p3, name


def _computed_once(v: Array, x: Array) -> Array:
    """``v`` divided by one (NaN where ``x`` is NaN): the same value, which XLA keeps.

    XLA's CPU compiler copies a cheap elementwise computation into every fused loop that
    consumes it, but not a division, which it counts as expensive: the division makes it
    compute a polynomial once per point and store it, where it would otherwise recompute it
    inside each consumer (the controller's and the plant's several uses of sin and cos of theta,
    the stored RK4 stage points of the structured adjoint). Exact: v / 1 == v, and NaN
    stays NaN.
    """
    return v / jnp.where(jnp.isnan(x), jnp.nan, 1.0).astype(v.dtype)


@jax.custom_jvp
def _sincos(x: Array) -> tuple[Array, Array]:
    r, name = _reduce(x)
    r2 = r * r
    n = _N_TERMS[name]
    s, c = r * _taylor(r2, n, odd=True), _taylor(r2, n, odd=False)
    return _computed_once(s, x), _computed_once(c, x)


@_sincos.defjvp
def _sincos_jvp(primals: tuple[Array], tangents: tuple[Array]) -> tuple[tuple, tuple]:
    # d sin = cos dx, d cos = -sin dx: differentiating the polynomials instead would carry
    # each tangent through all the Horner steps (and store each step for reverse mode);
    # calling _sincos again keeps the rule in force at every order
    (x,), (dx,) = primals, tangents
    s, c = _sincos(x)
    return (s, c), (c * dx, -s * dx)


def sincos(x: ArrayLike) -> tuple[Array, Array]:
    """(sin x, cos x) for real x (radians), each of the shape of ``x``."""
    return _sincos(jnp.asarray(x))


def sin(x: ArrayLike) -> Array:
    """sin x (radians), see :func:`sincos`."""
    return sincos(x)[0]


def cos(x: ArrayLike) -> Array:
    """cos x (radians), see :func:`sincos`."""
    return sincos(x)[1]
