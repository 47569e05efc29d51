"""JSON Schemas (draft 2020-12) of every summary the commands write, one per format.

``docs/schemas/<name>.json`` is each schema written out by :func:`schema_texts`
(:func:`write_schemas` writes them; ``docs/gallery.py`` calls it); the tests check that the
stored files agree with the code and validate every summary a small run of each command
writes against them.

Conventions: lengths in m, times in s, angles in rad, inputs u1 in m/s², u2 in rad/s²,
thrusts in N. In the summaries of ``sweep``, ``compare``, ``falsify`` and ``tune``, a
non-finite number is the string ``"inf"``, ``"-inf"`` or ``"nan"`` (the project's JSON
convention, :func:`fasjax._io.atomic_write_json`); ``reproduce`` writes ``null`` instead.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

from .reproduce._schema import SUMMARY_SCHEMA as REPRODUCE_SUMMARY

_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_INT = {"type": "integer", "minimum": 0}
#: a number, or the string of a non-finite one
_NUM = {"oneOf": [{"type": "number"}, {"enum": ["inf", "-inf", "nan"]}]}
_NUM_OR_NULL = {"oneOf": [{"type": "number"}, {"enum": ["inf", "-inf", "nan"]},
                          {"type": "null"}]}
_VEC = {"type": "array", "items": _NUM}


def _obj(props: dict[str, Any], required: list[str] | None = None, *,
         extra: Any = False) -> dict[str, Any]:
    return {"type": "object", "properties": props,
            "required": list(props) if required is None else required,
            "additionalProperties": extra}


def _map(values: Any) -> dict[str, Any]:
    """An object whose keys are names (controllers, gain sets) and whose values follow
    ``values``."""
    return {"type": "object", "additionalProperties": values}


def _document(name: str, title: str, description: str, body: dict[str, Any]) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"https://fasjax.invalid/schemas/{name}.json", "title": title,
            "description": description, **body}


# ---- fasjax sweep: summary.json ----------------------------------------------------------
SWEEP_FORMAT = "fasjax-sweep-summary/1"
_STATS = _obj({k: _NUM_OR_NULL for k in ("mean", "median", "p95", "p99", "max")})
_SWEEP_CONTROLLER = _obj({
    "trajectories": _INT, "failed": _INT, "failure_rate": _NUM_OR_NULL,
    "nonfinite_unflagged": _INT, "included": _INT, "input_bound_violation_rate": _NUM_OR_NULL,
    "metrics": _map(_STATS),
    "theorem1": _obj({"assumption2_satisfied": _INT, "checked_channels": _STR,
                      "inside_bound_fraction": _NUM_OR_NULL,
                      "inside_x_fraction": _NUM_OR_NULL, "inside_z_fraction": _NUM_OR_NULL,
                      "failed_with_assumption2_so_far": _INT})})
_SWEEP_CELL = _obj({"cell": _INT, "values": _map({"type": "number"}),
                    "controllers": _map(_map(_NUM_OR_NULL))})
SWEEP_SUMMARY = _document(
    "sweep_summary", "fasjax sweep summary.json",
    "Statistics of a Monte-Carlo sweep per controller: failure and input-bound rates, the "
    "error metrics' mean, median, 95th and 99th percentiles and maximum over the "
    "trajectories that did not fail (m; peak_u1 m/s², peak_u2 rad/s²), the Theorem 1 check "
    "among the trajectories that satisfied Assumption 2, and per grid cell (with a grid).",
    _obj({"format": {"const": SWEEP_FORMAT}, "spec_hash": _STR, "name": _STR,
          "scenarios": _INT, "samples_per_cell": _INT, "cells": _INT, "horizon_s": _NUM,
          "dt_s": _NUM, "precision": {"enum": ["float32", "float64"]}, "rho": _VEC,
          "theorem1_tol": _NUM, "controllers": _map(_SWEEP_CONTROLLER),
          "grid": _obj({"axes": {"type": "array", "items": _STR},
                        "cells": {"type": "array", "items": _SWEEP_CELL}})},
         required=["format", "spec_hash", "name", "scenarios", "samples_per_cell", "cells",
                   "horizon_s", "dt_s", "precision", "rho", "theorem1_tol", "controllers"]))

# ---- fasjax compare: summary.json --------------------------------------------------------
COMPARE_FORMAT = "fasjax-compare-summary/1"
_COMPARE_METRICS = ("max_abs_ex", "max_abs_ez", "rms_ex", "rms_ez", "max_abs_ex_tail",
                    "max_abs_ez_tail", "peak_u1", "peak_u2", "violation_fraction",
                    "min_thrust")
_CONTROLLER_ENTRY = _obj({"label": _STR, "name": _STR,
                          "gains": {"type": ["object", "null"]}})
COMPARE_SUMMARY = _document(
    "compare_summary", "fasjax compare summary.json",
    "Each controller on the paper's scenario (one trajectory: its metrics) and on a seeded "
    "Monte-Carlo batch (median, 95th percentile and worst value of each metric over the "
    "trajectories that did not fail; min_thrust's 95th percentile is its 5th). Units: "
    "errors m, peak_u1 m/s², peak_u2 rad/s², min_thrust N, violation_fraction of the time.",
    _obj({"format": {"const": COMPARE_FORMAT},
          "settings": _obj({
              "format": _STR, "gains": {"enum": ["printed", "stated"]}, "t_final": _NUM,
              "dt": _NUM, "precision": {"enum": ["float32", "float64"]},
              "batch": _obj({"n": _INT, "t_final": _NUM, "seed": {"type": "integer"},
                             "state_scale": _VEC, "mismatch": _NUM}),
              "controllers": {"type": "array", "items": _CONTROLLER_ENTRY},
              "command": _STR, "version": _STR}),
          "controllers": _map(_STR),
          "paper": _map(_obj({**{k: _NUM for k in _COMPARE_METRICS}, "failed": _BOOL,
                              "t_fail": _NUM, "bound_violation": _BOOL})),
          "batch": _map(_obj({"n": _INT, "failures": _INT, "violations": _INT,
                              "metrics": _obj({k: {"oneOf": [
                                  {"type": "null"},
                                  _obj({"median": _NUM, "p95": _NUM, "worst": _NUM})]}
                                  for k in _COMPARE_METRICS})}))}))

# ---- fasjax falsify: summary.json --------------------------------------------------------
FALSIFY_FORMAT = "fasjax-falsify-summary/1"
_METHOD_ROW = _obj({"method": {"enum": ["gradient", "monte_carlo", "cma_es", "one_plus_one"]},
                    "median": _NUM, "min": _NUM, "max": _NUM, "reached": _INT, "seeds": _INT,
                    "rollouts_to_reach": _NUM_OR_NULL, "seconds_to_reach": _NUM_OR_NULL,
                    "seconds": _NUM, "gradient_cost": _NUM_OR_NULL})
FALSIFY_SUMMARY = _document(
    "falsify_summary", "fasjax falsify summary.json",
    "Per (controller, property): whether the worst case found breaks the property "
    "(objective = value / threshold > 1, re-simulated in float64) and, per search method, "
    "the best objective over the seeds (median, min, max; \"inf\": the trajectory failed) "
    "and the rollouts and seconds it needed to reach 95 % of the best found. The cases "
    "themselves are in worst.json.",
    _obj({"format": {"const": FALSIFY_FORMAT}, "command": _STR, "budget": _INT,
          "seeds": {"type": "array", "items": {"type": "integer"}},
          "methods": {"type": "array", "items": _STR},
          "results": {"type": "array", "items": _obj({
              "controller": _STR, "property": _STR, "falsified": {"type": ["boolean", "null"]},
              "objective_f64": _NUM_OR_NULL,
              "methods": {"type": "array", "items": _METHOD_ROW}})}}))

# ---- fasjax tune: comparison.json --------------------------------------------------------
TUNE_FORMAT = "fasjax-tune-comparison/1"
_RACE_ROW = _obj({"merit_median": _NUM, "merit_min": _NUM, "merit_max": _NUM,
                  "reached": _INT, "seeds": _INT, "rollouts_to_reach": _NUM_OR_NULL,
                  "seconds_to_reach": _NUM_OR_NULL, "rollouts": _NUM, "seconds": _NUM})
_TEST_ROW = _obj({"loss": _NUM, "failed": _INT, "n": _INT}, extra=_NUM_OR_NULL)
TUNE_COMPARISON = _document(
    "tune_comparison", "fasjax tune comparison.json",
    "The tuned gains against the paper's and the derivative-free baselines': the verdict, "
    "each gain set's held-out test loss and metrics (errors m, peaks m/s² and rad/s², "
    "rates as fractions), the Section 5 scenario per control form, the race (training "
    "merit against rollouts and seconds, over seeds), the robust (min-max) result, the "
    "training's end state and the wall times (s).",
    _obj({"format": {"const": TUNE_FORMAT}, "verdict": _STR, "test": _map(_TEST_ROW),
          "section5": _map(_map(_map({"oneOf": [_NUM_OR_NULL, _BOOL]}))),
          "race": {"oneOf": [{"type": "null"}, _map(_RACE_ROW)]},
          "robust": {"oneOf": [{"type": "null"}, {"type": "object"}]},
          "train": _obj({"best_loss": _NUM, "best_iteration": {"type": "integer"},
                         "iterations": _INT, "stop_reason": {"type": ["string", "null"]},
                         "feasible": _BOOL, "gradient_cost": _NUM}),
          "seconds": _map(_NUM)}))

#: file name (without .json) -> schema
SCHEMAS: dict[str, dict[str, Any]] = {
    "reproduce_summary": REPRODUCE_SUMMARY, "sweep_summary": SWEEP_SUMMARY,
    "compare_summary": COMPARE_SUMMARY, "falsify_summary": FALSIFY_SUMMARY,
    "tune_comparison": TUNE_COMPARISON}


def schema_texts() -> dict[str, str]:
    """Each schema as the JSON text stored in ``docs/schemas/<name>.json``."""
    return {f"{name}.json": json.dumps(schema, indent=2, ensure_ascii=False) + "\n"
            for name, schema in SCHEMAS.items()}


def write_schemas(folder: str | pathlib.Path) -> list[str]:
    """Write every schema into ``folder``; returns the file names."""
    from ._io import atomic_write_text

    out = pathlib.Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    for name, text in schema_texts().items():
        atomic_write_text(out / name, text)
    return list(schema_texts())
