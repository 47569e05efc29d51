"""Running a comparison: every controller on the paper's scenario and on a Monte-Carlo batch,
each finished (scenario, controller) result kept as a checksummed part, then the report."""

from __future__ import annotations

import math
import os
import pathlib
import sys
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from .. import families as fam
from .._config import Config, paper_setup
from .._disturbance import SumOf
from .._folder import ResultsFolder, read_npz, write_npz
from .._io import atomic_write_json, atomic_write_text
from .._progress import STEP_UNIT, Progress
from .._schemas import COMPARE_FORMAT
from .._simulate import simulate, simulate_batch, steps_for
from .._spec import check_precision_enabled, settings_hash
from ..controllers import describe_controllers, entry_config, entry_controller
from ._report import batch_statistics, markdown_report, plot_batch, plot_paper, scalar_metrics

#: everything ``fasjax compare`` writes into its folder (what ``fresh`` removes)
OUTPUTS: tuple[str, ...] = ("parts", "report.md", "summary.json", "paper_errors.png",
                            "paper_inputs.png", "batch_metrics.png")
KINDS: tuple[str, ...] = ("paper", "batch")


def results_folder(out: str | os.PathLike, spec: Mapping[str, Any]) -> ResultsFolder:
    """The comparison's results folder ``out`` (see :class:`fasjax._folder.ResultsFolder`)."""
    return ResultsFolder(pathlib.Path(out), "compare", dict(spec), OUTPUTS)


def fingerprint(spec: Mapping[str, Any], part: str, controller: Any) -> str:
    """The spec (controllers aside) + the controller's structure and parameter values: a
    finished part is reused only under the same fingerprint (after editing a controller's
    code, pass ``fresh``)."""
    leaves, treedef = jax.tree_util.tree_flatten(controller)
    keep = {k: v for k, v in spec.items() if k != "controllers"}
    return settings_hash({**keep, "part": part,
                          "controller": {"structure": str(treedef),
                                         "leaves": [np.asarray(leaf, dtype=float)
                                                    for leaf in leaves]}})


def batch_scenarios(cfg: Config, spec: Mapping[str, Any]) -> tuple[np.ndarray, Any, Any]:
    """The Monte-Carlo batch: ``(x0s (n, 6), disturbances, true plants)`` of the spec's seed."""
    b = spec["batch"]
    n, T, mm = b["n"], b["t_final"], b["mismatch"]
    k = jax.random.split(jax.random.PRNGKey(b["seed"]), 5)
    x0s = fam.perturb_states(k[0], n, (0.0, 1.0, 0.0, 1.0, 0.0, 0.0), b["state_scale"],
                             theta_limit=cfg.theta_limit)
    dist = SumOf((fam.sample_sinusoids(k[1], n, amplitude=(0.0, 0.05)),
                  fam.sample_gusts(k[2], n, onset=(0.0, T / 2), duration=(0.5, 3.0),
                                   size=(-0.1, 0.1)),
                  fam.sample_biases(k[3], n, size=(-0.02, 0.02))))
    plants = fam.sample_plants(k[4], n, mass=(cfg.mass * (1 - mm), cfg.mass * (1 + mm)),
                               inertia=(cfg.inertia * (1 - mm), cfg.inertia * (1 + mm)),
                               gravity=(cfg.gravity, cfg.gravity))
    return x0s, dist, plants


def _dtype(spec: Mapping[str, Any]) -> Any:
    return np.dtype(spec["precision"])


