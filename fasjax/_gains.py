"""Gain design: Lemma 2 (eqs. 23-25), Condition 1, the Lyapunov matrix P (eq. 28),
P_L (eq. 30) and the robust compensator gain (rho^2 / 4 eps) P_L^T (eqs. 7, 9, 19, 21).

Every function here is written in ``jax.numpy`` so that gradients flow from the closed-loop
eigenvalues, mu and eps to the feedback gains; the ``check_*`` functions run on concrete
values before anything is compiled and raise :class:`~fasjax.errors.ConfigError` (a
``ValueError``) with a sentence saying what to do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, cast

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._config import GAIN_METHODS, P_METHODS, Config
from ._pytree import pytree_dataclass, static
from .errors import ConfigError


def companion(gains: ArrayLike) -> Array:
    """The matrix Phi(A_{0~n-1}) of Section 2.1 for a single-input chain (r = 1), shape (n, n).

    ``gains = [A_0, ..., A_{n-1}]``, shape (n,); Phi has ones on the superdiagonal and
    ``-gains`` as its last row, so that ``e' = Phi e`` is
    ``e^(n) + A_{n-1} e^(n-1) + ... + A_0 e = 0``.
    """
    a = jnp.asarray(gains)
    n = a.shape[-1]
    upper = jnp.eye(n, k=1, dtype=a.dtype)[:-1]
    return jnp.concatenate([upper, -a[None, :]], axis=0)


def pole_matrix(poles: ArrayLike) -> Array:
    """The eigenvalue matrix F = diag(poles) of Lemma 2, shape (n, n) from poles of shape (n,)
    (complex if any pole is complex)."""
    return jnp.diag(jnp.asarray(poles))


def _common(Z: ArrayLike, F: ArrayLike) -> tuple[Any, Any, Any]:
    """Z as a row and F in a common dtype, with the array module to use: NumPy for NumPy
    input (the checks that run before anything is traced), jax.numpy otherwise.

    Typed ``Any``: the arrays are NumPy or JAX arrays according to that module.
    """
    xp = np if isinstance(Z, np.ndarray | list | tuple) and isinstance(F, np.ndarray) else jnp
    Z = xp.atleast_2d(xp.asarray(Z))
    F = xp.asarray(F)
    dtype = np.promote_types(Z.dtype, F.dtype)
    return Z.astype(dtype), F.astype(dtype), xp


def lemma2_V(Z: ArrayLike, F: ArrayLike) -> Array | np.ndarray:
    """V(Z, F) = [Z; Z F; ...; Z F^{n-1}] of eq. (24), shape (n, n) (r = 1: Z is a row of
    length n, F is (n, n)); a NumPy array for NumPy input, a JAX array otherwise."""
    row, mat, xp = _common(Z, F)
    rows = [row]
    for _ in range(mat.shape[0] - 1):
        rows.append(rows[-1] @ mat)
    return xp.concatenate(rows, axis=0)


def lemma2_gains(Z: ArrayLike, F: ArrayLike) -> Array:
    """A_{0~n-1} = -Z F^n V^{-1}(Z, F), eq. (23), shape (n,) from Z of shape (n,) and F of
    shape (n, n); requires det V != 0 (eq. 25).

    For a single-input chain the result does not depend on Z and equals the coefficients of
    the characteristic polynomial of F (lowest order first, leading 1 dropped).
    """
    row, mat, _ = _common(Z, F)
    V = lemma2_V(row, mat)
    ZFn = row @ jnp.linalg.matrix_power(mat, mat.shape[0])
    # row vector times V^{-1}: solve V^T a^T = -(Z F^n)^T
    a = -jnp.linalg.solve(V.T, ZFn.T)[:, 0]
    return jnp.real(a) if jnp.iscomplexobj(a) else a


def characteristic_coefficients(poles: ArrayLike) -> Array:
    """Coefficients [c_0, ..., c_{n-1}] of prod_i (s - p_i) = s^n + c_{n-1} s^{n-1} + ... + c_0,
    shape (n,) from poles of shape (n,).

    The independent route to the same gains as Lemma 2 for r = 1 (and the only one when a
    pole is repeated, since then V of eq. 24 is singular for a diagonal F).
    """
    p = jnp.asarray(poles)
    coeffs = jnp.ones((1,), dtype=p.dtype)  # highest order first
    for k in range(p.shape[0]):
        coeffs = jnp.concatenate([coeffs, jnp.zeros((1,), p.dtype)]) - p[k] * jnp.concatenate(
            [jnp.zeros((1,), p.dtype), coeffs])
    c = coeffs[::-1][:-1]
    return jnp.real(c) if jnp.iscomplexobj(c) else c


def condition1_margin(poles: ArrayLike, mu: ArrayLike) -> Array:
    """``max_i Re(lambda_i) + mu/2``, a scalar from poles of shape (n,): Condition 1
    (Re lambda_i < -mu/2) holds iff it is < 0."""
    return jnp.max(jnp.real(jnp.asarray(poles))) + 0.5 * mu


def lyapunov_P(Phi: ArrayLike, mu: ArrayLike, Q: ArrayLike) -> Array:
    """P > 0 solving ``(Phi + mu/2 I)^T P + P (Phi + mu/2 I) = -Q``, hence eq. (28):
    ``Phi^T P + P Phi = -mu P - Q <= -mu P``.

    Solved as a Kronecker-product linear system inside JAX, so it is differentiable in
    Phi (the gains) and mu. Needs Condition 1 (Phi + mu/2 I Hurwitz). Phi and Q are (n, n),
    and so is P.
    """
    Phi = jnp.asarray(Phi)
    n = Phi.shape[0]
    eye = jnp.eye(n, dtype=Phi.dtype)
    M = Phi + 0.5 * mu * eye
    # vec(M^T P + P M) = (I kron M^T + M^T kron I) vec(P)   (row-major vec)
    lhs = jnp.kron(M.T, eye) + jnp.kron(eye, M.T)
    p = jnp.linalg.solve(lhs, -jnp.reshape(jnp.asarray(Q, Phi.dtype), (n * n,)))
    P = jnp.reshape(p, (n, n))
    return 0.5 * (P + P.T)


def eigvec_P(V: ArrayLike) -> Array:
    """P = V^{-H} V^{-1} from Lemma 2's V (Phi = V F V^{-1}); it satisfies eq. (28) for any
    mu <= 2 min_i |Re lambda_i|, since Phi^T P + P Phi = V^{-H} 2 Re(F) V^{-1}. V and P are
    (n, n)."""
    W = jnp.linalg.inv(jnp.asarray(V))
    P = jnp.conj(W.T) @ W
    P = jnp.real(P) if jnp.iscomplexobj(P) else P
    return 0.5 * (P + P.T)


def p_last_column(P: ArrayLike) -> Array:
    """P_L = P [0; I_r] = P_n, eq. (30): the last block column of P (r = 1: shape (n,) from P
    of shape (n, n))."""
    return jnp.asarray(P)[:, -1]


def compensator_gain(P: ArrayLike, rho: ArrayLike, epsilon: ArrayLike) -> Array:
    """The robust compensator's feedback row ``(rho^2 / (4 eps)) P_L^T`` of eqs. (7), (19).

    The compensator adds ``-(rho^2/4 eps) P_L^T e`` to the designed highest derivative, so the
    effective feedback row is ``K = A + (rho^2/4 eps) P_L^T`` (``rho`` in the channel's
    disturbance units, ``eps`` > 0 the size of the ultimate bound). P is (n, n), the row (n,).
    """
    # NumPy's stubs type a NumPy scalar times a JAX array as an ndarray; it is a JAX array.
    return cast(Array, (rho * rho / (4.0 * epsilon)) * p_last_column(P))


@pytree_dataclass
class ChannelGains:
    """Designed gains of one subsystem (x: n = 4, z: n = 2).

    Attributes:
        poles: closed-loop eigenvalues of F (1/s), shape (n,).
        A: Lemma 2 feedback row A_{0~n-1}, shape (n,) (units 1/s^(n-k)).
        P: Lyapunov matrix P(A), shape (n, n).
        K: effective feedback row A + (rho^2/4eps) P_L^T when robust, else A.
        rho: bound on the channel's lumped disturbance.
        epsilon: the channel's compensator parameter eps > 0 (units of V).
    """

    poles: Array
    A: Array
    P: Array
    K: Array
    rho: Array
    epsilon: Array


@pytree_dataclass
class FASGains:
    """The complete design: both channels plus the certificate parameters mu and eps.

    ``epsilon`` is as designed: one value for both channels, or the pair (eps_x, eps_z);
    each channel's own is ``x.epsilon``, ``z.epsilon``. ``robust`` and ``p_method`` are static
    metadata.
    """

    x: ChannelGains
    z: ChannelGains
    mu: Array
    epsilon: Array
    robust: bool = static(default=True)
    p_method: str = static(default="lyapunov")

    @property
    def bound(self) -> Array:
        """Theorem 1's corrected ultimate bound on V = e^T P e / 2: eps/mu (e^T P e <= 2 eps/mu);
        a pair (x, z) when the channels have their own eps."""
        return self.epsilon / self.mu


def design_channel(poles: ArrayLike, Z: ArrayLike, mu: ArrayLike, epsilon: ArrayLike,
                   rho: ArrayLike, *, robust: bool = True, p_method: str = "lyapunov",
                   q: ArrayLike = 1.0, gain_method: str = "lemma2",
                   Q: ArrayLike | None = None) -> ChannelGains:
    """Design one channel: Lemma 2 gains, P by ``p_method``, and the compensated row K.

    ``poles`` and ``Z`` have shape (n,); ``mu``, ``epsilon``, ``rho`` and ``q`` are scalars;
    ``Q`` (n, n), symmetric positive definite, is the Lyapunov equation's weight (default
    ``q I``).
    """
    poles = jnp.asarray(poles)
    F = pole_matrix(poles)
    if gain_method == "lemma2":
        A = lemma2_gains(Z, F)
    elif gain_method == "polynomial":
        A = characteristic_coefficients(poles)
    else:
        raise ConfigError(f"gain_method must be one of {GAIN_METHODS}, got {gain_method!r}")
    n = A.shape[0]
    if p_method == "lyapunov":
        W = q * jnp.eye(n, dtype=A.dtype) if Q is None else jnp.asarray(Q, A.dtype)
        P = lyapunov_P(companion(A), mu, W)
    elif p_method == "eigvec":
        P = eigvec_P(lemma2_V(Z, F)).astype(A.dtype)
    else:
        raise ConfigError(f"p_method must be one of {P_METHODS}, got {p_method!r}")
    K = A + compensator_gain(P, rho, epsilon) if robust else A
    return ChannelGains(poles=poles, A=A, P=P, K=K, rho=jnp.asarray(rho, A.dtype),
                        epsilon=jnp.asarray(epsilon, A.dtype))


def design_gains(x_poles: ArrayLike, z_poles: ArrayLike, *, mu: ArrayLike, epsilon: ArrayLike,
                 rho: Sequence[float] | ArrayLike, robust: bool = True,
                 p_method: str = "lyapunov", q: ArrayLike = 1.0,
                 x_Z: ArrayLike | None = None, z_Z: ArrayLike | None = None,
                 gain_method: str = "lemma2", Q_x: ArrayLike | None = None,
                 Q_z: ArrayLike | None = None) -> FASGains:
    """Design both subsystems (traceable: call it inside ``jit``/``grad`` for tuning).

    Args:
        x_poles: (4,) the eigenvalues of F1 (x-subsystem II), 1/s.
        z_poles: (2,) the eigenvalues of F2 (z-subsystem I), 1/s.
        mu: decay rate of the Lyapunov certificate (1/s), Condition 1: Re lambda < -mu/2.
        epsilon: compensator parameter eps > 0 (the ultimate-bound size): one value for both
            channels, or (2,) the pair (eps_x, eps_z).
        rho: (2,) (rho1, rho2), bounds of the x- and z-channel lumped disturbances.
        robust: include the compensator term (rho^2/4eps) P_L^T.
        p_method: "lyapunov" (Q = q I, or Q_x, Q_z) or "eigvec" (P = V^-T V^-1).
        x_Z: (4,) Lemma 2's free row Z of the x-subsystem (default all ones).
        z_Z: (2,) the same for the z-subsystem.
        gain_method: "lemma2" (eq. 23) or "polynomial" (characteristic coefficients).
        Q_x: (4, 4) symmetric positive definite weight of the x-channel's Lyapunov
            equation (default q I).
        Q_z: (2, 2) the same for the z-channel.
    """
    x_poles = jnp.asarray(x_poles)
    z_poles = jnp.asarray(z_poles)
    rho = jnp.asarray(rho)
    x_Z = jnp.ones(x_poles.shape, x_poles.dtype) if x_Z is None else x_Z
    z_Z = jnp.ones(z_poles.shape, z_poles.dtype) if z_Z is None else z_Z
    eps = jnp.asarray(epsilon)
    eps_x, eps_z = (eps, eps) if eps.ndim == 0 else (eps[0], eps[1])
    gx = design_channel(x_poles, x_Z, mu, eps_x, rho[0], robust=robust, p_method=p_method,
                        q=q, gain_method=gain_method, Q=Q_x)
    gz = design_channel(z_poles, z_Z, mu, eps_z, rho[1], robust=robust, p_method=p_method,
                        q=q, gain_method=gain_method, Q=Q_z)
    dtype = gx.A.dtype
    return FASGains(x=gx, z=gz, mu=jnp.asarray(mu, dtype), epsilon=jnp.asarray(epsilon, dtype),
                    robust=robust, p_method=p_method)


def design(cfg: Config) -> FASGains:
    """Gain design for ``cfg``: Lemma 2 gains, P, and the compensated rows K (both channels).

    Computed once, in float64 whatever the rollout precision (so float32 rollouts get
    accurately designed gains); the leaves are NumPy arrays. For gradients with respect to the
    poles, eps or mu, call :func:`fasjax.design_gains` on traced values instead.
    """
    with jax.enable_x64(True):
        def arr(v: Any) -> Any:
            a = np.asarray(v)
            return a.astype(np.complex128 if np.iscomplexobj(a) else np.float64)

        gains = _design_jit(arr(cfg.x_poles), arr(cfg.z_poles), mu=arr(cfg.mu),
                            epsilon=arr(cfg.epsilon), rho=arr(cfg.rho),
                            robust=np.asarray(cfg.robust),
                            p_method=cfg.p_method, q=arr(cfg.lyapunov_q), x_Z=arr(cfg.x_Z),
                            z_Z=arr(cfg.z_Z), gain_method=cfg.gain_method,
                            Q_x=None if cfg.Q_x is None else arr(cfg.Q_x),
                            Q_z=None if cfg.Q_z is None else arr(cfg.Q_z))
        gains = jax.tree_util.tree_map(np.asarray, gains)
        return dataclasses.replace(gains, robust=cfg.robust)


def _design_program(x_poles: Array, z_poles: Array, *, robust: Array, **kw: Any) -> FASGains:
    """:func:`design_gains` with ``robust`` a traced flag: each row K is the compensated one
    or A by the flag, so that the designs with and without the compensator are one
    program."""
    g = design_gains(x_poles, z_poles, robust=True, **kw)

    def pick(ch: ChannelGains) -> ChannelGains:
        return dataclasses.replace(ch, K=jnp.where(robust, ch.K, ch.A))

    return dataclasses.replace(g, x=pick(g.x), z=pick(g.z))


#: the design as one compiled program: run eagerly, each of its few dozen operations would
#: compile a program of its own (about 2 s in all on a CPU, paid again for each new shape).
#: It runs once per configuration on matrices of at most 16 x 16, so it is compiled without
#: LLVM's optimisations, which take most of its compile time and would save microseconds
_design_jit = jax.jit(_design_program, static_argnames=("p_method", "gain_method"),
                      compiler_options={"xla_backend_optimization_level": 0})
