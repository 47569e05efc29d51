"""The search methods of ``fasjax falsify``, all on the same objective, budget and clock.

Every method maximises the property's objective over the space, evaluates batches of
``batch`` points through one :class:`~fasjax.falsify._objective.Evaluator` (which charges each
call its cost in rollouts and keeps the best admissible point), and stops when the next call
would exceed the budget. Each is deterministic given its seed and the objective's values.

* ``gradient``: projected gradient ascent from ``batch`` starts at once (drawn like
  Monte-Carlo's points), in the space's normalised coordinates: each start steps along its
  own gradient scaled to unit length (``optimizer = "normalized_sgd"``, optax's SGD on the
  normalised gradients; ``"adam"`` is optax's Adam on the raw ones), the learning rate
  decaying by a cosine schedule over the iterations the budget allows; after each step the
  points are projected back onto the space. Each iteration's forward pass gives the exact
  objectives of the current points. With ``screen`` > 0 that share of the budget first
  goes to Monte-Carlo points, and the ascent starts from the best of them (a multi-start
  whose starts are screened). Normalised steps suit the l1 ball: the projection then
  concentrates the coefficients on the directions of largest gain, toward the ball's
  corners where a worst case of a linear response lies, where Adam's per-coordinate steps
  of equal size spread them over every coefficient.
* ``monte_carlo``: independent points drawn from the space (:meth:`DisturbanceSpace.sample`).

The derivative-free methods maximise the exact objective (the penalised smooth one where
Assumption 2 is broken); the gradient method ascends the smooth one, whose gradient does not jump
when the peak moves from one instant to another.
* ``cma_es``: CMA-ES (the ``cma`` package) on the normalised coordinates, the objective
  evaluated at the projection of each candidate minus a penalty ``|x - P(x)|^2`` that keeps
  the distribution near the space, with the population ``batch`` and restarts from a new
  random mean when it stops before the budget is spent.
* ``one_plus_one``: ``batch`` independent (1+1) evolution strategies run side by side
  (Gaussian steps from each chain's best point, projected; step size by the 1/5 success
  rule: x e^0.8 after a success, x e^-0.2 after a failure).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._objective import Evaluator
from ._space import DisturbanceSpace

METHODS: tuple[str, ...] = ("gradient", "monte_carlo", "cma_es", "one_plus_one")


def batch_shape(method: str, batch: int, budget: float, gradient_cost: float
                ) -> tuple[int, bool]:
    """``(points per call, whether the calls take gradients)`` of a method: what it
    compiles."""
    if method == "gradient":
        return gradient_starts(batch, budget, gradient_cost), True
    if method == "cma_es":
        return max(batch, 2), False
    return batch, False


def gradient_starts(batch: int, budget: float, gradient_cost: float) -> int:
    """The gradient method's starts: ``batch``, fewer if the budget affords less than one
    iteration of them."""
    return max(1, min(batch, int(budget // gradient_cost)))


OPTIMIZERS: tuple[str, ...] = ("normalized_sgd", "adam")


def gradient_ascent(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator,
                    batch: int, *, learning_rate: float = 0.2, sample: str = "surface",
                    optimizer: str = "normalized_sgd", screen: float = 0.0) -> None:
    """Projected gradient ascent from ``batch`` starts until the budget is spent; with
    ``screen`` > 0, that share of the budget first goes to Monte-Carlo points and the ascent
    starts from the ``batch`` best of them."""
    import optax

    n = gradient_starts(batch, ev.budget, ev.gradient_cost)
    if screen > 0:
        pool, values = [], []
        while ev.rollouts + ev.cost(n, False) <= screen * ev.budget and \
                ev.affordable(n, False):
            pts = space.project(space.sample(rng, n, sample))
            pool.append(pts)
            values.append(_fitness(ev(pts)))
        if pool:
            order = np.argsort(-np.concatenate(values), kind="stable")[:n]
            z = np.concatenate(pool)[order]
        else:
            z = space.project(space.sample(rng, n, sample))
    else:
        z = space.project(space.sample(rng, n, sample))
    iterations = max(1, int((ev.budget - ev.rollouts) // ev.cost(n, True)))
    schedule = optax.cosine_decay_schedule(learning_rate, iterations, alpha=0.1)
    normalized = optimizer == "normalized_sgd"
    opt = optax.sgd(schedule) if normalized else optax.adam(schedule)
    with jax.enable_x64(True), jax.numpy_dtype_promotion("standard"):
        state = opt.init(jnp.asarray(z))
    while ev.affordable(len(z), True):
        out = ev(z, grad=True)
        g = np.where(np.isfinite(out["grad"]), out["grad"], 0.0)
        if normalized:
            g = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        # optax minimises: ascend the objective (its step counter is int32, the schedule a
        # Python float: standard promotion whatever the caller's setting)
        with jax.enable_x64(True), jax.numpy_dtype_promotion("standard"):
            updates, state = opt.update(jnp.asarray(-g), state, jnp.asarray(z))
        z = space.project(z + np.asarray(updates, np.float64))


def monte_carlo(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator,
                batch: int, *, sample: str = "surface") -> None:
    """Independent points drawn from the space, ``batch`` at a time."""
    while ev.affordable(batch, False):
        ev(space.sample(rng, batch, sample))


def cma_es(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator, batch: int,
           *, sigma: float = 0.3, penalty: float = 1.0) -> None:
    """CMA-ES with restarts on the normalised coordinates (maximising the objective)."""
    import cma

    popsize = max(batch, 2)
    while ev.affordable(popsize, False):
        x0 = space.project(space.sample(rng, 1, "uniform"))[0]
        es = cma.CMAEvolutionStrategy(x0, sigma, {"popsize": popsize, "verbose": -9,
                                                  "seed": int(rng.integers(1, 2**31 - 1))})
        while not es.stop() and ev.affordable(popsize, False):
            xs = np.asarray(es.ask(), np.float64)
            p = space.project(xs)
            fitness = -_fitness(ev(p)) + penalty * np.sum((xs - p) ** 2, axis=1)
            es.tell(list(xs), fitness.tolist())


def one_plus_one(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator,
                 batch: int, *, sigma: float = 0.3, sample: str = "surface") -> None:
    """``batch`` (1+1)-ES chains side by side, with the 1/5 success rule."""
    if not ev.affordable(batch, False):
        return
    best = space.project(space.sample(rng, batch, sample))
    f = _fitness(ev(best))
    step = np.full(batch, float(sigma))
    while ev.affordable(batch, False):
        cand = space.project(best + step[:, None] * rng.standard_normal(best.shape))
        fc = _fitness(ev(cand))
        win = fc > f
        best[win], f[win] = cand[win], fc[win]
        step *= np.where(win, math.exp(0.8), math.exp(-0.2))


def _fitness(out: dict[str, Any]) -> np.ndarray:
    """What the derivative-free methods maximise: the exact objective (what the report
    compares), the penalised smooth one where Assumption 2 is broken (so that the search is
    drawn back to admissible points), a failure as 1e6."""
    value = np.where(out["admissible"], out["exact"], out["smooth"])
    return np.clip(np.nan_to_num(value, nan=-1e6, posinf=1e6, neginf=-1e6), -1e6, 1e6)


def run_method(method: str, ev: Evaluator, space: DisturbanceSpace, seed: int, batch: int,
               options: dict[str, Any] | None = None) -> None:
    """Run ``method`` (one of :data:`METHODS`) with its own random stream from ``seed``."""
    rng = np.random.default_rng([int(seed), METHODS.index(method)])
    fn = {"gradient": gradient_ascent, "monte_carlo": monte_carlo, "cma_es": cma_es,
          "one_plus_one": one_plus_one}[method]
    fn(ev, space, rng, batch, **(options or {}))
