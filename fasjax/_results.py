"""Results in the shape control engineers know from python-control's time responses."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ._plant import INPUT_NAMES, STATE_NAMES

_UNITS: dict[str, str] = {
    "x": "m", "z": "m", "theta": "rad", "xdot": "m/s", "zdot": "m/s", "thetadot": "rad/s",
    "u1": "m/s²", "u2": "rad/s²", "f1": "N", "f2": "N", "x_ref": "m", "z_ref": "m",
    "e_x": "m", "e_z": "m", "V_x": "-", "V_z": "-", "psi_x": "m/s⁴", "psi_z": "m/s²",
    "phi_x": "m/s⁴",
}


@dataclasses.dataclass(frozen=True, eq=False)
class SimulationResult:
    """One closed-loop time response.

    Attributes:
        time: sample times (N,) in s.
        states: (N, 6) x, z (m), theta (rad), xdot, zdot (m/s), thetadot (rad/s).
        inputs: (N, 2) inputs applied to the plant, u1 (m/s^2), u2 (rad/s^2).
        inputs_raw: (N, 2) inputs commanded by the controller (before saturation).
        reference: (N, 2) x*, z* (m).
        signals: every named signal (see :attr:`signal_names`), each of shape (N,).
        metrics: the per-trajectory metrics of :data:`fasjax.METRIC_DOCS`.
        settings: the configuration and rollout settings that produced it.
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    inputs_raw: np.ndarray
    reference: np.ndarray
    signals: dict[str, np.ndarray]
    metrics: dict[str, Any]
    settings: dict[str, Any]

    @property
    def outputs(self) -> np.ndarray:
        """(N, 2) measured outputs: the positions x, z (m)."""
        return self.states[:, :2]

    @property
    def errors(self) -> np.ndarray:
        """(N, 2) tracking errors x - x*, z - z* (m)."""
        return self.states[:, :2] - self.reference

    @property
    def failed(self) -> bool:
        """Whether the trajectory failed (see ``metrics['t_fail']`` for when)."""
        return bool(self.metrics["failed"])

    @property
    def signal_names(self) -> tuple[str, ...]:
        return tuple(self.signals)

    def __getitem__(self, name: str) -> np.ndarray:
        """A named signal, e.g. ``res["theta"]`` or ``res["f1"]``."""
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r}; available: {', '.join(self.signals)}") from None

    def plot(self, signals: tuple[str, ...] = ("x", "z", "theta", "u1", "u2"),
             fig: Any = None, label: str | None = None, **line_kwargs: Any) -> Any:
        """Plot named signals against time, one axis each; returns the matplotlib Figure.

        Position signals are drawn with their reference (dashed). Pass ``fig`` to overlay
        another result on the same axes.
        """
        import matplotlib.pyplot as plt

        if fig is None:
            fig, axes = plt.subplots(len(signals), 1, sharex=True,
                                     figsize=(7, 1.9 * len(signals) + 0.6), squeeze=False)
            axes = axes[:, 0]
            fresh = True
        else:
            axes = fig.axes
            fresh = False
        for ax, name in zip(axes, signals, strict=False):
            ax.plot(self.time, self[name], label=label or name, **line_kwargs)
            if fresh and name in ("x", "z"):
                ax.plot(self.time, self[f"{name}_ref"], "k--", lw=1, label=f"{name}*")
            ax.set_ylabel(f"{name} [{_UNITS.get(name, '-')}]")
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        if label is not None or fresh:
            for ax in axes:
                ax.legend(loc="best", fontsize="small")
        fig.tight_layout()
        return fig


def make_signals(time: np.ndarray, traj: dict[str, np.ndarray], reference: np.ndarray,
                 mass: float, inertia: float) -> dict[str, np.ndarray]:
    """Named signals, each of shape (N,), from the saved arrays of one trajectory: ``time``
    (N,), ``traj["states"]`` (N, 6), ``traj["inputs"]`` and ``traj["inputs_raw"]`` (N, 2)
    and optionally V_x, V_z, psi_x, psi_z, phi_x (N,); ``reference`` (N, 2)."""
    sig: dict[str, np.ndarray] = {}
    for i, name in enumerate(STATE_NAMES):
        sig[name] = traj["states"][:, i]
    for i, name in enumerate(INPUT_NAMES):
        sig[name] = traj["inputs"][:, i]
        sig[f"{name}_raw"] = traj["inputs_raw"][:, i]
    thrust = mass * traj["inputs"][:, 0]
    torque = inertia * traj["inputs"][:, 1]
    sig["f1"] = 0.5 * (thrust - torque)
    sig["f2"] = 0.5 * (thrust + torque)
    sig["x_ref"] = reference[:, 0]
    sig["z_ref"] = reference[:, 1]
    sig["e_x"] = sig["x"] - sig["x_ref"]
    sig["e_z"] = sig["z"] - sig["z_ref"]
    for name in ("V_x", "V_z", "psi_x", "psi_z", "phi_x"):
        if name in traj:
            sig[name] = traj[name]
    return sig


@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult:
    """Many closed-loop rollouts.

    Attributes:
        metrics: per-trajectory metrics, each an array of shape (B,) (see ``METRIC_DOCS``).
        time: sample times (N,) in s, or None in metrics-only mode.
        trajectories: saved arrays with shape (B, N, ...) (``states``, ``inputs``, ...), or
            an empty dict in metrics-only mode.
        settings: the configuration and rollout settings.
    """

    metrics: dict[str, np.ndarray]
    time: np.ndarray | None
    trajectories: dict[str, np.ndarray]
    settings: dict[str, Any]

    def __len__(self) -> int:
        return int(np.shape(self.metrics["failed"])[0])

    @property
    def failed(self) -> np.ndarray:
        """(B,) bool: which trajectories failed."""
        return np.asarray(self.metrics["failed"])

    def summary(self) -> dict[str, dict[str, float]]:
        """Statistics per metric over the trajectories that did not fail, plus the failure rate.

        Failed trajectories are excluded from every statistic (never averaged as NaN), and
        counted in ``failure_rate``.
        """
        ok = ~self.failed
        out: dict[str, dict[str, float]] = {
            "failure_rate": {"value": float(np.mean(~ok)) if len(self) else 0.0,
                             "count": int(np.sum(~ok))}}
        for name, values in self.metrics.items():
            if name in ("failed", "t_fail"):
                continue
            v = np.asarray(values, dtype=float)[ok]
            if v.size == 0:
                continue
            out[name] = {"mean": float(np.mean(v)), "median": float(np.median(v)),
                         "p95": float(np.percentile(v, 95)), "p99": float(np.percentile(v, 99)),
                         "max": float(np.max(v)), "min": float(np.min(v))}
        return out
