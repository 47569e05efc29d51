"""The sections of a sweep spec (``[setup]``, ``controllers``, ``[families.*]``,
``[grid]``) validated and brought to their normal form: plain JSON data, every default
filled in, tuned gains embedded (so that the spec's hash covers them).
"""

from __future__ import annotations

import difflib
import pathlib
from collections.abc import Mapping
from typing import Any

from .._config import Config, paper_setup
from .._disturbance import paper_disturbance
from .._io import _poles_from_json, _poles_to_json, load_gains
from .._simulate import steps_for
from ..controllers import controller_names
from .schema import (
    CONFIG_KEYS,
    CONTROLLER_KEYS,
    DIAGNOSTICS,
    DISTURBANCE_BASES,
    FAMILIES,
    ON_REFERENCE_X0,
    PRECISIONS,
    SETUP_GRID_KEYS,
    SETUP_KEYS,
    SPEC_FORMAT,
    TOP_DEFAULTS,
    SpecError,
    _check_keys,
    _integer,
    _number,
    _signed,
    _table,
    _unknown,
    _vector,
    grid_value,
    normalise_param,
)


# ---------------------------------------------------------------------------------------
# [setup]
def _setup(raw: Any) -> dict[str, Any]:
    table = _table("setup", raw)
    _check_keys("setup", table, SETUP_KEYS)
    out: dict[str, Any] = {"gains": table.get("gains", "printed"),
                           "disturbance": table.get("disturbance", "none")}
    if out["gains"] not in ("printed", "stated"):
        raise SpecError(f"setup.gains must be 'printed' or 'stated', got {out['gains']!r}")
    if out["disturbance"] not in DISTURBANCE_BASES:
        raise SpecError(f"setup.disturbance must be one of {DISTURBANCE_BASES} (the base "
                        f"disturbance added to the sampled families), got "
                        f"{out['disturbance']!r}")
    out["x0"] = _vector("setup.x0", table.get("x0", list(ON_REFERENCE_X0)), 6)
    for key in CONFIG_KEYS:
        if key not in table:
            continue
        v = table[key]
        if key in ("x_poles", "z_poles"):
            try:
                v = _poles_to_json(_poles_from_json(f"setup.{key}", v))
            except (ValueError, TypeError) as exc:
                raise SpecError(f"setup.{key}: {exc} (complex poles as [re, im])") from None
        elif key in ("rho", "u_max"):
            v = _vector(f"setup.{key}", v, 2)
        elif key in ("saturate",):
            if not isinstance(v, bool):
                raise SpecError(f"setup.{key} must be true or false, got {v!r}")
        elif key in ("gain_method", "p_method", "eq19"):
            if not isinstance(v, str):
                raise SpecError(f"setup.{key} must be a string, got {v!r}")
        else:
            v = _number(f"setup.{key}", v)
        out[key] = v
    limit = config_from_setup(out).theta_limit  # validates every setting (Condition 1 too)
    if abs(out["x0"][2]) >= limit:
        raise SpecError(f"setup.x0: |theta0| = {abs(out['x0'][2]):g} rad must be < "
                        f"theta_limit = {limit:g} rad")
    return out


def config_from_setup(setup: Mapping[str, Any], **overrides: Any) -> Config:
    """The :class:`fasjax.Config` of a normalised ``[setup]`` (plus grid overrides)."""
    kwargs: dict[str, Any] = {k: v for k, v in setup.items() if k in CONFIG_KEYS}
    kwargs.update(overrides)
    for key in ("x_poles", "z_poles"):
        if key in kwargs:
            kwargs[key] = _poles_from_json(key, kwargs[key])
    for key in ("rho", "u_max"):
        if key in kwargs:
            kwargs[key] = tuple(kwargs[key])
    base = paper_disturbance() if setup["disturbance"] == "paper" else None
    try:
        return paper_setup(setup["gains"], disturbance=base, **kwargs)
    except (ValueError, TypeError) as exc:
        raise SpecError(f"setup: {exc}") from None


