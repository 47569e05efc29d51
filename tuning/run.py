"""A whole tuning job: train, save the gains, run the baselines, compare, plot.

Outputs in ``out_dir``: ``tuned_gains.json`` (``fj.load_gains`` reads it), ``history.csv``,
``checkpoint.npz``, ``baseline_<method>.npz``, ``comparison.md`` / ``comparison.json``,
``spec.json``, ``loss.png``, ``eigenvalues.png``, ``baseline.png``. Every file is written
atomically; a killed job rerun with the same spec resumes and ends with the same result.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from collections.abc import Callable
from typing import Any

import fasjax as fj
from fasjax._folder import ResultsFolder, read_record
from fasjax._io import atomic_write_json, atomic_write_text
from fasjax._spec import differences
from fasjax.errors import ConfigError

from . import baseline as dfo
from . import compare, plots
from .checkpoint import TrainState, check_hash
from .optimize import make_optimizer, train
from .problem import Problem, build_problem
from .spec import Spec, result_dict, spec_hash


@dataclasses.dataclass
class TuneResult:
    """What a tuning job produced (the same data as its files)."""

    values: dict[str, Any]
    state: TrainState
    test: dict[str, dict[str, Any]]
    section5: dict[str, dict[str, dict[str, Any]]]
    baselines: dict[str, dict[str, Any]]
    verdict: str
    seconds: dict[str, float]
    out_dir: pathlib.Path


#: everything ``fasjax tune`` writes into its folder (what ``fresh`` removes)
OUTPUTS: tuple[str, ...] = ("checkpoint.npz", "baseline_*.npz", "history.csv",
                            "tuned_gains.json", "comparison.md", "comparison.json", "*.png")


def results_folder(out: str | pathlib.Path, spec: Spec) -> ResultsFolder:
    """The tuning run's results folder (see :class:`fasjax._folder.ResultsFolder`)."""
    return ResultsFolder(pathlib.Path(out), "tune", result_dict(spec), OUTPUTS)


def tune(spec: Spec, out_dir: str | pathlib.Path, *, progress: bool = True,
         fresh: bool = False, baselines: bool = True, comparison: bool = True,
         log: Callable[[str], None] = print, problem: Problem | None = None) -> TuneResult:
    """Run the tuning job of ``spec`` into ``out_dir`` (resuming a checkpoint of the same
    spec; ``fresh`` discards one). Every input error is raised before anything compiles.
    ``problem``: the training problem of ``spec`` if already built (its compiled loss and
    gradient are reused)."""
    out = pathlib.Path(out_dir)
    if problem is None:
        problem = build_problem(spec)
    elif spec_hash(problem.spec) != spec_hash(spec):
        raise ConfigError("problem was built from another spec than the one passed to tune")
    make_optimizer(spec.optimizer)
    h = spec_hash(spec)
    folder = results_folder(out, spec)
    if not fresh:
        record = read_record(out) if out.is_dir() else None
        diff = "; ".join(differences(record.spec, folder.spec)) \
            if record is not None and record.command == "tune" else ""
        for path in [out / "checkpoint.npz"] + [out / f"baseline_{m}.npz" for m in dfo.METHODS]:
            if path.exists():
                check_hash(path, h, diff)
    folder.claim(fresh)
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    state = train(problem, out, progress=progress, log=log)
    seconds["train"] = time.perf_counter() - t0
    best = state.best_theta if state.best_theta is not None else state.theta
    problem.check(best)
    values = problem.pmap.values(best)
    fj.save_gains(out / "tuned_gains.json", **values, method="gradient (tuning)",
                  spec_hash=h, train_loss=state.best_loss, best_iteration=state.best_iteration,
                  iterations=state.iteration, stop_reason=state.stop_reason,
                  control_period=spec.simulation.control_period, rho=list(spec.design.rho),
                  robust=spec.design.robust, p_method=spec.design.p_method)
    log(f"tuned gains ({state.stop_reason} after {state.iteration} iterations, best training "
        f"loss {state.best_loss:.5g} at iteration {state.best_iteration}): "
        f"{out / 'tuned_gains.json'}")

    found: dict[str, dict[str, Any]] = {}
    curves = {"gradient (" + spec.gradient.mode + ")": (state.history["rollouts"],
                                                         state.history["loss"])}
    if baselines:
        n_evals = max(1, math.ceil(spec.baseline.budget_factor * state.iteration))
        for method in spec.baseline.methods:
            t1 = time.perf_counter()
            theta_b, trace, replayed = dfo.run_baseline(
                method, lambda th: problem.value(th)[0], problem.check, problem.theta0,
                n_evals, spec.baseline.sigma, spec.baseline.seed, out, h,
                every=spec.checkpoint.every)
            seconds[method] = time.perf_counter() - t1
            found[method] = {"values": problem.pmap.values(theta_b), "best_loss": min(trace),
                             "evaluations": len(trace), "replayed": replayed}
            curves[method] = ([problem.batch * (i + 1) for i in range(len(trace))], trace)
            log(f"{method}: best training loss {min(trace):.5g} after {len(trace)} evaluations "
                f"({len(trace) * problem.batch} rollouts)")

    test: dict[str, dict[str, Any]] = {}
    sec5: dict[str, dict[str, dict[str, Any]]] = {}
    text = ""
    if comparison:
        t2 = time.perf_counter()
        test, sec5, text = _compare(problem, values, found)
        seconds["compare"] = time.perf_counter() - t2
        _write_comparison(out, spec, test, sec5, text, found, state, seconds)
        log(text)
    plots.save_all(out, state.history, curves if baselines else None)
    return TuneResult(values=values, state=state, test=test, section5=sec5, baselines=found,
                      verdict=text, seconds=seconds, out_dir=out)


