"""Running a falsification: every controller x property x method x seed at the same budget,
each search's calls cached (a killed run resumes to the same result), the worst case of each
(controller, property) re-simulated in float64, then ``worst.json``, ``history.csv``, the
report and the figures."""

from __future__ import annotations

import json
import math
import os
import pathlib
import sys
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from .._config import Config
from .._folder import ResultsFolder, read_json_cache, write_json_cache
from .._io import atomic_write_json, gains_to_document
from .._reference import state_on_reference
from .._setup import config_from_setup
from .._spec import check_precision_enabled
from ..controllers import entry_config, get_controller
from ._objective import Evaluator, Objective
from ._properties import PROPERTIES, Property
from ._report import write_figures, write_history, write_report
from ._result import FalsifyResult, MethodRun
from ._search import batch_shape, method_batch, run_method
from ._space import DisturbanceSpace, space_from_settings

#: everything ``fasjax falsify`` writes into its folder (what ``fresh`` removes)
OUTPUTS: tuple[str, ...] = ("parts", "calibration.json", "worst.json", "history.csv",
                            "summary.json", "report.md", "figures")
WORST_FORMAT = "fasjax-worst/1"
WORST_DESCRIPTION = (
    "Worst cases found by `fasjax falsify`. Each case is a closed loop of the planar quadrotor "
    "(eq. 1: x'' = (F/m) sin(theta) + d1, z'' = (F/m) cos(theta) - g + d2, theta'' = "
    "(J_nom u2)/J + d3 with the collective thrust F = m_nom u1) under the controller, from "
    "x0, with RK4 at dt and the law evaluated at every RK4 stage, over [0, horizon]. The "
    "controller assumes the nominal mass and inertia (mass_nominal, inertia_nominal, "
    "gravity) and commands u1 (m/s^2), u2 (rad/s^2); the true vehicle (mass, inertia) "
    "receives the thrusts the nominal model allocates, so its accelerations are scaled by "
    "m_nom/m and J_nom/J. The disturbance is d_i(t) = bias_i + sum_k (sin_ik sin(w_k t) + "
    "cos_ik cos(w_k t)) with w_k = frequencies[k] in rad/s, channel order d1, d2 (m/s^2), "
    "d3 (rad/s^2). The reference is x* = sin t, z* = cos t. 'objective' is the search's "
    "value of the property divided by its threshold (> 1 falsifies it), 'objective_f64' the "
    "same case re-simulated in float64.")


def results_folder(out: str | os.PathLike, spec: Mapping[str, Any]) -> ResultsFolder:
    """The falsification's results folder (see :class:`fasjax._folder.ResultsFolder`)."""
    return ResultsFolder(pathlib.Path(out), "falsify", dict(spec), OUTPUTS)


def base_config(spec: Mapping[str, Any]) -> Config:
    """The configuration of the spec's ``[setup]`` (the searched disturbance replaces any
    disturbance of the configuration)."""
    return config_from_setup(spec["setup"]).replace(disturbance=None)


def make_space(spec: Mapping[str, Any], cfg: Config, prop: Property) -> DisturbanceSpace:
    """The search space of a property: the spec's, about ``setup.x0`` (default: exactly on
    the reference); a property under Assumption 2 keeps the nominal vehicle."""
    x0 = spec["setup"].get("x0")
    centre = tuple(state_on_reference(cfg.reference, cfg.gravity)) if x0 is None else x0
    settings = dict(spec["space"])
    if prop.assumption2:
        settings.update(mass=None, inertia=None)
    return space_from_settings(settings, cfg.mass, cfg.inertia, cfg.gravity, centre)


def make_objective(spec: Mapping[str, Any], cfg: Config, controller: Any,
                   space: DisturbanceSpace, prop: Property,
                   precision: str | None = None) -> Objective:
    """The objective of one (controller, property) pair."""
    return Objective(cfg, controller, space, prop, horizon=spec["horizon"], dt=spec["dt"],
                     precision=precision or spec["precision"], smooth_p=spec["smooth_p"],
                     gradient=spec["gradient"])


def _gains_case(cfg: Config) -> dict[str, Any]:
    doc = gains_to_document({"x_poles": cfg.x_poles, "z_poles": cfg.z_poles,
                             "epsilon": cfg.epsilon, "mu": cfg.mu, "Q_x": cfg.Q_x,
                             "Q_z": cfg.Q_z}, file=True)
    return {**doc, "rho": list(cfg.rho), "robust": cfg.robust}


