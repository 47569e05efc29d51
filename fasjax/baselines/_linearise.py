"""The linearisation of a closed loop about hover, and the stability checks built on it.

Hover at the origin: state ``s = 0`` (x = z = theta = 0, at rest), reference ``x* = z* = 0``
with all its derivatives zero, no disturbance, the plant of eq. (2) with the controller's
nominal g (so that the nominal model is exact). At this equilibrium ``u1 = g``, ``u2 = 0``.
The closed-loop matrix is the Jacobian of ``(s, c) -> (s', c')`` (plant state and the
controller's own state, e.g. integrators or observer states), obtained by forward-mode
automatic differentiation of the very ``step`` the rollout calls, in float64.

For a sample-and-hold controller (``Config.control_period = T``) the rollout holds ``u`` over
each period and advances the controller state by one Euler step; the matching discrete-time
loop is ``s+ = Phi s + Gamma u``, ``c+ = c + T c'`` with ``Phi = e^{A T}`` and
``Gamma = int_0^T e^{A tau} d tau B`` (the zero-order hold), and it is stable when every
eigenvalue lies inside the unit circle.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._plant import plant_rhs
from .._simulate import cast_tree
from ..errors import ConfigError

#: an eigenvalue with Re(lambda) >= -STABILITY_MARGIN (1/s) counts as not asymptotically stable
STABILITY_MARGIN = 1e-9


class HoverLinearisation(NamedTuple):
    """The closed loop linearised about hover (float64 NumPy arrays).

    Attributes:
        A: plant state matrix d s'/d s (6, 6). B: d s'/d u (6, 2).
        K_s, K_c: d u/d s (2, 6) and d u/d c (2, n_c).
        G_s, G_c: d c'/d s (n_c, 6) and d c'/d c (n_c, n_c).
        closed: the continuous-time closed-loop matrix (6 + n_c square).
        residual: max |(s', c')| at the equilibrium (should be ~0).
    """

    A: np.ndarray
    B: np.ndarray
    K_s: np.ndarray
    K_c: np.ndarray
    G_s: np.ndarray
    G_c: np.ndarray
    closed: np.ndarray
    residual: float


@jax.jit
def _jacobians(ctrl: Any, c0: Any, gravity: Any) -> tuple:
    """Equilibrium residual and the Jacobians at hover, as one compiled program (cached per
    controller structure), in the dtype of the (float64) inputs."""
    dtype = gravity.dtype
    flat_c, unravel = ravel_pytree(c0)
    flat_c = flat_c.astype(dtype)
    ref = jnp.zeros((2, 5), dtype)
    t0 = jnp.zeros((), dtype)
    s0 = jnp.zeros(6, dtype)

    def control(s: Any, cf: Any) -> tuple[Any, Any]:
        out = ctrl.step(unravel(cf), s, t0, ref)
        return out.u, ravel_pytree(out.dstate)[0].astype(dtype)

    def plant(s: Any, u: Any) -> Any:
        return plant_rhs(s, u, jnp.zeros(3, dtype), gravity)

    u0, dc0 = control(s0, flat_c)
    residual = jnp.max(jnp.abs(jnp.concatenate([plant(s0, u0), dc0])))
    A, B = jax.jacfwd(plant, argnums=(0, 1))(s0, u0)
    (K_s, K_c), (G_s, G_c) = jax.jacfwd(control, argnums=(0, 1))(s0, flat_c)
    return residual, A, B, K_s, K_c, G_s, G_c


def linearise_at_hover(controller: Any, gravity: float, hover_cstate: Any) -> HoverLinearisation:
    """Linearise plant (eq. 2, d = 0) + ``controller`` about hover at the origin.

    ``hover_cstate`` is the controller state at that equilibrium (e.g. zero integrators).
    """
    with jax.enable_x64(True):
        ctrl = cast_tree(controller, np.float64)
        c0 = cast_tree(hover_cstate, np.float64)
        n_c = int(ravel_pytree(c0)[0].shape[0])
        out = _jacobians(ctrl, c0, jnp.asarray(gravity, jnp.float64))
        residual, A, B, K_s, K_c, G_s, G_c = (np.asarray(m) for m in out)
    K_c, G_s, G_c = K_c.reshape(2, n_c), G_s.reshape(n_c, 6), G_c.reshape(n_c, n_c)
    closed = np.block([[A + B @ K_s, B @ K_c], [G_s, G_c]])
    return HoverLinearisation(A, B, K_s, K_c, G_s, G_c, closed, float(residual))


def sampled_closed_loop(lin: HoverLinearisation, period: float) -> np.ndarray:
    """The one-period map of the sample-and-hold loop (see the module docstring), shape
    (6 + n_c, 6 + n_c)."""
    n, m = lin.B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = lin.A * period
    aug[:n, n:] = lin.B * period
    with jax.enable_x64(True):
        E = np.asarray(jax.scipy.linalg.expm(jnp.asarray(aug)))
    Phi, Gamma = E[:n, :n], E[:n, n:]
    n_c = lin.G_c.shape[0]
    top = np.hstack([Phi + Gamma @ lin.K_s, Gamma @ lin.K_c])
    bottom = np.hstack([period * lin.G_s, np.eye(n_c) + period * lin.G_c])
    return np.vstack([top, bottom])


def check_hover_stability(what: str, controller: Any, gravity: float, hover_cstate: Any, *,
                          control_period: float | None = None,
                          hint: str = "") -> np.ndarray:
    """Raise ValueError unless ``controller``'s closed loop is asymptotically stable on its
    linearisation about hover; return the continuous-time closed-loop eigenvalues, shape
    (6 + n_c,) complex (n_c: the size of the controller's state).

    The message names the offending eigenvalue. With ``control_period`` the sampled loop is
    checked as well (eigenvalue modulus < 1).
    """
    lin = linearise_at_hover(controller, gravity, hover_cstate)
    if not lin.residual < 1e-8:
        raise ConfigError(f"{what}: hover at the origin is not an equilibrium of the closed loop "
                          f"(residual {lin.residual:.3g}); the controller's hover state is wrong")
    eig = np.linalg.eigvals(lin.closed)
    worst = eig[np.argmax(eig.real)]
    if not np.all(np.isfinite(eig)) or worst.real >= -STABILITY_MARGIN:
        raise ConfigError(
            f"{what}: the closed loop linearised about hover is not asymptotically stable: "
            f"eigenvalue {_fmt(worst)} 1/s has Re >= 0 (all eigenvalues: "
            f"{', '.join(_fmt(e) for e in sorted(eig, key=lambda e: -e.real))}).{hint}")
    if control_period is not None:
        z = np.linalg.eigvals(sampled_closed_loop(lin, control_period))
        zw = z[np.argmax(np.abs(z))]
        if not np.abs(zw) < 1.0:
            s_equiv = np.log(complex(zw)) / control_period
            raise ConfigError(
                f"{what}: the sample-and-hold loop (control_period = {control_period:g} s) "
                f"linearised about hover is unstable: eigenvalue {_fmt(zw)} of the one-period "
                f"map has modulus {abs(zw):.4g} >= 1 (equivalent to {_fmt(s_equiv)} 1/s). "
                f"Shorten control_period or slow the loop down.{hint}")
    return eig


def _fmt(value: complex) -> str:
    value = complex(value)
    if abs(value.imag) <= 1e-12 * max(1.0, abs(value.real)):
        return f"{value.real:.6g}"
    sign = "+" if value.imag >= 0 else "-"
    return f"{value.real:.6g}{sign}{abs(value.imag):.6g}j"