def run_paper(cfg: Config, ctrl: Any, spec: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The paper's scenario (from rest at the origin) for one controller: sampled errors,
    inputs and the metrics (``m_<name>``)."""
    dt = spec["dt"]
    n = steps_for(spec["t_final"], dt)
    every = max(1, round(0.01 / dt))
    every = every if n % every == 0 else 1
    res = simulate(cfg, np.zeros(6), t_final=spec["t_final"], dt=dt, save_every=every,
                   controller=ctrl, diagnostics="basic", dtype=_dtype(spec))
    out = {"time": res.time, "errors": res.errors, "inputs": res.inputs_raw}
    out.update({f"m_{k}": np.asarray(v) for k, v in res.metrics.items()})
    return out


def run_batch(cfg: Config, ctrl: Any, spec: Mapping[str, Any], scen: tuple) -> dict:
    """The Monte-Carlo batch for one controller: per-trajectory metrics (``m_<name>``)."""
    x0s, dist, plants = scen
    out = simulate_batch(cfg, x0s, dist, plants=plants, t_final=spec["batch"]["t_final"],
                         dt=spec["dt"], controller=ctrl, diagnostics="basic",
                         dtype=_dtype(spec))
    return {f"m_{k}": np.asarray(v) for k, v in out.metrics.items()}


def _metrics_of(data: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k[2:]: data[k] for k in data if k.startswith("m_")}


def run_compare(spec: Mapping[str, Any], out: str | os.PathLike, *, fresh: bool = False,
                quiet: bool = False, command: str = "fasjax compare") -> dict[str, Any]:
    """Run the comparison of ``spec`` (:func:`fasjax.compare.load_spec`) into the folder
    ``out``; returns the summary (also written as ``summary.json``).

    A folder of the same spec resumes: every finished part is reused, so a killed run loses
    nothing. ``fresh`` recomputes everything (e.g. after editing a controller's code).
    """
    check_precision_enabled(spec["precision"])
    out_dir = pathlib.Path(out)
    results_folder(out_dir, spec).claim(fresh)
    parts = out_dir / "parts"
    cfg = paper_setup(spec["gains"])
    labels = [c["label"] for c in spec["controllers"]]
    scen = None
    found: dict[str, dict[str, dict[str, np.ndarray]]] = {k: {} for k in KINDS}
    jobs = []
    for entry in spec["controllers"]:
        ctrl = entry_controller(cfg, entry)
        for kind in KINDS:
            key = fingerprint(spec, f"{kind}/{entry['label']}", ctrl)
            path = parts / f"{kind}__{entry['label']}.npz"
            data = read_npz(path)
            if data is not None and str(data.get("key", "")) != key:
                data = None
            jobs.append((entry, kind, ctrl, key, path, data))
    steps = {"paper": steps_for(spec["t_final"], spec["dt"]),
             "batch": spec["batch"]["n"] * steps_for(spec["batch"]["t_final"], spec["dt"])}
    bar = Progress(sum(steps[j[1]] for j in jobs), desc="compare", unit=STEP_UNIT,
                   enabled=not quiet,
                   initial=sum(steps[j[1]] for j in jobs if j[5] is not None))

    def say(msg: str) -> None:
        if not quiet:
            bar.write(f"compare: {msg}")

    try:
        for entry, kind, ctrl, key, path, data in jobs:
            label = entry["label"]
            if data is None:
                say(f"{kind} scenario, {label} ...")
                bar.describe(f"{kind} scenario, {label}")
                ccfg = entry_config(cfg, entry)
                if kind == "paper":
                    data = run_paper(ccfg, ctrl, spec)
                else:
                    scen = batch_scenarios(cfg, spec) if scen is None else scen
                    data = run_batch(ccfg, ctrl, spec, scen)
                write_npz(path, {**data, "key": np.asarray(key)})
                bar.update(steps[kind])
            else:
                say(f"{kind} scenario, {label}: reusing {path}")
            found[kind][label] = data
    finally:
        bar.close()
    docs = describe_controllers()
    summary = {"format": COMPARE_FORMAT,
               "settings": {**spec, "command": command, "version": _version()},
               "controllers": {c["label"]: docs[c["name"]] + (
                   "" if c["gains"] is None else " (tuned gains)") for c in spec["controllers"]},
               "paper": {n: scalar_metrics(_metrics_of(found["paper"][n])) for n in labels},
               "batch": {n: batch_statistics(_metrics_of(found["batch"][n])) for n in labels}}
    figures = plot_paper({n: found["paper"][n] for n in labels}, cfg.u_max, out_dir)
    figures += plot_batch({n: _metrics_of(found["batch"][n]) for n in labels}, cfg.u_max,
                          out_dir)
    atomic_write_json(out_dir / "summary.json", summary)
    atomic_write_text(out_dir / "report.md", markdown_report(summary, figures))
    if not quiet:
        print(f"compare: wrote {out_dir / 'report.md'}, summary.json and {len(figures)} "
              "figures", file=sys.stderr)
        if any(not math.isfinite(summary["paper"][n]["max_abs_ex"]) for n in labels):
            print("compare: note: a paper-scenario run failed; see the report", file=sys.stderr)
    return summary


def _version() -> str:
    from .. import __version__

    return __version__
