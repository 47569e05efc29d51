"""The race: the gradient tuner against CMA-ES and a (1+1)-ES on the same objective, budget
and clock, seed after seed.

Every method minimises the same training objective: the loss terms plus the input bound's
quadratic penalty (the augmented Lagrangian with every multiplier 0; the gradient tuner adds
its multipliers on top, and its iterates are scored by that same merit). Each derivative-free
method gets the rollouts the gradient run spent (``[baseline] budget_factor`` times: a
gradient counted at its measured cost in rollouts, each line-search trial as one rollout of
the batch). For each seed the training batch is drawn anew (``[train] seed`` + 101 k) and the
derivative-free methods' random streams too; the held-out test batch is the same for all.

:func:`reach` gives the rollouts and seconds a method needed to come within 1 % of the best
merit any method reached on that seed.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fasjax._folder import make_folder

from . import baseline as dfo
from . import checkpoint as ckpt
from .optimize import make_optimizer, train
from .problem import Problem, build_problem
from .spec import Spec, spec_hash

#: how close (relative) to the best merit a method must come to count as having reached it
REACH = 0.01


def method_label(spec: Spec, method: str) -> str:
    return {"gradient": f"gradient ({spec.optimizer.name})", "cma": "CMA-ES",
            "random_search": "(1+1)-ES"}.get(method, method)


@dataclasses.dataclass
class MethodRun:
    """One method on one seed: its best design and, after each evaluation, the rollouts and
    seconds spent and the best merit so far."""

    method: str
    seed: int
    values: dict[str, Any]
    theta: np.ndarray
    best_merit: float
    rollouts: list[float]
    seconds: list[float]
    merit: list[float]


def seed_spec(spec: Spec, k: int) -> Spec:
    """The spec of the race's k-th seed: another training batch and random streams."""
    return dataclasses.replace(
        spec, train=dataclasses.replace(spec.train, seed=spec.train.seed + 101 * k),
        baseline=dataclasses.replace(spec.baseline, seed=spec.baseline.seed + k))


def measure_gradient_cost(problem: Problem, repeats: int = 3) -> float:
    """Rollouts one gradient of the batch costs: the median wall time of ``repeats``
    gradients over that of as many forward rollouts, after compilation."""
    problem.value(problem.theta0)
    problem.value_and_grad(problem.theta0)
    t_fwd, t_grad = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        problem.value(problem.theta0)
        t_fwd.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        problem.value_and_grad(problem.theta0)
        t_grad.append(time.perf_counter() - t0)
    return float(np.median(t_grad) / max(np.median(t_fwd), 1e-9))


def _running_min(values: list[float]) -> list[float]:
    out, best = [], math.inf
    for v in values:
        best = min(best, v) if math.isfinite(v) else best
        out.append(best)
    return out


def run_seed(spec: Spec, k: int, out: pathlib.Path, *, problem: Problem | None = None,
             progress: bool = False, log: Callable[[str], None] = print,
             baselines: bool = True) -> tuple[Problem, Any, dict[str, MethodRun]]:
    """The gradient tuner and the derivative-free methods on seed ``k``; returns the problem,
    the tuner's final state and every method's run."""
    s = seed_spec(spec, k) if k else spec
    problem = build_problem(s) if problem is None else problem
    make_optimizer(s.optimizer)
    make_folder(out, "seed folder")
    if not ckpt.resumable(out / "checkpoint.npz"):  # a damaged one restarts: measured again
        problem.gradient_cost = measure_gradient_cost(problem)  # type: ignore[attr-defined]
    state = train(problem, out, progress=progress, log=log)
    h = state.history
    merit = [o + p for o, p in zip(h.get("term_objective", h["loss"]),
                                   h.get("term_penalty", [0.0] * len(h["loss"])), strict=True)]
    best = state.best_theta if state.best_theta is not None else state.theta
    runs = {"gradient": MethodRun("gradient", k, problem.pmap.values(best), best,
                                  min(merit), list(h["rollouts"]),
                                  list(np.cumsum(h["seconds"])), _running_min(merit))}
    if baselines:
        n_evals = max(1, math.ceil(s.baseline.budget_factor * state.calls / problem.batch))
        zeros = np.zeros(problem.batch)
        for method in s.baseline.methods:
            record: dict[str, Any] = {}
            theta_b, trace, _ = dfo.run_baseline(
                method, lambda th: problem.value(th, multipliers=zeros)[0], problem.check,
                problem.theta0, n_evals, s.baseline.sigma, s.baseline.seed, out,
                spec_hash(s), every=s.checkpoint.every, popsize=s.baseline.popsize,
                record=record)
            runs[method] = MethodRun(
                method, k, problem.pmap.values(theta_b), theta_b, min(trace),
                [problem.batch * (i + 1.0) for i in range(len(trace))],
                list(np.cumsum(record["seconds"])), _running_min(trace))
            log(f"{method_label(s, method)}: best training merit {min(trace):.5g} after "
                f"{len(trace)} evaluations ({len(trace) * problem.batch} rollouts)")
    return problem, state, runs


def reach(run: MethodRun, target: float) -> tuple[float, float] | None:
    """The rollouts and seconds ``run`` needed to reach a merit <= ``target`` (None: never)."""
    for n, t, m in zip(run.rollouts, run.seconds, run.merit, strict=True):
        if m <= target:
            return n, t
    return None


def summary(runs_by_seed: list[dict[str, MethodRun]]) -> dict[str, dict[str, Any]]:
    """Per method, over the seeds: the median, min and max of the best merit, and the median
    rollouts and seconds to come within :data:`REACH` of the best merit any method reached
    on each seed (None where some seed never did)."""
    out: dict[str, dict[str, Any]] = {}
    methods = list(runs_by_seed[0])
    for m in methods:
        merits = [r[m].best_merit for r in runs_by_seed]
        hits = []
        for r in runs_by_seed:
            best = min(x.best_merit for x in r.values())
            hits.append(reach(r[m], best * (1 + REACH) if best > 0 else best + REACH))
        ok = [h for h in hits if h is not None]
        out[m] = {"merit_median": float(np.median(merits)), "merit_min": float(np.min(merits)),
                  "merit_max": float(np.max(merits)), "reached": len(ok),
                  "seeds": len(runs_by_seed),
                  "rollouts_to_reach": float(np.median([h[0] for h in ok]))
                  if len(ok) == len(hits) else None,
                  "seconds_to_reach": float(np.median([h[1] for h in ok]))
                  if len(ok) == len(hits) else None,
                  "rollouts": float(np.median([r[m].rollouts[-1] for r in runs_by_seed])),
                  "seconds": float(np.median([r[m].seconds[-1] for r in runs_by_seed]))}
    return out