def falsify(spec: Mapping[str, Any], out: str | os.PathLike, *, fresh: bool = False,
            quiet: bool = False, command: str = "fasjax falsify") -> FalsifyResult:
    """Run the falsification of ``spec`` (:func:`fasjax.falsify.load_spec`) into the folder
    ``out``; returns the result (also written as ``worst.json``, ``history.csv``,
    ``summary.json``, ``report.md`` and ``figures/``).

    A folder of the same spec resumes: each search replays its cached calls and goes on, so
    that a run killed at any instant ends with the same worst cases. ``fresh`` starts over.
    """
    from .._progress import Progress

    check_precision_enabled(spec["precision"])
    out_dir = pathlib.Path(out)
    results_folder(out_dir, spec).claim(fresh)
    parts = out_dir / "parts"
    base = base_config(spec)
    props = [Property(**p) for p in spec["properties"]]
    n_runs = len(spec["controllers"]) * len(props) * len(spec["methods"]) * len(spec["seeds"])
    bar = Progress(n_runs * spec["budget"], unit="rollout", desc="falsify", enabled=not quiet)
    calibration_path = out_dir / "calibration.json"
    calibration = read_json_cache(calibration_path) or {}
    runs: dict[tuple[str, str], list[MethodRun]] = {}
    cases: dict[tuple[str, str], dict[str, Any]] = {}
    try:
        for entry in spec["controllers"]:
            cfg = entry_config(base, entry)
            controller = get_controller(entry["name"], cfg)
            for prop in props:
                key = (entry["label"], prop.label)
                space = make_space(spec, cfg, prop)
                obj = make_objective(spec, cfg, controller, space, prop)
                cost = _gradient_cost(spec, obj, space, f"{key[0]}/{key[1]}", calibration,
                                      calibration_path, bar)
                runs[key] = []
                for method in spec["methods"]:
                    for seed in spec["seeds"]:
                        runs[key].append(_search(spec, obj, space, method, seed, cost,
                                                 parts / f"{key[0]}__{key[1]}__{method}__s"
                                                 f"{seed}.npz", bar))
                cases[key] = _worst_case(spec, entry, cfg, controller, space, prop, runs[key])
    finally:
        bar.close()
    worst = {"format": WORST_FORMAT, "description": WORST_DESCRIPTION,
             "horizon": spec["horizon"], "dt": spec["dt"],
             "reference": "x* = sin t, z* = cos t",
             "mass_nominal": base.mass, "inertia_nominal": base.inertia,
             "gravity": base.gravity,
             "properties": [{"metric": prop.name, "description": PROPERTIES[prop.name][0],
                             "unit": prop.unit, "t_start": prop.t_start,
                             "threshold": prop.threshold, "assumption2": prop.assumption2,
                             "cases": {label: cases[(label, prop.label)]
                                       for label in (c["label"] for c in spec["controllers"])}}
                            for prop in props]}
    atomic_write_json(out_dir / "worst.json", worst)
    write_history(out_dir / "history.csv", runs)
    result = FalsifyResult(spec=dict(spec), out=out_dir, runs=runs, worst=worst)
    figures = write_figures(out_dir / "figures", result)
    write_report(out_dir, result, figures, command)
    if not quiet:
        print(f"falsify: wrote {out_dir / 'worst.json'}, report.md, history.csv and "
              f"{len(figures)} figures", file=sys.stderr)
    return result


def _gradient_cost(spec: Mapping[str, Any], obj: Objective, space: DisturbanceSpace,
                   key: str, calibration: dict[str, Any], path: pathlib.Path, bar: Any) -> float:
    """The rollouts one gradient of a point costs: the spec's number, or measured once (and
    kept in ``calibration.json``, so that a resumed run divides the budget the same way)."""
    if "gradient" not in spec["methods"]:
        return 1.0
    if spec["gradient_cost"] != "auto":
        return float(spec["gradient_cost"])
    if key not in calibration:
        bar.compiling()
        bar.describe(f"compiling and timing the gradient of {key}")
        calibration[key] = measure_gradient_cost(spec, obj, space)
        write_json_cache(path, calibration)
    return float(calibration[key])


