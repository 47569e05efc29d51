"""Gradient descent on the tuning objective with optax: clipping, a schedule, checkpoints,
a guard, and the augmented Lagrangian's multiplier updates.

Each iteration evaluates the objective and its gradient at theta, proposes the optax step,
and checks the proposed design with the core library (``Config.replace`` validates
Condition 1, distinct eigenvalues, det V != 0, eps > 0 and Q positive definite). A failing
proposal is rejected: theta and the optimiser state stay, and the next step is halved.

``name = "lbfgs"``: optax's L-BFGS direction (``optax.scale_by_lbfgs``, the two-loop
recursion over the last gradients) with a backtracking Armijo line search on the full,
fixed batch (each trial a forward rollout, counted); when the line search finds no decrease
the memory is reset from the best point, up to ``restarts`` times.

With the input bound as an augmented Lagrangian, every ``update_every`` iterations the
multipliers become ``max(0, lambda + rho g)`` (g the constraint values at the current theta)
and the optimiser's memory starts afresh (the objective changed). The best point is the
feasible iterate (every input peak of the batch within its bound) with the lowest loss,
else the iterate with the lowest loss plus quadratic penalty.

A non-finite loss or gradient after a step (a rollout that overflows within a step) sends
theta back to the best point with the optimiser's memory reset and the step halved; at the
best point itself, or after ``max_rejections`` such retreats in a row, it stops the run and
the last checkpoint (written before that iteration) is kept. Every ``every`` iterations the
whole state goes to ``checkpoint.npz`` atomically, so that a run killed at any instant
resumes to the same result.
"""

from __future__ import annotations

import math
import pathlib
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from fasjax import _spec
from fasjax._folder import read_npz
from fasjax._io import atomic_write_text
from fasjax.errors import SpecError

from . import checkpoint as ckpt
from .problem import Problem
from .spec import Optimizer, Spec, spec_hash

OPTIMIZERS: dict[str, Callable[[Any], optax.GradientTransformation]] = {
    "adam": optax.adam,
    "adamw": optax.adamw,
    "nadam": optax.nadam,
    "adabelief": optax.adabelief,
    "rmsprop": optax.rmsprop,
    "sgd": lambda lr: optax.sgd(lr, momentum=0.9),
    "lbfgs": lambda lr: optax.scale_by_lbfgs(),
}
#: Armijo's sufficient-decrease constant and the most halvings of one line search
ARMIJO, MAX_BACKTRACKING = 1e-4, 12


