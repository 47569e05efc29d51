"""Derivative-free baselines at the same rollout budget as the gradient run.

Both search the same unconstrained theta with the same loss on the same training batch,
using forward rollouts only (one evaluation = one rollout of the batch):

* ``random_search``: a (1+1) evolution strategy in numpy (Gaussian steps around the best
  point so far, step size adapted by the 1/5 success rule);
* ``cma``: CMA-ES from the ``cma`` package (its population 4 + 3 ln n unless ``popsize``;
  the initial step ``sigma`` in theta units: the parameters are gaps and logarithms, so 0.3
  moves each by about a third of its starting scale).

Resumable without pickling: both algorithms are deterministic given their seed and the
sequence of loss values, so the cache holds only the values evaluated so far; a restarted
run replays them (no rollout) and continues.
"""

from __future__ import annotations

import math
import pathlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fasjax import _spec
from fasjax._folder import read_npz, write_npz

from . import checkpoint as ckpt

#: loss given to a candidate whose gains the core rejects (never happens by construction
#: except for an ill-conditioned V) or whose loss is not finite
INFEASIBLE = 1e6


class CachedLoss:
    """``f(theta)`` with every value appended to an atomic cache file (replayed on resume)."""

    def __init__(self, value: Callable[[np.ndarray], float],
                 check: Callable[[np.ndarray], Any], path: pathlib.Path, spec_hash: str,
                 every: int) -> None:
        self.value, self.check, self.path, self.hash, self.every = (value, check, path,
                                                                    spec_hash, every)
        self.values: list[float] = []
        self.seconds: list[float] = []
        self.calls = 0
        if path.exists():
            ckpt.check_hash(path, spec_hash)
            z = read_npz(path)  # a damaged cache is set aside and the search starts over
            if z is not None:
                self.values = [float(v) for v in z["values"]]
                self.seconds = [float(v) for v in z["seconds"]] if "seconds" in z else \
                    [0.0] * len(self.values)
        self.replayed = len(self.values)

    def __call__(self, theta: np.ndarray) -> float:
        i = self.calls
        self.calls += 1
        if i < len(self.values):
            return self.values[i]
        t0 = time.perf_counter()
        try:
            self.check(theta)
            v = float(self.value(theta))
            v = v if math.isfinite(v) else INFEASIBLE
        except ValueError:
            v = INFEASIBLE
        self.values.append(v)
        self.seconds.append(time.perf_counter() - t0)
        if len(self.values) % self.every == 0:
            self.flush()
        return v

    def flush(self) -> None:
        write_npz(self.path, {"spec_hash": np.asarray(self.hash),
                              "values": np.asarray(self.values, np.float64),
                              "seconds": np.asarray(self.seconds, np.float64)})


def random_search(f: Callable[[np.ndarray], float], theta0: np.ndarray, n_evals: int,
                  sigma: float, seed: int, popsize: int = 0) -> tuple[np.ndarray, list[float]]:
    """(1+1)-ES: returns (best theta, loss of every evaluation in order)."""
    rng = np.random.default_rng(seed)
    best = np.asarray(theta0, np.float64).copy()
    best_f = f(best)
    trace = [best_f]
    s = sigma
    while len(trace) < n_evals:
        cand = best + s * rng.standard_normal(best.shape)
        fc = f(cand)
        trace.append(fc)
        if fc < best_f:
            best, best_f = cand, fc
            s *= math.exp(0.8)
        else:
            s *= math.exp(-0.2)
    return best, trace


def cma_es(f: Callable[[np.ndarray], float], theta0: np.ndarray, n_evals: int, sigma: float,
           seed: int, popsize: int = 0) -> tuple[np.ndarray, list[float]]:
    """CMA-ES (``cma`` package; population ``popsize``, 0 for its default 4 + 3 ln n):
    returns (best theta, loss of every evaluation in order)."""
    import cma

    opts: dict[str, Any] = {"seed": seed + 1, "verbose": -9, "maxfevals": n_evals}
    if popsize:
        opts["popsize"] = int(popsize)
    es = cma.CMAEvolutionStrategy(np.asarray(theta0, np.float64), sigma, opts)
    trace: list[float] = []
    best, best_f = np.asarray(theta0, np.float64).copy(), math.inf
    while len(trace) < n_evals:
        xs = es.ask()
        xs = xs[: n_evals - len(trace)]
        fs = [f(np.asarray(x)) for x in xs]
        trace.extend(fs)
        for x, v in zip(xs, fs, strict=True):
            if v < best_f:
                best, best_f = np.asarray(x).copy(), v
        if len(xs) == es.popsize:
            es.tell(xs, fs)
        else:
            break
    return best, trace


METHODS: dict[str, Callable[..., tuple[np.ndarray, list[float]]]] = {
    "random_search": random_search, "cma": cma_es}


def run_baseline(method: str, value: Callable[[np.ndarray], float],
                 check: Callable[[np.ndarray], Any], theta0: np.ndarray, n_evals: int,
                 sigma: float, seed: int, out_dir: pathlib.Path, spec_hash: str,
                 every: int = 10, popsize: int = 0,
                 record: dict[str, Any] | None = None) -> tuple[np.ndarray, list[float], int]:
    """Run ``method`` with a resumable cache ``baseline_<method>.npz``; returns (best theta,
    trace of losses, number of evaluations replayed from the cache). ``record`` receives the
    seconds of every evaluation (``"seconds"``)."""
    if method not in METHODS:
        raise _spec.unknown("baseline method", method, METHODS)
    f = CachedLoss(value, check, out_dir / f"baseline_{method}.npz", spec_hash, every)
    best, trace = METHODS[method](f, theta0, n_evals, sigma, seed, popsize)
    f.flush()
    if record is not None:
        record["seconds"] = list(f.seconds)
    return best, trace, f.replayed
