"""The documented schema of ``summary.json`` (JSON Schema, draft 2020-12).

``docs/reproduce_schema.json`` is this dictionary written out (``python -m
fasjax.reproduce.schema``-style: :func:`schema_text`); a test checks that the two agree and
validates every summary the command writes against it. Non-finite numbers (a reduction of a
diverged run, ``t_fail`` of a run that never failed) are written as ``null``.
"""

from __future__ import annotations

import json
from typing import Any

from ._cases import CASE_METRICS

SUMMARY_FORMAT = "fasjax-reproduce-summary/2"

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_BOOL = {"type": "boolean"}
_STR = {"type": "string"}
_VEC = {"type": "array", "items": _NUM}
_MAT = {"type": "array", "items": _VEC}


def _obj(props: dict[str, Any], required: list[str] | None = None, *,
         extra: bool = False) -> dict[str, Any]:
    return {"type": "object", "properties": props,
            "required": list(props) if required is None else required,
            "additionalProperties": extra}


#: a pytree (disturbance, reference, plant) as its class name and parameters
_PYTREE = {"type": "object", "required": ["type"], "properties": {"type": _STR},
           "description": "the class name (\"type\") and every parameter as numbers"}
_PYTREE_OR_NULL = {"oneOf": [_PYTREE, {"type": "null"}]}
_POLES = {"type": "array", "items": {"oneOf": [_NUM, {"type": "array", "items": _NUM,
                                                        "minItems": 2, "maxItems": 2}]},
          "description": "eigenvalues in 1/s; a complex one as [re, im]"}
_CLAIM = _obj({"claim": _STR, "paper": _STR, "criterion": _STR, "holds": _BOOL,
               "measured": _STR, "values": {"type": "object"}})
_FINDINGS = _obj({"reproduced": _BOOL, "tolerance_pp": _NUM,
                  "sensitivity_reproduces": {"type": ["boolean", "null"]},
                  "claims": {"type": "array", "items": _CLAIM}})
_BOOL_METRICS = ("failed", "bound_violation")
_CASE = _obj(dict({"label": _STR, "controller": {"type": ["string", "null"]}},
                  **{k: (_BOOL if k in _BOOL_METRICS else _NUM_OR_NULL) for k in CASE_METRICS}))
_REDUCTION = _obj({"measured_percent": _NUM_OR_NULL, "paper_percent": _NUM,
                   "difference_pp": _NUM_OR_NULL})
_REDUCTIONS = _obj({"max_abs_ex": _REDUCTION, "max_abs_ez": _REDUCTION})
_RUN = _obj({"max_abs_ex": _NUM, "max_abs_ez": _NUM, "peak_u1": _NUM, "peak_u2": _NUM,
             "bound_violation": _NUM, "failed": _NUM, "t_fail": _NUM_OR_NULL})
_ROW = _obj({
    "gains": _STR, "p_method": {"enum": ["lyapunov", "eigvec"]}, "mu": _NUM,
    "eq19": {"enum": ["corrected", "printed"]}, "initial_state": _STR,
    "reduction_ex_percent": _NUM_OR_NULL, "reduction_ez_percent": _NUM_OR_NULL,
    "robust": _RUN, "nominal": _RUN, "diverged": _BOOL, "bounds_broken": _BOOL,
    "distance_pp": _NUM_OR_NULL, "reproduces": _BOOL})
_SENSITIVITY = _obj({
    "settings": {"type": "object"}, "rows": {"type": "array", "items": _ROW},
    "n_rows": {"type": "integer", "minimum": 0}, "n_diverged": {"type": "integer", "minimum": 0},
    "n_bounds_broken": {"type": "integer", "minimum": 0}, "reproduces_paper": _BOOL,
    "matches": {"type": "array", "items": _ROW}, "closest": {"oneOf": [_ROW, {"type": "null"}]}})

SUMMARY_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://fasjax.invalid/reproduce_schema.json",
    "title": "fasjax reproduce summary.json",
    "description": "Result of `fasjax reproduce`: the paper's Section 5 with and without the "
                   "robust compensator, every setting used, and the sensitivity table. Units: "
                   "m, s, rad, N; inputs u1 in m/s^2, u2 in rad/s^2; reductions in percent "
                   "(100 (1 - robust/nominal)); non-finite values are null; the disturbance, the "
                   "reference and the plant are objects naming their class (\"type\") with "
                   "every parameter as numbers; \"findings\" checks the paper's claims.",
    **_obj({
        "format": {"const": SUMMARY_FORMAT},
        "fasjax_version": _STR,
        "command": _STR,
        "paper": _obj({"reductions_percent": _obj({"max_abs_ex": _NUM, "max_abs_ez": _NUM}),
                       "u_max": _VEC, "rho": _VEC, "epsilon": _NUM}),
        "settings": _obj({
            "initial_state": _obj({"name": _STR, "value": _VEC, "description": _STR}),
            "t_final": _NUM, "dt": _NUM, "save_every": {"type": "integer", "minimum": 1},
            "integrator": _STR, "control": _STR, "mu": _NUM,
            "p_method": {"enum": ["lyapunov", "eigvec"]}, "lyapunov_q": _NUM, "Q": _STR,
            "gains_variant": _STR, "eq19": {"enum": ["corrected", "printed"]},
            "epsilon": _NUM, "rho": _VEC, "x_poles": _POLES, "z_poles": _POLES, "u_max": _VEC,
            "saturate": _BOOL, "precision": {"enum": ["float32", "float64"]},
            "disturbance": _PYTREE_OR_NULL, "reference": _PYTREE,
            "mass": _NUM, "inertia": _NUM, "gravity": _NUM,
            "gains_file": {"type": ["string", "null"]}, "compare": _BOOL,
            "sensitivity": _BOOL, "full": _BOOL, "justifications": {"type": "object"},
            "config": {"type": "object", "properties": {
                "reference": _PYTREE, "disturbance": _PYTREE_OR_NULL,
                "plant": _PYTREE_OR_NULL, "x_poles": _POLES, "z_poles": _POLES}}}),
        "gains": _obj({"A_x": _VEC, "A_z": _VEC, "K_x": _VEC, "K_z": _VEC, "P_x": _MAT,
                       "P_z": _MAT, "bound_V": _NUM}),
        "cases": {"type": "object", "required": ["nominal", "robust"],
                  "additionalProperties": _CASE},
        "reductions": _REDUCTIONS,
        "other_reductions": {"type": "object", "additionalProperties": _REDUCTIONS},
        "sensitivity": {"oneOf": [_SENSITIVITY, {"type": "null"}]},
        "findings": _FINDINGS,
        "compare": _obj({"requested": _BOOL, "baselines": {"type": "array", "items": _STR},
                         "note": _STR}),
        "files": {"type": "array", "items": _STR},
        "timing_s": {"type": "object", "additionalProperties": _NUM},
    }),
}


def schema_text() -> str:
    """The schema as the JSON text stored in ``docs/reproduce_schema.json``."""
    return json.dumps(SUMMARY_SCHEMA, indent=2) + "\n"
