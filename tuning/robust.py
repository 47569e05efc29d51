"""Min-max robust tuning with the worst-case search of :mod:`fasjax.falsify`.

Round after round: a gradient ascent (:func:`fasjax.falsify.run_method`, method
"gradient", with the ``[robust] search`` optimizer) searches the declared disturbance space
(:class:`tuning.spec.Robust`) for the scenarios on which the current gains do worst, by the
tuning loss of one trajectory; the ``keep`` worst join a worst-case batch W that is kept for
good; then the gains take ``steps`` optimiser steps on ``mean over the training batch +
weight x mean over W`` (each part with its own input-bound multipliers). The worst cases
start exactly on the reference, so that they measure disturbance rejection; the vehicle's
mass and inertia are searched too.

Every round's search records its calls (replayed after an interruption) and every round's
training its checkpoint, so a killed run resumes to the same robust gains.

:func:`worst_case` is the same search from fresh starts against given gains: what the
report compares for the paper's gains, the mean-loss-tuned gains and the robust gains.
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Callable
from typing import Any

import jax.numpy as jnp
import numpy as np

import fasjax as fj
from fasjax._reference import state_on_reference
from fasjax.falsify import (
    DisturbanceSpace,
    Evaluator,
    Objective,
    Property,
    run_method,
    spread_frequencies,
)

from .optimize import train
from .problem import Problem, initial_errors
from .spec import Spec


def robust_space(spec: Spec, cfg: fj.Config) -> DisturbanceSpace:
    """The declared worst-case space of ``[robust]`` about the on-reference start."""
    r = spec.robust
    return DisturbanceSpace(
        frequencies=tuple(float(w) for w in spread_frequencies(r.frequencies, r.omega_min,
                                                               r.omega_max)),
        amplitude=tuple(r.amplitude), bias=True, mass=tuple(r.mass), inertia=tuple(r.inertia),
        x0_centre=tuple(state_on_reference(cfg.reference, cfg.gravity)),
        nominal_mass=cfg.mass, nominal_inertia=cfg.inertia, gravity=cfg.gravity)


def loss_objective(problem: Problem) -> Callable:
    """The per-trajectory tuning loss as a falsification objective (smooth = exact; every
    trajectory admissible); the worst cases start on the reference (zero initial error)."""
    def fn(metrics: dict, constants: Any) -> tuple:
        ctx = problem.context(e0=0.0)
        per = problem.loss.per_trajectory(metrics, ctx)
        return per, per, jnp.ones(per.shape, bool)
    return fn


def search_objective(problem: Problem, values: dict[str, Any], space: DisturbanceSpace
                     ) -> Objective:
    """The worst-case search's objective against the design ``values``."""
    spec = problem.spec
    cfg = problem.cfg.replace(**values)
    s = spec.simulation
    prop = Property("rms_ex", threshold=1.0,
                    t_start=0.5 * s.t_final if s.t_settle is None else s.t_settle)
    return Objective(cfg, fj.make_controller(cfg), space, prop, horizon=s.t_final, dt=s.dt,
                     precision=s.precision, smooth_p=spec.constraint.smooth_p,
                     block=s.block, gradient="reverse", objective_fn=loss_objective(problem))


def worst_case(problem: Problem, values: dict[str, Any], seed: int,
               cache: pathlib.Path | None = None) -> tuple[float, np.ndarray]:
    """A fresh search (its own starts from ``seed``) for the worst loss of one trajectory
    against ``values``: ``(worst loss, its point)``."""
    r = problem.spec.robust
    space = robust_space(problem.spec, problem.cfg)
    obj = search_objective(problem, values, space)
    ev = Evaluator(obj, cache, gradient_cost=1.0, budget=float(r.starts * r.search_steps))
    run_method("gradient", ev, space, seed, r.starts,
               {"learning_rate": r.learning_rate, "optimizer": r.search})
    assert ev.best_z is not None
    return ev.best_value, ev.best_z


@dataclasses.dataclass
class Combined:
    """The training problem plus the worst-case batch W, weighed ``weight``: what the gains
    descend during robust tuning (the optimiser sees one problem)."""

    train: Problem
    worst: Problem
    weight: float

    @property
    def spec(self) -> Spec:
        return self.train.spec

    @property
    def pmap(self) -> Any:
        return self.train.pmap

    @property
    def theta0(self) -> np.ndarray:
        return self.train.theta0

    @property
    def batch(self) -> int:
        return self.train.batch + self.worst.batch

    @property
    def gradient_cost(self) -> float:
        return getattr(self.train, "gradient_cost", 1.0)

    @property
    def multipliers(self) -> np.ndarray:
        assert self.train.multipliers is not None and self.worst.multipliers is not None
        return np.concatenate([self.train.multipliers, self.worst.multipliers])

    @multipliers.setter
    def multipliers(self, value: np.ndarray) -> None:
        value = np.asarray(value, np.float64)
        if value.shape != (self.batch,):
            value = np.zeros(self.batch)
        self.train.multipliers = value[:self.train.batch]
        self.worst.multipliers = value[self.train.batch:]

    @property
    def last_excess(self) -> np.ndarray | None:
        a, b = self.train.last_excess, self.worst.last_excess
        return None if a is None or b is None else np.concatenate([a, b])

    def check(self, theta: Any) -> fj.Config:
        return self.train.check(theta)

    def value(self, theta: Any, multipliers: Any = None) -> tuple[float, dict[str, float]]:
        v1, p1 = self.train.value(theta)
        v2, p2 = self.worst.value(theta)
        return v1 + self.weight * v2, _merge(p1, p2, self.weight)

    def value_and_grad(self, theta: Any, mode: str | None = None) -> tuple:
        v1, g1, p1 = self.train.value_and_grad(theta, mode)
        v2, g2, p2 = self.worst.value_and_grad(theta, mode)
        return v1 + self.weight * v2, g1 + self.weight * g2, _merge(p1, p2, self.weight)


