"""A whole tuning job: train, save the gains, race the derivative-free baselines, tune for the
worst case (optionally), compare, plot.

Outputs in ``out_dir``: ``tuned_gains.json`` (``fj.load_gains`` reads it), ``history.csv``,
``checkpoint.npz``, ``baseline_<method>.npz``, ``robust_gains.json`` and ``robust/`` (with
``[robust] enabled``), ``seed_<k>/`` (the race's further seeds), ``comparison.md`` /
``comparison.json``, ``spec.json``, ``loss.png``, ``eigenvalues.png``, ``baseline.png``.
Every file is written atomically; a killed job rerun with the same spec resumes and ends with
the same result.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import fasjax as fj
from fasjax._folder import ResultsFolder, read_record
from fasjax._io import atomic_write_json, atomic_write_text
from fasjax._schemas import TUNE_FORMAT
from fasjax._spec import differences
from fasjax.errors import ConfigError

from . import baseline as dfo
from . import compare, plots, race, robust
from .checkpoint import TrainState, check_hash
from .optimize import make_optimizer
from .problem import Problem, build_problem
from .spec import Spec, result_dict, spec_hash

#: everything ``fasjax tune`` writes into its folder (what ``fresh`` removes)
OUTPUTS: tuple[str, ...] = ("checkpoint*.npz", "baseline_*.npz", "history.csv",
                            "tuned_gains.json", "robust_gains.json", "robust", "seed_*",
                            "comparison.md", "comparison.json", "*.png")


def results_folder(out: str | pathlib.Path, spec: Spec) -> ResultsFolder:
    """The tuning run's results folder (see :class:`fasjax._folder.ResultsFolder`)."""
    return ResultsFolder(pathlib.Path(out), "tune", result_dict(spec), OUTPUTS)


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
    robust: dict[str, Any] | None = None
    race: dict[str, dict[str, Any]] | None = None


def _save_gains(path: pathlib.Path, values: dict[str, Any], spec: Spec, **meta: Any) -> None:
    fj.save_gains(path, **values, spec_hash=spec_hash(spec),
                  control_period=spec.simulation.control_period, rho=list(spec.design.rho),
                  robust=spec.design.robust, p_method=spec.design.p_method, **meta)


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
    seeds = spec.baseline.seeds if baselines else 1
    runs_by_seed = []
    state: TrainState | None = None
    for k in range(seeds):
        prob_k, state_k, runs = race.run_seed(spec, k, out if k == 0 else out / f"seed_{k}",
                                              problem=problem if k == 0 else None,
                                              progress=progress and k == 0,
                                              log=log if k == 0 else (lambda s: None),
                                              baselines=baselines)
        if k == 0:
            problem, state = prob_k, state_k
        runs_by_seed.append(runs)
    assert state is not None
    seconds["train_and_race"] = time.perf_counter() - t0
    best = state.best_theta if state.best_theta is not None else state.theta
    problem.check(best)
    values = problem.pmap.values(best)
    _save_gains(out / "tuned_gains.json", values, spec, method="gradient (tuning)",
                train_loss=state.best_loss, best_iteration=state.best_iteration,
                iterations=state.iteration, stop_reason=state.stop_reason,
                feasible_on_training_batch=state.best_feasible)
    log(f"tuned gains ({state.stop_reason} after {state.iteration} iterations, best training "
        f"loss {state.best_loss:.5g} at iteration {state.best_iteration}, input bound "
        f"{'kept' if state.best_feasible else 'broken'} on the training batch): "
        f"{out / 'tuned_gains.json'}")

    robust_info = None
    if spec.robust.enabled:
        t1 = time.perf_counter()
        theta_r, kept = robust.robust_tune(problem, best, out, multipliers=state.multipliers,
                                           progress=False, log=log)
        robust_values = problem.pmap.values(theta_r)
        _save_gains(out / "robust_gains.json", robust_values, spec, method="min-max (robust)",
                    worst_cases=int(sum(len(k) for k in kept)))
        seconds["robust"] = time.perf_counter() - t1
        robust_info = {"values": robust_values}

    race_summary = race.summary(runs_by_seed) if baselines else None
    found = {m: {"values": r.values, "best_merit": r.best_merit, "rollouts": r.rollouts[-1],
                 "seconds": r.seconds[-1]} for m, r in runs_by_seed[0].items()
             if m != "gradient"}
    test: dict[str, dict[str, Any]] = {}
    sec5: dict[str, dict[str, dict[str, Any]]] = {}
    text = ""
    if comparison:
        t2 = time.perf_counter()
        sets = compare.paper_gain_sets(spec.design.mu)
        sets[race.method_label(spec, "gradient")] = values
        for m, info in found.items():
            sets[race.method_label(spec, m)] = info["values"]
        if robust_info is not None:
            sets["robust (min-max)"] = robust_info["values"]
        test = {name: compare.evaluate_test(problem, v, spec.test.seed, spec.test.batch)
                for name, v in sets.items()}
        if seeds > 1:
            _spread_over_seeds(problem, spec, runs_by_seed, test)
        if robust_info is not None:
            robust_info["worst_case"] = _worst_cases(problem, spec, sets, out)
        if spec.test.section5:
            for label, sampled in (("sampled", True), ("continuous", False)):
                sec5[label] = {name: compare.evaluate_section5(
                    problem, v, sampled=sampled, t_final=spec.test.section5_t_final)
                    for name, v in sets.items()}
        text = compare.verdict(test, spec.test.batch, spec.test.seed)
        seconds["compare"] = time.perf_counter() - t2
        _write_comparison(out, spec, test, sec5, text, runs_by_seed, race_summary, state,
                          robust_info, seconds)
        log(text)
    curves = {race.method_label(spec, m): (r.rollouts, r.seconds, r.merit)
              for m, r in runs_by_seed[0].items()}
    plots.save_all(out, state.history, curves if baselines else None)
    return TuneResult(values=values, state=state, test=test, section5=sec5, baselines=found,
                      verdict=text, seconds=seconds, out_dir=out, robust=robust_info,
                      race=race_summary)


