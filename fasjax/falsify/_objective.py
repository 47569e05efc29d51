"""The objective every search method of ``fasjax falsify`` sees: the property's objective
of each point of a batch, from one batched rollout, with its gradient for the gradient
method; and :class:`Evaluator`, which counts what each call costs in rollouts and seconds,
records it, and replays the record after an interruption (nothing simulated twice)."""

from __future__ import annotations

import dataclasses
import os
import pathlib
import statistics
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._config import Config
from .._folder import read_npz, write_npz
from .._rollout import CPU_COMPILER_OPTIONS, Options, Scenario
from .._simulate import cast_tree, control_steps, make_shared, rollout, steps_for
from ..errors import ConfigError
from ._properties import Property, objectives
from ._space import DisturbanceSpace

GRADIENT_MODES: tuple[str, ...] = ("reverse", "forward")


@dataclasses.dataclass
class Objective:
    """The property's objective for batches of points of ``space``.

    Attributes:
        cfg: the closed loop's configuration (nominal model, reference, design).
        controller: the controller (a :class:`fasjax.Controller` pytree).
        space: the search space. prop: the property.
        horizon, dt: s. precision: "float32" or "float64". smooth_p: the smooth maxima's
        exponent. block: trajectories rolled out together on a device.
        gradient: "reverse" (the structured adjoint of RK4 for continuous control, else JAX's
            checkpointed reverse mode) or "forward" (one tangent per coordinate of z).
        objective_fn: instead of the property's objective, ``fn(metrics, (u_max, rho,
            theta_limit)) -> (smooth, exact, admissible)`` per trajectory (traceable): a
            search for the worst case of any function of the metrics (the property then only
            sets the window and the diagnostics).
    """

    cfg: Config
    controller: Any
    space: DisturbanceSpace
    prop: Property
    horizon: float
    dt: float
    precision: str = "float32"
    smooth_p: float = 32.0
    block: int = 1024
    gradient: str = "reverse"
    objective_fn: Any = None
    _fwd: Any = None
    _grad: Any = None
    _compiled: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.gradient not in GRADIENT_MODES:
            raise ConfigError(f"gradient must be one of {GRADIENT_MODES}, got {self.gradient!r}")
        self.dtype = np.dtype(self.precision)
        n = steps_for(self.horizon, self.dt, name="horizon")
        tail = round(self.prop.t_start / self.dt)
        if not 0 <= tail < n:
            raise ConfigError(f"t_start = {self.prop.t_start} s must lie in [0, horizon = "
                              f"{self.horizon}) s")
        every = control_steps(self.cfg, self.dt)
        reverse = "stages" if every == 0 else "checkpoint"
        self.options = Options(n_steps=n, control_every=every, saturate=self.cfg.saturate,
                               diagnostics=self.prop.diagnostics, block=self.block,
                               tail_start=tail, smooth_p=self.smooth_p)
        self.grad_options = self.options._replace(
            adjoint=reverse if self.gradient == "reverse" else "checkpoint")
        self.shared = make_shared(self.cfg, self.dt, controller=self.controller,
                                  dtype=self.dtype)
        self.constants = cast_tree((np.asarray(self.cfg.u_max), np.asarray(self.cfg.rho),
                                    np.asarray(self.cfg.theta_limit)), self.dtype)

    # ---- the traced pieces ------------------------------------------------------------
    def _evaluate(self, shared: Any, constants: Any, z: Any, opts: Options) -> tuple:
        x0s, dist, plants = self.space.scenarios(z)
        scen = cast_tree(Scenario(x0=x0s, disturbance=dist, plant=plants), self.dtype)
        metrics, _ = rollout(shared, scen, opts)
        if self.objective_fn is not None:
            smooth, exact, admissible = self.objective_fn(metrics, constants)
        else:
            u_max, rho, theta_limit = constants
            smooth, exact, admissible = objectives(self.prop, metrics, u_max, rho, theta_limit)
        return smooth, (exact, admissible, metrics)

    def _forward_fn(self) -> Any:
        def f(shared: Any, constants: Any, z: Any) -> tuple:
            smooth, (exact, adm, metrics) = self._evaluate(shared, constants, z, self.options)
            return smooth, exact, adm, metrics
        return jax.jit(f, compiler_options=CPU_COMPILER_OPTIONS)

    def _gradient_fn(self) -> Any:
        opts = self.grad_options
        if self.gradient == "reverse":
            def g(shared: Any, constants: Any, z: Any) -> tuple:
                def total(zz: Any) -> tuple:
                    smooth, aux = self._evaluate(shared, constants, zz, opts)
                    return jnp.sum(smooth), (smooth, aux)
                (_, (smooth, (exact, adm, metrics))), grad = jax.value_and_grad(
                    total, has_aux=True)(z)
                return smooth, exact, adm, metrics, grad
        else:
            def g(shared: Any, constants: Any, z: Any) -> tuple:
                # rows are independent: one tangent per coordinate, shared by every row,
                # gives each row's gradient with respect to its own point
                def shifted(d: Any) -> tuple:
                    smooth, aux = self._evaluate(shared, constants, z + d[None, :], opts)
                    return smooth, (smooth, aux)
                grad, (smooth, (exact, adm, metrics)) = jax.jacfwd(shifted, has_aux=True)(
                    jnp.zeros(z.shape[1], z.dtype))
                return smooth, exact, adm, metrics, grad
        return jax.jit(g, compiler_options=CPU_COMPILER_OPTIONS)

    # ---- public -----------------------------------------------------------------------
    def _z(self, z: np.ndarray) -> Any:
        z = np.asarray(z, np.float64)
        if z.ndim != 2 or z.shape[1] != self.space.size:
            raise ConfigError(f"points must have shape (B, {self.space.size}), got {z.shape}")
        return jnp.asarray(z, self.dtype)

    def values(self, z: np.ndarray) -> dict[str, Any]:
        """Forward rollouts of points z (B, size): ``smooth``, ``exact`` (B,) objectives,
        ``admissible`` (B,) and the metrics."""
        if self._fwd is None:
            self._fwd = self._forward_fn()
        smooth, exact, adm, metrics = self._fwd(self.shared, self.constants, self._z(z))
        return {"smooth": np.asarray(smooth, np.float64), "exact": np.asarray(exact, np.float64),
                "admissible": np.asarray(adm, bool),
                "metrics": {k: np.asarray(v) for k, v in metrics.items()}}

    def values_and_grads(self, z: np.ndarray) -> dict[str, Any]:
        """As :meth:`values`, with ``grad`` (B, size): each smooth objective's gradient with
        respect to its own point."""
        if self._grad is None:
            self._grad = self._gradient_fn()
        smooth, exact, adm, metrics, grad = self._grad(self.shared, self.constants,
                                                       self._z(z))
        return {"smooth": np.asarray(smooth, np.float64), "exact": np.asarray(exact, np.float64),
                "admissible": np.asarray(adm, bool), "grad": np.asarray(grad, np.float64),
                "metrics": {k: np.asarray(v) for k, v in metrics.items()}}

    def warm_up(self, n: int, grad: bool) -> float:
        """Compile the forward (or gradient) rollout of batches of ``n`` points, so that the
        searches' clocks time computation only; returns the seconds it took (0 if already
        compiled for that shape)."""
        done = self._compiled.setdefault("shapes", set())
        if (n, grad) in done:
            return 0.0
        z = np.zeros((n, self.space.size))
        t0 = time.perf_counter()
        (self.values_and_grads if grad else self.values)(z)
        done.add((n, grad))
        return time.perf_counter() - t0

    def gradient_cost(self, z: np.ndarray, repeats: int = 3,
                      unit: np.ndarray | None = None) -> float:
        """What the gradient of one point of the batch ``z`` costs in rollouts: the median
        wall time of ``repeats`` gradient calls per point of ``z``, over that of forward calls
        per point of ``unit`` (default ``z``), the batch whose rollouts are the budget's unit
        (the derivative-free methods' batch, so that a gradient of fewer points is charged
        the time a forward rollout of theirs takes), after compilation."""
        u = z if unit is None else unit
        self.warm_up(len(u), False)
        self.warm_up(len(z), True)
        fwd, grad = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            self.values(u)
            fwd.append((time.perf_counter() - t0) / len(u))
            t0 = time.perf_counter()
            self.values_and_grads(z)
            grad.append((time.perf_counter() - t0) / len(z))
        return statistics.median(grad) / max(statistics.median(fwd), 1e-12)


