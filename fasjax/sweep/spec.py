"""The sweep specification: a TOML file read with :mod:`tomllib`, validated and normalised.

Every mistake is reported before anything runs, as a :class:`SpecError` (a ``ValueError``)
that names the key (``families.sinusoid.frequency``), says what is allowed and, for an
unknown key, suggests the nearest valid one. The normalised spec is plain JSON data with
every default filled in and tuned gains embedded; its SHA-256 identifies a sweep's results.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import inspect
import itertools
import json
import math
import pathlib
from collections.abc import Mapping
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as a package
    try:
        import tomli as tomllib  # type: ignore[no-redef]
    except ModuleNotFoundError:
        tomllib = None  # type: ignore[assignment]

from .. import families as fam
from .._config import Config, paper_setup
from .._disturbance import paper_disturbance
from .._io import _poles_from_json, _poles_to_json, load_gains
from .._simulate import steps_for
from ..controllers import controller_names

SPEC_FORMAT = "fasjax-sweep/1"
PRECISIONS = ("float32", "float64")
DIAGNOSTICS = ("basic", "lyapunov", "full")

#: top-level keys and their defaults (``...``: required)
TOP_DEFAULTS: dict[str, Any] = {
    "name": "sweep", "samples": ..., "horizon": 20.0, "dt": 1e-3, "precision": "float32",
    "seed": 0, "chunk_size": 2048, "block": 256, "diagnostics": "lyapunov",
    "controllers": ["fas", "fas_nominal"], "theorem1_tol": 1e-3, "worst": 3,
    "setup": {}, "families": {}, "grid": {},
}
#: ``[setup]`` keys that are :class:`fasjax.Config` settings
CONFIG_KEYS: tuple[str, ...] = (
    "mass", "inertia", "gravity", "x_poles", "z_poles", "gain_method", "mu", "p_method",
    "lyapunov_q", "epsilon", "rho", "eq19", "u_max", "saturate", "control_period",
    "theta_limit", "r1_min", "divergence_limit")
SETUP_KEYS: tuple[str, ...] = ("gains", "disturbance", "x0") + CONFIG_KEYS
#: ``[setup]`` settings that a grid axis ``setup.NAME`` may vary
SETUP_GRID_KEYS: tuple[str, ...] = ("mass", "inertia", "gravity", "mu", "epsilon", "lyapunov_q",
                                    "control_period", "theta_limit", "r1_min")
#: the paper's reference x* = sin t, z* = cos t at t = 0, with the matching velocities
ON_REFERENCE_X0: tuple[float, ...] = (0.0, 1.0, 0.0, 1.0, 0.0, 0.0)
DISTURBANCE_BASES = ("none", "paper")
CONTROLLER_KEYS = ("name", "label", "gains")


class SpecError(ValueError):
    """A mistake in a sweep spec (named key, allowed range)."""


@dataclasses.dataclass(frozen=True)
class Param:
    """One family parameter: its kind (how it is written), constraint, unit and default
    (``...``: required; ``None``: resolved from ``[setup]``)."""

    kind: str  # range3 | range1 | vec3 | vec6 | number | count | choices
    unit: str
    sign: str = "any"  # any | nonneg | positive
    default: Any = None


def _sampler_default(sampler: Any, name: str) -> Any:
    """Defaults live in one place: the sampler's signature."""
    return inspect.signature(sampler).parameters[name].default


