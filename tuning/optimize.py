"""Gradient descent on the tuning loss with optax: clipping, a schedule, checkpoints, a guard.

Each iteration evaluates the loss and its gradient at theta, proposes the optax step, and
checks the proposed gains with the core library (``Config.replace`` validates Condition 1,
distinct eigenvalues, det V != 0 and eps > 0). A failing proposal is rejected: theta and the
optimiser state stay, and the next step is halved. A non-finite loss or gradient stops the
run; the last checkpoint (written before that iteration) is kept. Every ``every``
iterations the whole state goes to ``checkpoint.npz`` atomically, so that a run killed at
any instant resumes to the same result.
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
}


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
    """``chain(clip_by_global_norm(clip_norm), <name>(schedule))``."""
    if o.name not in OPTIMIZERS:
        raise _unknown("optimiser", o.name, OPTIMIZERS)
    return optax.chain(optax.clip_by_global_norm(o.clip_norm),
                       OPTIMIZERS[o.name](make_schedule(o)))


def _row(problem: Problem, it: int, theta: np.ndarray, loss: float, grad: np.ndarray,
         parts: dict[str, float], lr: float, accepted: bool, trust: float) -> dict[str, float]:
    v = problem.pmap.values(theta)
    row = {"iteration": float(it), "loss": loss, "grad_norm": float(np.linalg.norm(grad)),
           "learning_rate": lr, "trust": trust, "accepted": float(accepted),
           "rollouts": float((it + 1) * problem.batch), "epsilon": v["epsilon"], "mu": v["mu"]}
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
            f"z[{' '.join(fmt(p) for p in values['z_poles'])}] eps {values['epsilon']:.3g}")


def train(problem: Problem, out_dir: str | pathlib.Path, *, progress: bool = True,
          resume: bool = True, log: Callable[[str], None] = print) -> ckpt.TrainState:
    """Run (or resume) gradient descent; returns the final state (best theta included).

    Raises :class:`NonFiniteError` on a NaN/inf loss or gradient, naming the iteration.
    """
    from tqdm.auto import tqdm

    spec: Spec = problem.spec
    o = spec.optimizer
    out = pathlib.Path(out_dir)
    path = out / "checkpoint.npz"
    h = spec_hash(spec)
    opt = make_optimizer(o)
    schedule = make_schedule(o)
    with jax.enable_x64(True):
        template = opt.init(jnp.asarray(problem.theta0, jnp.float64))
        if resume and path.exists():
            state = ckpt.load(path, h, template)
            log(f"resuming from {path} at iteration {state.iteration}")
        else:
            state = ckpt.TrainState(iteration=0, theta=problem.theta0.copy(),
                                    opt_state=template)
        bar = tqdm(total=o.iterations, initial=state.iteration, disable=not progress,
                   desc="tune", dynamic_ncols=True)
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
        kept = (f"the last good checkpoint (iteration {ckpt_iteration(path, h)}) is kept in "
                f"{path}" if path.exists() else "no checkpoint had been written yet")
        raise NonFiniteError(f"the {what} became non-finite at iteration {it} (loss = {loss}); "
                             f"the run stopped and {kept}")
    theta = jnp.asarray(state.theta, jnp.float64)
    with jax.numpy_dtype_promotion("standard"):  # optax mixes Python floats and int32 counts
        updates, new_opt = opt.update(jnp.asarray(grad, jnp.float64), state.opt_state, theta)
    proposal = state.theta + state.trust * np.asarray(updates, np.float64)
    try:
        problem.check(proposal)
        accepted = True
    except ValueError:
        accepted = False
    with jax.numpy_dtype_promotion("standard"):
        lr = float(schedule(state.accepted))
    row = _row(problem, it, state.theta, loss, grad, parts, lr, accepted, state.trust)
    row["seconds"] = time.perf_counter() - t0
    for k, v in row.items():
        state.history.setdefault(k, []).append(v)
    if loss < state.best_loss:
        if loss < state.best_loss - o.rel_tol * abs(state.best_loss) or \
                not math.isfinite(state.best_loss):
            state.improved_at = it
        state.best_loss, state.best_theta, state.best_iteration = loss, state.theta.copy(), it
    if accepted:
        state.theta, state.opt_state = proposal, new_opt
        state.accepted += 1
        state.rejections = 0
        state.trust = min(1.0, 2.0 * state.trust)
    else:
        state.trust *= 0.5
        state.rejections += 1
        if state.rejections >= o.max_rejections:
            state.stop_reason = "rejections"
    state.iteration = it + 1
    if spec.debug.sleep > 0:
        time.sleep(spec.debug.sleep)
    if o.patience and state.iteration - state.improved_at > o.patience:
        state.stop_reason = "converged"
    bar.update(1)
    bar.set_postfix_str(f"loss {loss:.4g} |g| {row['grad_norm']:.2g} "
                        f"{_describe(problem.pmap.values(state.theta))}"
                        + ("" if accepted else " (step rejected)"))


def ckpt_iteration(path: pathlib.Path, h: str) -> int:
    """The iteration a checkpoint resumes at (for messages)."""
    with np.load(path, allow_pickle=False) as z:
        return int(z["iteration"])
