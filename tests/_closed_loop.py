"""An independent NumPy implementation of the closed loop for the tests: the FAS law of the
paper (eqs. 6-18, eq. 19 corrected) for the reference x* = sin t, z* = cos t, the plant of
eq. (1) with the thrusts the nominal model allocates (model mismatch), any disturbance
function, RK4 with the law evaluated at every stage. Written from the equations, not from
the library's code."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def fas_inputs(s: np.ndarray, t: float, Kx: np.ndarray, Kz: np.ndarray,
               g: float) -> tuple[float, float]:
    """u1 (m/s^2), u2 (rad/s^2) at state s (6,) and time t."""
    x, z, th, xd, zd, thd = s
    st, ct = np.sin(t), np.cos(t)
    xr = (st, ct, -st, -ct, st)
    zr = (ct, -st, -ct, st, ct)
    sn, cs = np.sin(th), np.cos(th)
    ez0, ez1 = z - zr[0], zd - zr[1]
    R1 = g + zr[2] - Kz[0] * ez0 - Kz[1] * ez1
    ez2 = R1 - g - zr[2]
    R1d = zr[3] - Kz[0] * ez1 - Kz[1] * ez2
    ez3 = R1d - zr[3]
    R1dd = zr[4] - Kz[0] * ez2 - Kz[1] * ez3
    u1 = R1 / cs
    u1d = (R1d * cs + R1 * thd * sn) / cs**2
    ex = (x - xr[0], xd - xr[1], u1 * sn - xr[2], u1d * sn + u1 * thd * cs - xr[3])
    v = xr[4] - (Kx[0] * ex[0] + Kx[1] * ex[1] + Kx[2] * ex[2] + Kx[3] * ex[3])
    R2 = 2 * u1d * thd * cs - thd**2 * u1 * sn
    W = (R1dd * cs + R1 * thd**2 * cs) / cs**2 + 2 * thd * sn * (R1d * cs + R1 * thd * sn) / cs**3
    u2 = (v - R2 - sn * W) * cs**2 / R1
    return u1, u2


def simulate(x0: np.ndarray, t_final: float, dt: float, Kx: np.ndarray, Kz: np.ndarray,
             disturbance: Callable[[float], np.ndarray], *, mass: float = 1.0,
             inertia: float = 0.01, mass_nominal: float = 1.0, inertia_nominal: float = 0.01,
             g: float = 9.8) -> dict[str, np.ndarray]:
    """States (N+1, 6) and inputs (N+1, 2) at t = k dt, k = 0..N."""
    def rhs(s: np.ndarray, t: float) -> tuple[np.ndarray, tuple[float, float]]:
        u1, u2 = fas_inputs(s, t, Kx, Kz, g)
        d = disturbance(t)
        force = mass_nominal * u1          # the collective thrust the nominal model allocates
        torque = inertia_nominal * u2
        th = s[2]
        return np.array([s[3], s[4], s[5], force / mass * np.sin(th) + d[0],
                         force / mass * np.cos(th) - g + d[1], torque / inertia + d[2]]), (u1, u2)

    n = round(t_final / dt)
    s = np.asarray(x0, float).copy()
    states, inputs = [s.copy()], []
    for k in range(n):
        t = k * dt
        k1, u = rhs(s, t)
        inputs.append(u)
        k2, _ = rhs(s + 0.5 * dt * k1, t + 0.5 * dt)
        k3, _ = rhs(s + 0.5 * dt * k2, t + 0.5 * dt)
        k4, _ = rhs(s + dt * k3, t + dt)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        states.append(s.copy())
    inputs.append(fas_inputs(s, n * dt, Kx, Kz, g))
    time = np.arange(n + 1) * dt
    return {"time": time, "states": np.asarray(states), "inputs": np.asarray(inputs),
            "reference": np.stack([np.sin(time), np.cos(time)], axis=1)}