FAMILIES: dict[str, dict[str, Param]] = {
    "sinusoid": {
        "amplitude": Param("range3", "m/s^2 (d3: rad/s^2)", "nonneg",
                           _sampler_default(fam.sample_sinusoids, "amplitude")),
        "frequency": Param("range3", "rad/s", "positive",
                           _sampler_default(fam.sample_sinusoids, "frequency")),
        "phase": Param("range3", "rad", "any", _sampler_default(fam.sample_sinusoids, "phase")),
        "bias": Param("range3", "m/s^2 (d3: rad/s^2)", "any",
                      _sampler_default(fam.sample_sinusoids, "bias"))},
    "step": {
        "onset": Param("range3", "s", "nonneg", _sampler_default(fam.sample_steps, "onset")),
        "size": Param("range3", "m/s^2 (d3: rad/s^2)", "any",
                      _sampler_default(fam.sample_steps, "size"))},
    "gust": {
        "onset": Param("range3", "s", "nonneg", _sampler_default(fam.sample_gusts, "onset")),
        "duration": Param("range3", "s", "positive",
                          _sampler_default(fam.sample_gusts, "duration")),
        "size": Param("range3", "m/s^2 (d3: rad/s^2)", "any",
                      _sampler_default(fam.sample_gusts, "size"))},
    "band_limited": {
        "rms": Param("vec3", "m/s^2 (d3: rad/s^2)", "nonneg",
                     _sampler_default(fam.sample_band_limited, "rms")),
        "cutoff": Param("number", "rad/s", "positive",
                        _sampler_default(fam.sample_band_limited, "cutoff")),
        "components": Param("count", "sinusoids per channel", "positive",
                            _sampler_default(fam.sample_band_limited, "components"))},
    "bias": {"size": Param("range3", "m/s^2 (d3: rad/s^2)", "any",
                           _sampler_default(fam.sample_biases, "size"))},
    "initial_state": {"base": Param("vec6", "m, m, rad, m/s, m/s, rad/s", "any", None),
                      "scale": Param("vec6", "m, m, rad, m/s, m/s, rad/s", "nonneg", ...)},
    "mismatch": {"mass": Param("range1", "kg", "positive", None),
                 "inertia": Param("range1", "kg m^2", "positive", None),
                 "gravity": Param("range1", "m/s^2", "positive", None)},
    "sensor_noise": {"sigma": Param("vec6", "m, m, rad, m/s, m/s, rad/s", "nonneg", ...),
                     "period": Param("number", "s", "positive", None)},
    "control_period": {"values": Param("choices", "s", "positive", ...)},
}
#: fixed stream numbers: each family's draws come from fold_in(chunk key, id)
FAMILY_IDS: dict[str, int] = {name: i + 1 for i, name in enumerate(FAMILIES)}
DISTURBANCE_FAMILIES = ("sinusoid", "step", "gust", "band_limited", "bias")


def _unknown(where: str, key: str, allowed: Any) -> SpecError:
    allowed = list(allowed)
    near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return SpecError(f"{where}: unknown key {key!r}{hint} (valid: {', '.join(allowed)})")


def _check_keys(where: str, table: Mapping, allowed: Any) -> None:
    for key in table:
        if key not in allowed:
            raise _unknown(where, key, allowed)


def _table(where: str, value: Any) -> dict:
    if not isinstance(value, Mapping):
        raise SpecError(f"{where} must be a table, got {value!r}")
    return dict(value)


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecError(f"{where} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SpecError(f"{where} must be finite, got {value!r}")
    return v


def _integer(where: str, value: Any, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise SpecError(f"{where} must be an integer >= {low}, got {value!r}")
    return int(value)


def _signed(where: str, values: list[float], sign: str, unit: str) -> None:
    if sign == "nonneg" and any(v < 0 for v in values):
        raise SpecError(f"{where} must be >= 0 ({unit}), got a negative value {min(values):g}")
    if sign == "positive" and any(v <= 0 for v in values):
        raise SpecError(f"{where} must be > 0 ({unit}), got {min(values):g}")


def _pair(where: str, value: Any) -> list[float]:
    if not isinstance(value, list) or len(value) != 2:
        raise SpecError(f"{where} must be a [low, high] pair, got {value!r}")
    lo, hi = (_number(where, v) for v in value)
    if hi < lo:
        raise SpecError(f"{where}: a range needs low <= high, got [{lo:g}, {hi:g}]")
    return [lo, hi]


def _vector(where: str, value: Any, n: int) -> list[float]:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return [_number(where, value)] * n
    if not isinstance(value, list) or len(value) != n:
        raise SpecError(f"{where} must be a number or a list of {n} numbers, got {value!r}")
    return [_number(where, v) for v in value]


def normalise_param(where: str, p: Param, value: Any) -> Any:
    """A family parameter in normal form (lists of floats), validated."""
    if p.kind == "range3":
        if isinstance(value, list) and len(value) == 3 and all(isinstance(v, list)
                                                               for v in value):
            out = [_pair(f"{where}[{i}]", v) for i, v in enumerate(value)]
        else:
            out = [_pair(where, value)] * 3
        _signed(where, [v for pr in out for v in pr], p.sign, p.unit)
        return out
    if p.kind == "range1":
        out = _pair(where, value)
    elif p.kind in ("vec3", "vec6"):
        out = _vector(where, value, 3 if p.kind == "vec3" else 6)
    elif p.kind == "number":
        out = _number(where, value)
    elif p.kind == "count":
        return _integer(where, value)
    else:  # choices
        if not isinstance(value, list) or not value:
            raise SpecError(f"{where} must be a non-empty list of values ({p.unit})")
        out = [_number(where, v) for v in value]
    _signed(where, out if isinstance(out, list) else [out], p.sign, p.unit)
    return out


def grid_value(p: Param, v: float) -> Any:
    """What one grid value means for a parameter: a point range, a constant, one choice."""
    return {"range3": [[v, v]] * 3, "range1": [v, v], "vec3": [v] * 3, "vec6": [v] * 6,
            "number": v, "count": v, "choices": [v]}[p.kind]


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
            config_from_setup(setup, **{k: _poles_from_json(k, v) if "poles" in k else v
                                        for k, v in gains.items()})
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
            steps_for(v, dt, name="families.control_period.values")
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
    out["theorem1_tol"] = _number("theorem1_tol", g["theorem1_tol"])
    _signed("theorem1_tol", [out["theorem1_tol"]], "nonneg", "relative")
    out["worst"] = _integer("worst", g["worst"], low=0)
    out["setup"] = _setup(g["setup"])
    out["controllers"] = _controllers(g["controllers"], out["setup"], base_dir)
    out["families"] = _families(g["families"], out["setup"], out["dt"])
    out["grid"] = _grid(g["grid"], out["setup"], out["families"])
    return out


def parse_spec(text: str, base_dir: str | pathlib.Path = ".", source: str = "spec") -> SweepSpec:
    """Parse and validate the TOML text of a sweep spec (relative paths from ``base_dir``)."""
    if tomllib is None:
        raise SpecError("reading a sweep spec needs Python >= 3.11 (tomllib) or the 'tomli' "
                        "package")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source} is not valid TOML: {exc}") from None
    try:
        return SweepSpec(normalise(raw, base_dir), text=text)
    except SpecError as exc:
        raise SpecError(f"{source}: {exc}") from None


def load_spec(path: str | pathlib.Path) -> SweepSpec:
    """Read a sweep spec file (``.toml``); gains files are found relative to it."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"sweep spec {str(p)!r} does not exist") from None
    except UnicodeDecodeError:
        raise SpecError(f"{p}: not a UTF-8 text file") from None
    return parse_spec(text, p.parent, source=str(p))


def spec_hash(data: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a normalised spec."""
    canon = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canon.encode("utf-8")).hexdigest()


