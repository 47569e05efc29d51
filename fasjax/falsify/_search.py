"""The search methods of ``fasjax falsify``, all on the same objective, budget and clock.

Every method maximises the property's objective over the space, evaluates batches of
``batch`` points through one :class:`~fasjax.falsify._objective.Evaluator` (which charges each
call its cost in rollouts and keeps the best admissible point), and stops when the next call
would exceed the budget. Each is deterministic given its seed and the objective's values.

* ``gradient``: gradient ascent from ``starts`` points at once (drawn like Monte-Carlo's
  points), in the space's normalised coordinates. Each iteration's forward pass gives the
  exact objectives of the current points and the gradients of the smooth ones.

  - ``optimizer = "vertex"`` (the default): each start jumps to the vertex of the space that
    maximises the objective's linearisation at its point (:meth:`DisturbanceSpace.vertex`:
    each channel's whole amplitude on the coefficient of largest gradient, each box at the
    corner the gradient's signs pick): the conditional-gradient (Frank-Wolfe) step of length
    one, or the successive linearisation of convex maximisation. The peak of a linear
    response (a maximum over time of the absolute value of a linear function of the point)
    is convex in the point and the space is a polytope, so that its maximum lies at a vertex
    and each such step cannot lower it: f(v) >= f(z) + <g, v - z> >= f(z). The closed loop
    is nearly linear in the disturbance, so this nearly holds for its objectives. Each
    vertex is evaluated at once by a forward call (the step's line search at length one);
    a start whose vertex is its own (a fixed point: no vertex has a larger linearisation),
    or whose vertex lowered its smooth objective, starts again from a new random point, so
    that the budget explores other vertices.
  - ``"normalized_sgd"``: each start steps along its own gradient scaled to unit length
    (optax's SGD on the normalised gradients); ``"adam"`` is optax's Adam on the raw ones;
    both with the learning rate decaying by a cosine schedule over the iterations the budget
    allows, the points projected back onto the space after each step.

  With ``screen`` > 0 that share of the budget first goes to Monte-Carlo points, and the
  ascent starts from the best of them (a multi-start whose starts are screened).
* ``monte_carlo``: independent points drawn from the space (:meth:`DisturbanceSpace.sample`).
* ``cma_es``: CMA-ES (the ``cma`` package) on the normalised coordinates, the objective
  evaluated at the projection of each candidate minus a penalty ``|x - P(x)|^2`` that keeps
  the distribution near the space, with the population ``popsize`` (default ``batch``; the
  ``cma`` package's own default is 4 + 3 ln n for n coordinates) and restarts from a new
  random mean when it stops before the budget is spent.
* ``one_plus_one``: ``batch`` independent (1+1) evolution strategies run side by side
  (Gaussian steps from each chain's best point, projected; step size by the 1/5 success
  rule: x e^0.8 after a success, x e^-0.2 after a failure).

The derivative-free methods maximise the exact objective (the penalised smooth one where
Assumption 2 is broken); the gradient method ascends the smooth one, whose gradient does not
jump when the peak moves from one instant to another.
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


def method_batch(method: str, batch: int, options: dict[str, Any] | None) -> int:
    """The points a method evaluates together: the gradient method's ``starts`` and
    CMA-ES's ``popsize`` where its options give them, else the spec's ``batch``."""
    key = {"gradient": "starts", "cma_es": "popsize"}.get(method)
    given = (options or {}).get(key) if key else None
    return int(given) if given else int(batch)


def batch_shape(method: str, batch: int, budget: float, gradient_cost: float
                ) -> tuple[int, bool]:
    """``(points per call, whether the calls take gradients)`` of a method given its
    :func:`method_batch`: what it compiles."""
    if method == "gradient":
        return gradient_starts(batch, budget, gradient_cost), True
    if method == "cma_es":
        return max(batch, 2), False
    return batch, False


def gradient_starts(batch: int, budget: float, gradient_cost: float) -> int:
    """The gradient method's starts: ``batch``, fewer if the budget affords less than one
    iteration of them."""
    return max(1, min(batch, int(budget // gradient_cost)))


OPTIMIZERS: tuple[str, ...] = ("vertex", "normalized_sgd", "adam")


def gradient_ascent(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator,
                    batch: int, *, learning_rate: float = 0.2, sample: str = "surface",
                    optimizer: str = "vertex", screen: float = 0.0,
                    starts: int | None = None) -> None:
    """Gradient ascent from ``starts`` (default ``batch``) points until the budget is spent,
    by vertex steps or projected steps (see the module's docstring); with ``screen`` > 0,
    that share of the budget first goes to Monte-Carlo points and the ascent starts from the
    best of them. ``learning_rate`` is the projected steps' (a vertex step has none)."""
    import optax

    n = gradient_starts(starts or batch, ev.budget, ev.gradient_cost)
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
    if optimizer == "vertex":
        _vertex_ascent(ev, space, rng, z, sample)
        return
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


def _vertex_ascent(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator,
                   z: np.ndarray, sample: str) -> None:
    """Vertex steps from the points z until the budget is spent. Each iteration takes the
    gradients at the points, evaluates the vertices they pick (a forward call: the step's
    line search at length one, which also finds a counterexample a gradient call earlier),
    and moves each point to its vertex where that did not lower its smooth objective; a
    point whose vertex is its own (a fixed point) or lowered it starts again from a random
    point."""
    while ev.affordable(len(z), True):
        out = ev(z, grad=True)
        g = np.where(np.isfinite(out["grad"]), out["grad"], 0.0)
        v = space.vertex(g)
        again = np.all(np.abs(v - z) <= 1e-12, axis=1)
        if not ev.affordable(len(z), False):
            return
        worse = _smooth(ev(v)) < _smooth(out)
        again |= worse
        z = v
        if again.any():
            z[again] = space.project(space.sample(rng, int(again.sum()), sample))


def _smooth(out: dict[str, Any]) -> np.ndarray:
    """The smooth objective the gradient ascends, a failure as -inf."""
    return np.nan_to_num(np.asarray(out["smooth"], np.float64), nan=-np.inf)


def monte_carlo(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator,
                batch: int, *, sample: str = "surface") -> None:
    """Independent points drawn from the space, ``batch`` at a time."""
    while ev.affordable(batch, False):
        ev(space.sample(rng, batch, sample))


def cma_es(ev: Evaluator, space: DisturbanceSpace, rng: np.random.Generator, batch: int,
           *, sigma: float = 0.3, penalty: float = 1.0, popsize: int | None = None) -> None:
    """CMA-ES with restarts on the normalised coordinates (maximising the objective), with
    the population ``popsize`` (default ``batch``)."""
    import cma

    popsize = max(popsize or batch, 2)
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