def _schedules(lr: float, n: int) -> dict[str, Callable[[], optax.Schedule]]:
    return {
        "constant": lambda: optax.constant_schedule(lr),
        "cosine": lambda: optax.cosine_decay_schedule(lr, max(n, 1), alpha=0.1),
        "warmup_cosine": lambda: optax.warmup_cosine_decay_schedule(
            0.1 * lr, lr, max(n // 10, 1), max(n, 2), end_value=0.1 * lr),
        "exponential": lambda: optax.exponential_decay(lr, max(n, 1), decay_rate=0.1),
    }


SCHEDULES: tuple[str, ...] = tuple(_schedules(1.0, 1))


class NonFiniteError(RuntimeError):
    """The loss or its gradient became NaN/inf: the run stopped, its last checkpoint kept."""


def _unknown(kind: str, name: str, known: Any) -> SpecError:
    return _spec.unknown(kind, name, known, where="[optimizer]")


def make_schedule(o: Optimizer) -> optax.Schedule:
    """The learning-rate schedule of the spec (in theta units per step)."""
    if not (math.isfinite(o.learning_rate) and o.learning_rate > 0):
        raise SpecError(f"[optimizer] learning_rate must be finite and > 0, got "
                         f"{o.learning_rate!r}")
    table = _schedules(o.learning_rate, o.iterations)
    if o.schedule not in table:
        raise _unknown("schedule", o.schedule, table)
    return table[o.schedule]()


def make_optimizer(o: Optimizer) -> optax.GradientTransformation:
    """``chain(clip_by_global_norm(clip_norm), <name>(schedule))``; for "lbfgs" the L-BFGS
    direction alone (its step length comes from the line search)."""
    if o.name not in OPTIMIZERS:
        raise _unknown("optimiser", o.name, OPTIMIZERS)
    if o.name == "lbfgs":
        make_schedule(o)  # the same checks of the learning rate
        return optax.scale_by_lbfgs()
    return optax.chain(optax.clip_by_global_norm(o.clip_norm),
                       OPTIMIZERS[o.name](make_schedule(o)))


def _row(problem: Problem, it: int, theta: np.ndarray, loss: float, grad: np.ndarray,
         parts: dict[str, float], lr: float, accepted: bool, trust: float,
         rollouts: float) -> dict[str, float]:
    v = problem.pmap.values(theta)
    eps = v["epsilon"] if isinstance(v["epsilon"], tuple) else (v["epsilon"],) * 2
    row = {"iteration": float(it), "loss": loss, "grad_norm": float(np.linalg.norm(grad)),
           "learning_rate": lr, "trust": trust, "accepted": float(accepted),
           "rollouts": rollouts, "epsilon_x": eps[0], "epsilon_z": eps[1], "mu": v["mu"]}
    for ch in ("x", "z"):
        for k, p in enumerate(v[f"{ch}_poles"]):
            row[f"{ch}{k + 1}_re"] = float(complex(p).real)
            row[f"{ch}{k + 1}_im"] = float(complex(p).imag)
    for name, val in parts.items():
        row[f"term_{name}"] = val
    for name, val in zip(problem.pmap.names, theta, strict=True):
        row[f"theta_{name}"] = float(val)
    return row


def history_csv(history: dict[str, list[float]]) -> str:
    """The history as CSV text (one row per iteration)."""
    cols = list(history)
    lines = [",".join(cols)]
    for i in range(len(history[cols[0]]) if cols else 0):
        lines.append(",".join(repr(float(history[c][i])) for c in cols))
    return "\n".join(lines) + "\n"


def _describe(values: dict[str, Any]) -> str:
    def fmt(p: Any) -> str:
        c = complex(p)
        return f"{c.real:.3g}" if c.imag == 0 else f"{c.real:.3g}{c.imag:+.3g}j"
    return (f"x[{' '.join(fmt(p) for p in values['x_poles'])}] "
            f"z[{' '.join(fmt(p) for p in values['z_poles'])}] eps "
            f"{' '.join(f'{e:.3g}' for e in np.atleast_1d(values['epsilon']))}")


def train(problem: Problem, out_dir: str | pathlib.Path, *, progress: bool = True,
          resume: bool = True, log: Callable[[str], None] = print,
          multipliers: np.ndarray | None = None) -> ckpt.TrainState:
    """Run (or resume) gradient descent; returns the final state (best theta included).
    ``multipliers``: the input bound's starting multipliers, one per trajectory of the batch
    (default zeros; a resumed run continues with its own).

    Raises :class:`NonFiniteError` on a NaN/inf loss or gradient, naming the iteration.
    """
    from fasjax._progress import Progress

    spec: Spec = problem.spec
    o = spec.optimizer
    out = pathlib.Path(out_dir)
    path = out / "checkpoint.npz"
    h = spec_hash(spec)
    opt = make_optimizer(o)
    schedule = make_schedule(o)
    with jax.enable_x64(True):
        template = opt.init(jnp.asarray(problem.theta0, jnp.float64))
        state = ckpt.load(path, h, template) if resume and (
            path.exists() or ckpt.previous(path).exists()) else None
        if state is not None:
            log(f"resuming from {path} at iteration {state.iteration}")
        else:
            state = ckpt.TrainState(iteration=0, theta=problem.theta0.copy(),
                                    opt_state=template,
                                    multipliers=np.zeros(problem.batch)
                                    if multipliers is None else
                                    np.array(multipliers, np.float64),
                                    gradient_cost=float(getattr(problem, "gradient_cost", 1.0)))
        problem.multipliers = state.multipliers
        bar = Progress(o.iterations, initial=state.iteration, enabled=progress, desc="tune",
                       unit="iteration", unit_scale=False)
        try:
            while state.iteration < o.iterations and not state.stop_reason:
                _iterate(problem, state, opt, schedule, path, h, bar)
                if state.iteration % spec.checkpoint.every == 0 or state.stop_reason or \
                        state.iteration >= o.iterations:
                    _save(out, state, h)
        finally:
            bar.close()
        if not state.stop_reason:
            state.stop_reason = "iterations"
    return state


def _save(out: pathlib.Path, state: ckpt.TrainState, h: str) -> None:
    ckpt.save(out / "checkpoint.npz", state, h)
    atomic_write_text(out / "history.csv", history_csv(state.history))


def _non_finite(what: str, it: int, loss: float, path: pathlib.Path, h: str) -> NonFiniteError:
    at = ckpt_iteration(path, h)
    kept = (f"the last good checkpoint (iteration {at}) is kept in {path}" if at is not None
            else "no checkpoint had been written yet")
    return NonFiniteError(f"the {what} became non-finite at iteration {it} (loss = {loss}); "
                          f"the run stopped and {kept}")


def _feasible(problem: Problem, theta: np.ndarray) -> bool:
    try:
        problem.check(theta)
        return True
    except ValueError:
        return False


def _line_search(problem: Problem, state: ckpt.TrainState, loss: float, grad: np.ndarray,
                 direction: np.ndarray) -> tuple[np.ndarray | None, int]:
    """Backtracking from a unit step along ``direction`` until Armijo's sufficient decrease
    holds at a design the core accepts; returns (the point or None, forward rollouts used)."""
    slope = float(np.dot(grad, direction))
    if not slope < 0:  # not a descent direction: the memory is no good
        return None, 0
    step, tried = 1.0, 0
    for _ in range(MAX_BACKTRACKING):
        cand = state.theta + step * direction
        if _feasible(problem, cand):
            tried += 1
            value = problem.value(cand)[0]
            if math.isfinite(value) and value <= loss + ARMIJO * step * slope:
                return cand, tried
        step *= 0.5
    return None, tried


def _retreat(problem: Problem, state: ckpt.TrainState, opt: optax.GradientTransformation,
             factor: float) -> None:
    """Back to the best point so far with the trust region scaled by ``factor``, the
    optimiser's moments reset and the evaluation just spent counted as a rejection."""
    assert state.best_theta is not None
    state.calls += problem.batch * state.gradient_cost
    state.theta = state.best_theta.copy()
    state.opt_state = opt.init(jnp.asarray(state.theta, jnp.float64))
    state.trust *= factor
    state.rejections += 1


def _iterate(problem: Problem, state: ckpt.TrainState, opt: optax.GradientTransformation,
             schedule: optax.Schedule, path: pathlib.Path, h: str, bar: Any) -> None:
    spec = problem.spec
    o = spec.optimizer
    it = state.iteration
    t0 = time.perf_counter()
    loss, grad, parts = problem.value_and_grad(state.theta)
    if 0 <= spec.debug.nan_at_iteration <= it:
        loss = math.nan
    if not (math.isfinite(loss) and np.all(np.isfinite(grad))):
        what = "loss" if not math.isfinite(loss) else "gradient"
        best = state.best_theta
        if best is None or np.array_equal(best, state.theta) or \
                state.rejections + 1 >= o.max_rejections:
            raise _non_finite(what, it, loss, path, h)
        # a step landed where a rollout overflows: back to the best point, with a shorter step
        _retreat(problem, state, opt, 0.5)
        return
    # the input bound's excess at theta; with input_bound = "none" there is no bound to keep
    bounded = spec.constraint.input_bound != "none"
    violation = parts.get("violation", 0.0) if bounded else 0.0
    if spec.constraint.keep_feasible and violation > 0.0 and \
            state.best_feasible and state.best_theta is not None and \
            not np.array_equal(state.best_theta, state.theta):
        # the last step left the input bound: back to the best feasible point, a shorter step
        row = _row(problem, it, state.theta, loss, grad, parts, math.nan, False, state.trust,
                   state.calls + problem.batch * state.gradient_cost)
        row["seconds"] = time.perf_counter() - t0
        for k, v in row.items():
            state.history.setdefault(k, []).append(v)
        _retreat(problem, state, opt, 0.25)  # the acceptance before doubled the trust
        if state.rejections >= o.max_rejections:
            state.stop_reason = "rejections"
        state.iteration = it + 1
        return
    theta = jnp.asarray(state.theta, jnp.float64)
    lbfgs = o.name == "lbfgs"
    with jax.numpy_dtype_promotion("standard"):  # optax mixes Python floats and int32 counts
        updates, new_opt = opt.update(jnp.asarray(grad, jnp.float64), state.opt_state, theta)
    forward_calls = 0
    if lbfgs:
        proposal, forward_calls = _line_search(problem, state, loss,
                                               np.asarray(grad, np.float64),
                                               -np.asarray(updates, np.float64))
        accepted = proposal is not None
    else:
        proposal = state.theta + state.trust * np.asarray(updates, np.float64)
        accepted = _feasible(problem, proposal)
    with jax.numpy_dtype_promotion("standard"):
        lr = float(np.asarray(schedule(state.accepted)))
    state.calls += problem.batch * (state.gradient_cost + forward_calls)
    row = _row(problem, it, state.theta, loss, grad, parts, lr, accepted, state.trust,
               state.calls)
    row["seconds"] = time.perf_counter() - t0
    for k, v in row.items():
        state.history.setdefault(k, []).append(v)
    _keep_best(state, parts, loss, it, o.rel_tol, feasible=violation <= 0.0)
    if accepted:
        assert proposal is not None
        state.theta, state.opt_state = proposal, new_opt
        state.accepted += 1
        state.rejections = 0
        state.trust = min(1.0, 2.0 * state.trust)
    elif lbfgs:
        # the line search found no decrease: start the memory afresh from the best point
        state.rejections += 1
        if state.rejections > o.restarts:
            state.stop_reason = "line search"
        else:
            state.theta = (state.best_theta if state.best_theta is not None
                           else state.theta).copy()
            state.opt_state = opt.init(jnp.asarray(state.theta, jnp.float64))
    else:
        state.trust *= 0.5
        state.rejections += 1
        if state.rejections >= o.max_rejections:
            state.stop_reason = "rejections"
    _update_multipliers(problem, state, opt, it)
    state.iteration = it + 1
    if spec.debug.sleep > 0:
        time.sleep(spec.debug.sleep)
    if o.patience and state.iteration - state.improved_at > o.patience:
        state.stop_reason = "converged"
    bar.describe(f"loss {loss:.4g} |g| {row['grad_norm']:.2g} "
                 f"{_describe(problem.pmap.values(state.theta))}"
                 + ("" if accepted else " (step rejected)"))
    bar.update(1)


def _keep_best(state: ckpt.TrainState, parts: dict[str, float], loss: float, it: int,
               rel_tol: float, *, feasible: bool) -> None:
    """The best iterate: feasible (no input peak beyond its bound; every iterate is when the
    spec sets no bound) with the lowest loss terms, else the lowest loss terms plus
    quadratic penalty."""
    score = parts.get("objective", loss)
    merit = score + parts.get("penalty", 0.0)
    if state.best_feasible:
        better = feasible and score < state.best_loss
    else:
        better = feasible or merit < state.best_merit
    if not better:
        return
    ref = state.best_loss
    if not math.isfinite(ref) or score < ref - rel_tol * abs(ref) or \
            (feasible and not state.best_feasible):
        state.improved_at = it
    state.best_loss, state.best_theta, state.best_iteration = score, state.theta.copy(), it
    state.best_merit, state.best_feasible = merit, feasible


def _update_multipliers(problem: Problem, state: ckpt.TrainState,
                        opt: optax.GradientTransformation, it: int) -> None:
    """Every ``update_every`` iterations: lambda <- max(0, lambda + rho g) (augmented
    Lagrangian), with g the constraint values at this iteration's theta."""
    c = problem.spec.constraint
    g = getattr(problem, "last_excess", None)
    if c.input_bound != "augmented_lagrangian" or g is None or (it + 1) % c.update_every:
        return
    state.multipliers = np.maximum(0.0, state.multipliers + c.rho * np.asarray(g, np.float64))
    problem.multipliers = state.multipliers
    if problem.spec.optimizer.name == "lbfgs":  # curvature pairs of another objective
        state.opt_state = opt.init(jnp.asarray(state.theta, jnp.float64))


def ckpt_iteration(path: pathlib.Path, h: str) -> int | None:
    """The iteration a checkpoint resumes at (for messages); None if it does not read back
    whole."""
    z = read_npz(path, set_aside=False)
    return None if z is None else int(z["iteration"])