def _spread_over_seeds(problem: Problem, spec: Spec, runs_by_seed: list[dict],
                       test: dict[str, dict[str, Any]]) -> None:
    """The held-out loss of every seed's result, per method: median, min, max."""
    for m in runs_by_seed[0]:
        losses = [compare.evaluate_test(problem, r[m].values, spec.test.seed,
                                        spec.test.batch)["loss"] for r in runs_by_seed]
        row = test[race.method_label(spec, m)]
        row.update(loss_median=float(np.median(losses)), loss_min=float(np.min(losses)),
                   loss_max=float(np.max(losses)), seeds=len(losses))


def _worst_cases(problem: Problem, spec: Spec, sets: dict[str, dict[str, Any]],
                 out: pathlib.Path) -> dict[str, float]:
    """The worst loss of one trajectory a fresh search finds against each gain set."""
    found = {}
    for name in ("paper printed", race.method_label(spec, "gradient"), "robust (min-max)"):
        if name in sets:
            slug = name.split(" ")[0]
            found[name], _ = robust.worst_case(problem, sets[name], spec.baseline.seed + 7,
                                               out / "robust" / f"fresh_{slug}.npz")
    return found


def _write_comparison(out: pathlib.Path, spec: Spec, test: dict, sec5: dict, text: str,
                      runs_by_seed: list[dict], race_summary: dict | None, state: TrainState,
                      robust_info: dict | None, seconds: dict[str, float]) -> None:
    s = spec.simulation
    lines = ["# Tuned gains against the paper's hand-chosen gains and the derivative-free "
             "baselines", "", "## Findings", "", "- " + text]
    if robust_info is not None and "worst_case" in robust_info:
        wc = robust_info["worst_case"]
        lines.append("- Worst loss of one trajectory a fresh search found (gradient ascent "
                     "over the [robust] space, new starts): " + "; ".join(
                         f"{k} {v:.4g}" for k, v in wc.items()) + ".")
    if race_summary:
        best = min(race_summary, key=lambda m: race_summary[m]["merit_median"])
        lines.append(f"- Lowest median training merit over {len(runs_by_seed)} seed(s): "
                     f"{race.method_label(spec, best)} "
                     f"({race_summary[best]['merit_median']:.5g}).")
    lines += ["", f"## Held-out test batch ({spec.test.batch} trajectories, seed "
              f"{spec.test.seed}, {s.t_final:g} s, control period {s.control_period * 1e3:g} "
              f"ms, post-transient window from t_settle = "
              f"{0.5 * s.t_final if s.t_settle is None else s.t_settle:g} s)", "",
              "Test loss: the spec's loss terms over every trajectory (a failure counted by its "
              "term); errors: means over the trajectories that did not fail, the count left "
              "out marked; input peaks: maxima; 'share beyond the input bound': trajectories "
              "whose |u1| or |u2| exceeded it.", "",
              compare.markdown_table(test, compare.TEST_COLUMNS), ""]
    if any("loss_median" in r for r in test.values()):
        lines += ["Over the race's seeds (each a new training batch), the held-out loss of "
                  "each method's result:", "", "| method | median | min | max |",
                  "|---|---|---|---|"]
        lines += [f"| {k} | {r['loss_median']:.4g} | {r['loss_min']:.4g} | "
                  f"{r['loss_max']:.4g} |" for k, r in test.items() if "loss_median" in r]
        lines.append("")
    if race_summary:
        lines += [f"## The race (training merit: loss terms + the input bound's quadratic "
                  f"penalty; {len(runs_by_seed)} seed(s), median [min, max])", "",
                  "| method | best merit | rollouts | seconds | rollouts to within 1 % of "
                  "the best | seconds to within 1 % |", "|---|---|---|---|---|---|"]
        for m, r in race_summary.items():
            def fmt(v: Any, f: str = ".3g") -> str:
                return "not reached" if v is None else format(v, f)
            lines.append(f"| {race.method_label(spec, m)} | {r['merit_median']:.5g} "
                         f"[{r['merit_min']:.5g}, {r['merit_max']:.5g}] | {r['rollouts']:.0f} "
                         f"| {r['seconds']:.1f} | {fmt(r['rollouts_to_reach'])} | "
                         f"{fmt(r['seconds_to_reach'])} |")
        lines.append("")
    titles = {"sampled": f"sample-and-hold at {s.control_period * 1e3:g} ms",
              "continuous": "continuous-time law, RK4 at 1 ms (as in the paper)"}
    for label, rows in sec5.items():
        lines += [f"## Section 5 scenario ({titles[label]}, from rest at the origin, "
                  f"d = 0.02 sin(pi t), {spec.test.section5_t_final:g} s)", "",
                  compare.markdown_table(rows, compare.SECTION5_COLUMNS), ""]
    atomic_write_text(out / "comparison.md", "\n".join(lines))
    atomic_write_json(out / "comparison.json", {
        "format": TUNE_FORMAT, "verdict": text, "test": test, "section5": sec5,
        "race": race_summary, "robust": robust_info,
        "train": {"best_loss": state.best_loss, "best_iteration": state.best_iteration,
                  "iterations": state.iteration, "stop_reason": state.stop_reason,
                  "feasible": state.best_feasible, "gradient_cost": state.gradient_cost},
        "seconds": {k: v for k, v in seconds.items() if math.isfinite(v)}})