def _merge(a: dict[str, float], b: dict[str, float], w: float) -> dict[str, float]:
    out = {k: a[k] + w * b.get(k, 0.0) for k in a}
    out["violation"] = max(a.get("violation", 0.0), b.get("violation", 0.0))
    out["worst_objective"] = b.get("objective", 0.0)
    return out


def worst_problem(problem: Problem, space: DisturbanceSpace, points: np.ndarray) -> Problem:
    """The problem of the worst-case scenarios ``points`` of ``space`` (same loss, design
    map and constraint as ``problem``)."""
    x0s, dist, plants = space.scenarios(jnp.asarray(points))
    x0s = np.asarray(x0s, np.float64)
    dist = fj.FourierSeries(*(np.asarray(a, np.float64) for a in
                              (dist.frequencies, dist.sin, dist.cos, dist.bias)))
    plants = fj.PlantParams(*(np.asarray(a, np.float64) for a in
                              (plants.mass, plants.inertia, plants.gravity)))
    scen = fj.make_scenarios(problem.cfg, x0s, dist, plants=plants, dtype=problem.dtype)
    return dataclasses.replace(problem, scen=scen, batch=len(points), e0=initial_errors(x0s),
                               multipliers=None, last_excess=None, _compiled={})


def robust_tune(problem: Problem, theta: np.ndarray, out: pathlib.Path, *,
                multipliers: np.ndarray | None = None, progress: bool = False,
                log: Callable[[str], None] = print) -> tuple[np.ndarray, list[np.ndarray]]:
    """Min-max tuning from ``theta`` (the mean-loss-tuned point; ``multipliers``: its input
    bound's multipliers on the training batch, which the rounds start from, the worst cases'
    from zero); returns the robust theta and the worst-case points found in each round."""
    spec = problem.spec
    r = spec.robust
    space = robust_space(spec, problem.cfg)
    folder = out / "robust"
    kept: list[np.ndarray] = []
    current = np.asarray(theta, np.float64)
    for k in range(r.rounds):
        values = problem.pmap.values(current)
        obj = search_objective(problem, values, space)
        ev = Evaluator(obj, folder / f"search_{k}.npz", gradient_cost=1.0,
                       budget=float(r.starts * r.search_steps))
        run_method("gradient", ev, space, spec.baseline.seed + 1000 + k, r.starts,
                   {"learning_rate": r.learning_rate, "optimizer": r.search})
        points = _worst_points(ev, r.keep)
        kept.append(points)
        log(f"robust round {k + 1}/{r.rounds}: worst loss of one trajectory "
            f"{ev.best_value:.4g} against the current gains; {len(points)} worst cases kept")
        worst = worst_problem(problem, space, np.concatenate(kept))
        combined = Combined(problem, worst, r.weight)
        # a round is short: its multipliers are updated four times in it at least
        sub = dataclasses.replace(spec, optimizer=dataclasses.replace(
            spec.optimizer, iterations=r.steps, patience=0,
            learning_rate=r.gain_learning_rate), constraint=dataclasses.replace(
            spec.constraint, keep_feasible=True, update_every=min(
                spec.constraint.update_every, max(1, r.steps // 4))))
        start = dataclasses.replace(problem, theta0=current)
        combined.train = dataclasses.replace(start, spec=sub)
        combined.worst = dataclasses.replace(worst, spec=sub)
        lam = np.zeros(combined.batch)
        if multipliers is not None:
            lam[:problem.batch] = multipliers
        state = train(combined, folder / f"round_{k}", progress=progress,  # type: ignore[arg-type]
                      log=lambda s: None, multipliers=lam)
        current = state.best_theta if state.best_theta is not None else state.theta
        multipliers = state.multipliers[:problem.batch]
    return current, kept


def _worst_points(ev: Evaluator, keep: int) -> np.ndarray:
    """The ``keep`` points with the largest losses among those the search evaluated."""
    z = np.concatenate(ev.points)
    v = np.concatenate([c["exact"] for c in ev.calls[:len(ev.points)]])
    order = np.argsort(-v, kind="stable")
    picked: list[np.ndarray] = []
    for i in order:
        if all(np.linalg.norm(z[i] - p) > 1e-9 for p in picked):
            picked.append(z[i])
        if len(picked) == keep:
            break
    return np.asarray(picked)