@dataclasses.dataclass(frozen=True)
class ChunkInfo:
    """Chunk ``index`` holds trajectories ``start .. start + count - 1`` of grid cell
    ``cell`` (its ``part``-th piece of ``chunk_size``)."""

    index: int
    cell: int
    part: int
    start: int
    count: int


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated, normalised sweep spec (``data``) and the TOML it came from (``text``)."""

    data: dict[str, Any]
    text: str | None = None

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["data"][name]
        except KeyError:
            raise AttributeError(name) from None

    @classmethod
    def from_data(cls, data: Mapping[str, Any], text: str | None = None) -> SweepSpec:
        """Re-validate a normalised spec (e.g. the ``spec.json`` of a results folder)."""
        return cls(normalise(data), text=text)

    @property
    def hash(self) -> str:
        return spec_hash(self.data)

    @property
    def n_steps(self) -> int:
        return steps_for(self.horizon, self.dt, name="horizon")

    @property
    def cells(self) -> list[dict[str, float]]:
        """Grid cells (one empty cell without a grid), last axis varying fastest."""
        axes = [a["axis"] for a in self.grid]
        return [dict(zip(axes, vals, strict=True))
                for vals in itertools.product(*(a["values"] for a in self.grid))]

    @property
    def parts_per_cell(self) -> int:
        return -(-self.samples // self.chunk_size)

    @property
    def n_chunks(self) -> int:
        return len(self.cells) * self.parts_per_cell

    @property
    def n_trajectories(self) -> int:
        """Scenarios in the sweep (each simulated once per controller)."""
        return len(self.cells) * self.samples

    def chunk(self, index: int) -> ChunkInfo:
        """Where chunk ``index`` lies: fixed by the spec, never by the devices or processes."""
        if not 0 <= index < self.n_chunks:
            raise IndexError(f"chunk {index} outside 0..{self.n_chunks - 1}")
        cell, part = divmod(index, self.parts_per_cell)
        start = part * self.chunk_size
        return ChunkInfo(index, cell, part, start, min(self.chunk_size, self.samples - start))

    def config(self, cell: int = 0) -> Config:
        """The base configuration of grid cell ``cell`` (``setup.*`` axes applied)."""
        overrides = {k.partition(".")[2]: v for k, v in self.cells[cell].items()
                     if k.startswith("setup.")}
        return config_from_setup(self.setup, **overrides)

    def family_params(self, cell: int = 0) -> dict[str, dict[str, Any]]:
        """The families' parameters in grid cell ``cell`` (family axes applied)."""
        out = {f: dict(p) for f, p in self.families.items()}
        for key, v in self.cells[cell].items():
            head, _, tail = key.partition(".")
            if head != "setup":
                out[head][tail] = grid_value(FAMILIES[head][tail], v)
        return out