def measure_gradient_cost(spec: Mapping[str, Any], obj: Objective,
                          space: DisturbanceSpace) -> float:
    """What a gradient of one of the gradient method's starts costs in rollouts of the
    spec's ``batch`` (:meth:`Objective.gradient_cost`, after compilation)."""
    n = method_batch("gradient", spec["batch"], spec["options"]["gradient"])
    z = space.project(space.sample(np.random.default_rng(0), max(n, spec["batch"])))
    return float(obj.gradient_cost(z[:n], unit=z[:spec["batch"]]))


def _search(spec: Mapping[str, Any], obj: Objective, space: DisturbanceSpace, method: str,
            seed: int, cost: float, path: pathlib.Path, bar: Any) -> MethodRun:
    ev = Evaluator(obj, path, cost if method == "gradient" else 1.0, spec["budget"])
    batch = method_batch(method, spec["batch"], spec["options"][method])
    n, grad = batch_shape(method, batch, spec["budget"], ev.gradient_cost)
    bar.compiling()
    bar.describe(f"{method}")
    # the gradient method's forward calls (its vertices, a screen) are compiled here too
    compile_s = obj.warm_up(n, grad) + (obj.warm_up(n, False) if grad else 0.0)
    done = [0.0]

    def advance() -> None:
        bar.update(ev.rollouts - done[0])
        done[0] = ev.rollouts

    ev.on_call = advance
    bar.describe(f"{path.stem.replace('__', ' ')}")
    run_method(method, ev, space, seed, batch, spec["options"][method])
    bar.update(spec["budget"] - done[0])  # what the last, unaffordable call left unspent
    r = ev.record
    return MethodRun(method=method, seed=seed, best_value=ev.best_value, best_z=ev.best_z,
                     rollouts=r.rollouts, seconds=r.seconds, best=r.best,
                     replayed=ev.replayed, gradient_cost=ev.gradient_cost,
                     compile_seconds=compile_s)


def _worst_case(spec: Mapping[str, Any], entry: Mapping[str, Any], cfg: Config,
                controller: Any, space: DisturbanceSpace, prop: Property,
                runs: list[MethodRun]) -> dict[str, Any]:
    """The worst case of one (controller, property): the best point of every search,
    re-simulated in float64, and each method's best at the same budget."""
    by_method: dict[str, Any] = {}
    for m in spec["methods"]:
        mine = [r for r in runs if r.method == m]
        values = [r.best_value for r in mine]
        by_method[m] = {
            "objective": max(values), "objective_median": float(np.median(values)),
            "by_seed": [{"seed": r.seed, "objective": r.best_value,
                         "rollouts": r.rollouts[-1] if r.rollouts else 0.0,
                         "seconds": r.seconds[-1] if r.seconds else 0.0} for r in mine]}
    found = [r for r in runs if r.best_z is not None]
    case: dict[str, Any] = {"controller": entry["name"], "label": entry["label"],
                            "gains": _gains_case(cfg), "by_method": by_method}
    if not found:
        case.update(objective=None, objective_f64=None, falsified=False, found_by=None)
        return case
    top = max(found, key=lambda r: r.best_value)
    assert top.best_z is not None
    case.update(space.describe(top.best_z))
    with jax.enable_x64(True):
        f64 = make_objective(spec, cfg, controller, space, prop, "float64").values(
            top.best_z[None])
    value = float(f64["exact"][0])
    case.update(objective=top.best_value, objective_f64=value,
                value_f64=value * prop.threshold if math.isfinite(value) else value,
                failed_f64=bool(f64["metrics"]["failed"][0]),
                falsified=bool(value > 1.0), found_by={"method": top.method,
                                                       "seed": top.seed},
                z=[float(v) for v in top.best_z])
    if prop.assumption2:
        channel = "z" if prop.name.endswith("z") else "x"
        psi = float(f64["metrics"][f"psi_{channel}_max"][0])
        bound = float(cfg.rho[1] if channel == "z" else cfg.rho[0])
        case["assumption2"] = {"channel": channel, "psi_max": psi, "rho": bound,
                               "holds": bool(psi <= bound)}
    return case


def load_worst(path: str | os.PathLike) -> dict[str, Any]:
    """Read a ``worst.json`` file."""
    return json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