@dataclasses.dataclass
class Record:
    """What one search spent and found, call after call: ``rollouts``, ``seconds`` (both
    cumulative) and the best admissible exact objective so far, after each call."""

    rollouts: list[float] = dataclasses.field(default_factory=list)
    seconds: list[float] = dataclasses.field(default_factory=list)
    best: list[float] = dataclasses.field(default_factory=list)


class Evaluator:
    """The objective as one search method sees it: each call costs its batch in rollouts
    (a gradient ``gradient_cost`` rollouts per point), is timed, and is recorded in the
    checksummed cache ``path``; a restarted search replays the cached calls in order (the
    methods are deterministic given their seed and what the objective returned), so a run
    killed at any instant resumes to the same result.

    The best admissible point (the largest exact objective) is kept with its objective.
    """

    def __init__(self, objective: Objective, path: str | os.PathLike | None,
                 gradient_cost: float, budget: float) -> None:
        self.objective = objective
        self.path = None if path is None else pathlib.Path(path)
        self.gradient_cost = float(gradient_cost)
        self.budget = float(budget)
        self.calls: list[dict[str, np.ndarray]] = []
        #: the points of every call made so far, in order
        self.points: list[np.ndarray] = []
        self.replayed = 0
        self._i = 0
        self.record = Record()
        self.best_value = -np.inf
        self.best_z: np.ndarray | None = None
        #: called after every call (progress bars)
        self.on_call: Callable[[], None] | None = None
        if self.path is not None:
            self.calls = _read_calls(self.path)

    @property
    def rollouts(self) -> float:
        return self.record.rollouts[-1] if self.record.rollouts else 0.0

    @property
    def seconds(self) -> float:
        return self.record.seconds[-1] if self.record.seconds else 0.0

    def cost(self, n: int, grad: bool) -> float:
        """The rollouts a call of ``n`` points costs."""
        return n * (self.gradient_cost if grad else 1.0)

    def affordable(self, n: int, grad: bool) -> bool:
        """Whether a call of ``n`` points fits in what is left of the budget."""
        return self.rollouts + self.cost(n, grad) <= self.budget + 1e-9

    def __call__(self, z: np.ndarray, grad: bool = False) -> dict[str, np.ndarray]:
        """``smooth``, ``exact``, ``admissible`` (and ``grad``) at points z (B, size)."""
        z = np.asarray(z, np.float64)
        self.points.append(z.copy())
        if self._i < len(self.calls):
            out = self.calls[self._i]
            self.replayed += 1
        else:
            t0 = time.perf_counter()
            res = self.objective.values_and_grads(z) if grad else self.objective.values(z)
            out = {k: v for k, v in res.items() if k != "metrics"}
            out["seconds"] = np.asarray(time.perf_counter() - t0)
            self.calls.append(out)
            if self.path is not None:
                _write_calls(self.path, self.calls)
        self._i += 1
        exact = np.where(out["admissible"], out["exact"], -np.inf)
        j = int(np.argmax(exact))
        if exact[j] > self.best_value:
            self.best_value, self.best_z = float(exact[j]), z[j].copy()
        self.record.rollouts.append(self.rollouts + self.cost(len(z), grad))
        self.record.seconds.append(self.seconds + float(out["seconds"]))
        self.record.best.append(self.best_value)
        if self.on_call is not None:
            self.on_call()
        return out


def _write_calls(path: pathlib.Path, calls: list[dict[str, np.ndarray]]) -> None:
    arrays: dict[str, np.ndarray] = {"n_calls": np.asarray(len(calls))}
    for i, c in enumerate(calls):
        for k, v in c.items():
            arrays[f"{i:06d}/{k}"] = np.asarray(v)
    write_npz(path, arrays)


def _read_calls(path: pathlib.Path) -> list[dict[str, np.ndarray]]:
    arrays = read_npz(path)
    if arrays is None:
        return []
    n = int(arrays.get("n_calls", 0))
    calls: list[dict[str, np.ndarray]] = [{} for _ in range(n)]
    for key, v in arrays.items():
        if "/" in key:
            i, name = key.split("/", 1)
            calls[int(i)][name] = v
    return calls