def _compare(problem: Problem, values: dict[str, Any],
             found: dict[str, dict[str, Any]]) -> tuple[dict, dict, str]:
    spec = problem.spec
    sets = compare.paper_gain_sets(spec.design.mu)
    sets["tuned"] = values
    for method, info in found.items():
        sets[method] = info["values"]
    test = {name: compare.evaluate_test(problem, v, spec.test.seed, spec.test.batch)
            for name, v in sets.items()}
    sec5: dict[str, dict[str, dict[str, Any]]] = {}
    if spec.test.section5:
        for label, sampled in (("sampled", True), ("continuous", False)):
            sec5[label] = {name: compare.evaluate_section5(
                problem, v, sampled=sampled, t_final=spec.test.section5_t_final)
                for name, v in sets.items()}
    text = compare.verdict(test, spec.test.batch, spec.test.seed)
    return test, sec5, text


def _write_comparison(out: pathlib.Path, spec: Spec, test: dict, sec5: dict, text: str,
                      found: dict, state: TrainState, seconds: dict[str, float]) -> None:
    s = spec.simulation
    lines = ["# Tuned gains against the paper's hand-chosen gains", "", text, "",
             f"## Held-out test batch ({spec.test.batch} trajectories, seed {spec.test.seed}, "
             f"{s.t_final:g} s, control period {s.control_period * 1e3:g} ms)", "",
             "Errors: means over the trajectories that did not fail; input peaks: maxima; "
             "'Thm 1 held': fraction of trajectories with V <= the envelope of eq. (34).", "",
             compare.markdown_table(test, compare.TEST_COLUMNS), ""]
    titles = {"sampled": f"sample-and-hold at {s.control_period * 1e3:g} ms",
              "continuous": "continuous-time law, RK4 at 1 ms (as in the paper)"}
    for label, rows in sec5.items():
        lines += [f"## Section 5 scenario ({titles[label]}, from rest at the origin, "
                  f"d = 0.02 sin(pi t), {spec.test.section5_t_final:g} s)", "",
                  compare.markdown_table(rows, compare.SECTION5_COLUMNS), ""]
    if found:
        lines += ["## Derivative-free baselines (same rollout budget)", ""]
        lines.append(f"- gradient: best training loss {state.best_loss:.5g} after "
                     f"{state.iteration} gradient evaluations "
                     f"({seconds.get('train', math.nan):.0f} s)")
        for m, info in found.items():
            lines.append(f"- {m}: best training loss {info['best_loss']:.5g} after "
                         f"{info['evaluations']} loss evaluations "
                         f"({seconds.get(m, math.nan):.0f} s)")
        lines.append("")
    atomic_write_text(out / "comparison.md", "\n".join(lines))
    atomic_write_json(out / "comparison.json", {
        "verdict": text, "test": test, "section5": sec5,
        "baselines": {m: {k: v for k, v in info.items()} for m, info in found.items()},
        "train": {"best_loss": state.best_loss, "best_iteration": state.best_iteration,
                  "iterations": state.iteration, "stop_reason": state.stop_reason},
        "seconds": seconds})
