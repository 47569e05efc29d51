"""The sections of a sweep spec (``[setup]``, ``controllers``, ``[families.*]``,
``[grid]``) validated and brought to their normal form: plain JSON data, every default
filled in, tuned gains embedded (so that the spec's hash covers them).
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping
from typing import Any

from .. import _budget
from .._io import gains_from_document
from .._setup import SETUP_GRID_KEYS, config_from_setup, normalise_setup
from .._simulate import steps_for
from .._spec import PRECISIONS, check_keys, number, table, unknown
from .._spec import integer as _integer
from ..controllers import parse_controllers
from .budget import estimate
from .schema import (
    DIAGNOSTICS,
    FAMILIES,
    SPEC_FORMAT,
    TOP_DEFAULTS,
    SpecError,
    _signed,
    grid_value,
    normalise_param,
)


# ---------------------------------------------------------------------------------------
# controllers, families, grid
def _controllers(raw: Any, setup: dict, base_dir: pathlib.Path) -> list[dict[str, Any]]:
    return parse_controllers(raw, base_dir, check=lambda g: config_from_setup(
        setup, **gains_from_document(g)))


def _families(raw: Any, setup: dict, dt: float) -> dict[str, dict[str, Any]]:
    tbl = table("families", raw)
    check_keys("families", tbl, FAMILIES)
    out: dict[str, dict[str, Any]] = {}
    cfg = config_from_setup(setup)
    resolved = {("initial_state", "base"): setup["x0"],
                ("mismatch", "mass"): [cfg.mass] * 2,
                ("mismatch", "inertia"): [cfg.inertia] * 2,
                ("mismatch", "gravity"): [cfg.gravity] * 2,
                ("sensor_noise", "period"): cfg.control_period or dt}
    for name, params in FAMILIES.items():
        if name not in tbl:
            continue
        given = table(f"families.{name}", tbl[name])
        check_keys(f"families.{name}", given, params)
        norm: dict[str, Any] = {}
        for pname, p in params.items():
            where = f"families.{name}.{pname}"
            if pname in given:
                norm[pname] = normalise_param(where, p, given[pname])
            elif p.default is ...:
                raise SpecError(f"{where} is required ({p.unit})")
            elif p.default is None:
                norm[pname] = resolved[(name, pname)]
            else:
                norm[pname] = normalise_param(where, p, _listify(p.default))
        out[name] = norm
    if "control_period" in out:
        for v in out["control_period"]["values"]:
            try:
                steps_for(v, dt, name="families.control_period.values")
            except ValueError as exc:
                raise SpecError(str(exc)) from None
    return out


def _listify(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_listify(v) for v in value]
    return value


def _grid(raw: Any, setup: dict, families: dict) -> list[dict[str, Any]]:
    if isinstance(raw, list):  # the normal form: [{axis, values}, ...] (keeps the order)
        raw = {table("grid[]", a).get("axis"): table("grid[]", a).get("values") for a in raw}
    tbl = table("grid", raw)
    axes = []
    valid = [f"{f}.{p}" for f in families for p in FAMILIES[f]] + \
            [f"setup.{k}" for k in SETUP_GRID_KEYS]
    for key, values in tbl.items():
        where = f"grid.{key!r}" if "." in key else f"grid.{key}"
        head, _, tail = key.partition(".")
        if key not in valid:
            if head in FAMILIES and head not in families:
                raise SpecError(f"{where}: the axis varies family {head!r}, which needs its "
                                f"own [families.{head}] table")
            raise unknown("key", key, valid, where="grid")
        if not isinstance(values, list) or not values:
            raise SpecError(f"{where} must be a non-empty list of values")
        vals = [number(where, v) for v in values]
        if head == "setup":
            for v in vals:
                config_from_setup(setup, **{tail: v})
        else:
            p = FAMILIES[head][tail]
            if p.kind == "count":
                vals = [_integer(where, v) for v in values]
            for v in vals:
                normalise_param(where, p, grid_value(p, v))
        axes.append({"axis": key, "values": vals})
    return axes


# ---------------------------------------------------------------------------------------
def normalise(raw: Mapping[str, Any], base_dir: str | pathlib.Path = ".") -> dict[str, Any]:
    """Validate a parsed spec and return its normal form (JSON data, defaults filled in)."""
    base_dir = pathlib.Path(base_dir)
    raw = dict(raw)
    raw.pop("format", None)
    check_keys("spec", raw, TOP_DEFAULTS)
    for key, default in TOP_DEFAULTS.items():
        if default is ... and key not in raw:
            raise SpecError(f"spec: {key!r} is required (the number of Monte-Carlo draws"
                            f"{' per grid cell' if raw.get('grid') else ''})")
    g = {k: raw.get(k, v) for k, v in TOP_DEFAULTS.items()}
    out: dict[str, Any] = {"format": SPEC_FORMAT}
    if not isinstance(g["name"], str):
        raise SpecError(f"name must be a string, got {g['name']!r}")
    out["name"] = g["name"]
    out["samples"] = _integer("samples", g["samples"])
    out["horizon"] = number("horizon", g["horizon"])
    out["dt"] = number("dt", g["dt"])
    try:
        if not _budget.too_many_steps(out["horizon"], out["dt"]):  # else: refused below
            steps_for(out["horizon"], out["dt"], name="horizon")
    except (ValueError, TypeError) as exc:
        raise SpecError(str(exc)) from None
    if g["precision"] not in PRECISIONS:
        raise SpecError(f"precision must be one of {PRECISIONS}, got {g['precision']!r}")
    out["precision"] = g["precision"]
    out["seed"] = _integer("seed", g["seed"], low=0)
    if out["seed"] >= 2**31:
        raise SpecError(f"seed must be < 2**31, got {out['seed']}")
    out["chunk_size"] = _integer("chunk_size", g["chunk_size"])
    out["block"] = _integer("block", g["block"])
    if out["chunk_size"] % out["block"]:
        raise SpecError(f"chunk_size = {out['chunk_size']} must be a multiple of block = "
                        f"{out['block']} (trajectories rolled out together)")
    if g["diagnostics"] not in DIAGNOSTICS:
        raise SpecError(f"diagnostics must be one of {DIAGNOSTICS}, got {g['diagnostics']!r}")
    out["diagnostics"] = g["diagnostics"]
    out["diagnostics_every"] = _integer("diagnostics_every", g["diagnostics_every"])
    out["theorem1_tol"] = number("theorem1_tol", g["theorem1_tol"])
    _signed("theorem1_tol", [out["theorem1_tol"]], "nonneg", "relative")
    out["worst"] = _integer("worst", g["worst"], low=0)
    out["setup"] = normalise_setup(g["setup"])
    out["controllers"] = _controllers(g["controllers"], out["setup"], base_dir)
    out["families"] = _families(g["families"], out["setup"], out["dt"])
    # the size first, from the axes' lengths alone (validating a value can take milliseconds)
    _budget.check(estimate({**out, "grid": _grid_shape(g["grid"])}))
    out["grid"] = _grid(g["grid"], out["setup"], out["families"])
    _control_periods(out)
    _budget.check(estimate(out))
    return out


def _control_periods(out: Mapping[str, Any]) -> None:
    """The sample-and-hold periods of ``[setup]`` and of a ``setup.control_period`` axis:
    positive integer multiples of dt."""
    where = {"setup.control_period": out["setup"].get("control_period")}
    for axis in out["grid"]:
        if axis["axis"] == "setup.control_period":
            where.update({f"grid.'setup.control_period' value {v:g}": v for v in axis["values"]})
    for name, v in where.items():
        if v is not None:
            try:
                steps_for(v, out["dt"], name=name)
            except ValueError as exc:
                raise SpecError(str(exc)) from None


def _grid_shape(raw: Any) -> list[dict[str, Any]]:
    """Placeholder axes of the raw grid's lengths (none where it is malformed: the full
    check reports that)."""
    if isinstance(raw, list):
        raw = {i: a.get("values") if isinstance(a, Mapping) else None
               for i, a in enumerate(raw)}
    if not isinstance(raw, Mapping):
        return []
    return [{"axis": "", "values": [0] * len(v)} for v in raw.values() if isinstance(v, list)]