# ---------------------------------------------------------------------------------------
# controllers, families, grid
def _gains(where: str, value: Any, base_dir: pathlib.Path) -> dict[str, Any]:
    if isinstance(value, str):
        path = pathlib.Path(value)
        path = path if path.is_absolute() else base_dir / path
        try:
            g = load_gains(path)
        except (FileNotFoundError, ValueError, KeyError) as exc:
            raise SpecError(f"{where}: {exc}") from None
    elif isinstance(value, Mapping):
        _check_keys(where, value, ("x_poles", "z_poles", "epsilon", "mu"))
        try:
            g = {"x_poles": _poles_from_json("x_poles", value["x_poles"]),
                 "z_poles": _poles_from_json("z_poles", value["z_poles"]),
                 "epsilon": _number(f"{where}.epsilon", value["epsilon"]),
                 "mu": _number(f"{where}.mu", value["mu"])}
        except KeyError as exc:
            raise SpecError(f"{where} needs {exc.args[0]!r}") from None
    else:
        raise SpecError(f"{where} must be a gains file path or a table, got {value!r}")
    return {"x_poles": _poles_to_json(g["x_poles"]), "z_poles": _poles_to_json(g["z_poles"]),
            "epsilon": float(g["epsilon"]), "mu": float(g["mu"])}


def _controllers(raw: Any, setup: dict, base_dir: pathlib.Path) -> list[dict[str, Any]]:
    if not isinstance(raw, list) or not raw:
        raise SpecError("controllers must be a non-empty list of controller names or tables "
                        "{name, label, gains}")
    known = controller_names()
    out: list[dict[str, Any]] = []
    for i, item in enumerate(raw):
        where = f"controllers[{i}]"
        item = {"name": item} if isinstance(item, str) else _table(where, item)
        _check_keys(where, item, CONTROLLER_KEYS)
        name = item.get("name")
        if not isinstance(name, str):
            raise SpecError(f"{where} needs a controller 'name' (one of {', '.join(known)})")
        if name not in known:
            near = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise SpecError(f"{where}: unknown controller {name!r}{hint} (registered: "
                            f"{', '.join(known)})")
        gains = None if item.get("gains") is None else _gains(f"{where}.gains", item["gains"],
                                                              base_dir)
        label = item.get("label", name if gains is None else f"{name}_tuned")
        if not isinstance(label, str) or not label.replace("_", "").replace("-", "").isalnum():
            raise SpecError(f"{where}.label must be letters, digits, '_' or '-', got {label!r}")
        if gains is not None:
            config_from_setup(setup, **gains)
        out.append({"label": label, "name": name, "gains": gains})
    labels = [c["label"] for c in out]
    for lab in labels:
        if labels.count(lab) > 1:
            raise SpecError(f"controllers: label {lab!r} is used twice; give each a 'label'")
    return out


def _families(raw: Any, setup: dict, dt: float) -> dict[str, dict[str, Any]]:
    table = _table("families", raw)
    _check_keys("families", table, FAMILIES)
    out: dict[str, dict[str, Any]] = {}
    cfg = config_from_setup(setup)
    resolved = {("initial_state", "base"): setup["x0"],
                ("mismatch", "mass"): [cfg.mass] * 2,
                ("mismatch", "inertia"): [cfg.inertia] * 2,
                ("mismatch", "gravity"): [cfg.gravity] * 2,
                ("sensor_noise", "period"): cfg.control_period or dt}
    for name, params in FAMILIES.items():
        if name not in table:
            continue
        given = _table(f"families.{name}", table[name])
        _check_keys(f"families.{name}", given, params)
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
        raw = {_table("grid[]", a).get("axis"): _table("grid[]", a).get("values") for a in raw}
    table = _table("grid", raw)
    axes = []
    valid = [f"{f}.{p}" for f in families for p in FAMILIES[f]] + \
            [f"setup.{k}" for k in SETUP_GRID_KEYS]
    for key, values in table.items():
        where = f"grid.{key!r}" if "." in key else f"grid.{key}"
        head, _, tail = key.partition(".")
        if key not in valid:
            if head in FAMILIES and head not in families:
                raise SpecError(f"{where}: the axis varies family {head!r}, which needs its "
                                f"own [families.{head}] table")
            raise _unknown("grid", key, valid)
        if not isinstance(values, list) or not values:
            raise SpecError(f"{where} must be a non-empty list of values")
        vals = [_number(where, v) for v in values]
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
    _check_keys("spec", raw, TOP_DEFAULTS)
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
    out["horizon"] = _number("horizon", g["horizon"])
    out["dt"] = _number("dt", g["dt"])
    try:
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
    out["theorem1_tol"] = _number("theorem1_tol", g["theorem1_tol"])
    _signed("theorem1_tol", [out["theorem1_tol"]], "nonneg", "relative")
    out["worst"] = _integer("worst", g["worst"], low=0)
    out["setup"] = _setup(g["setup"])
    out["controllers"] = _controllers(g["controllers"], out["setup"], base_dir)
    out["families"] = _families(g["families"], out["setup"], out["dt"])
    out["grid"] = _grid(g["grid"], out["setup"], out["families"])
    return out
