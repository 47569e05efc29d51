"""The spec of ``fasjax falsify``: a TOML file, validated before anything runs.

Top-level keys (defaults in brackets):

* ``name`` ["falsify"]; ``horizon``, ``dt`` (s) [20.0, 0.001]; ``precision`` [float32];
* ``controllers``: registered names or tables ``{name, label, gains}`` [``["fas"]``];
* ``methods``: any of ``gradient``, ``monte_carlo``, ``cma_es``, ``one_plus_one`` [all four];
* ``seeds`` [``[0]``]; ``budget``: rollouts per method, property, controller and seed
  [2000]; ``batch``: points evaluated together (the (1+1)-ES chains, CMA-ES's population,
  Monte-Carlo's batch; the gradient's starts are ``options.gradient.starts``) [32];
* ``gradient``: ``"reverse"`` or ``"forward"`` mode [reverse]; ``gradient_cost``: what a
  gradient costs in rollouts per point, ``"auto"`` (measured once per folder, after
  compilation: a gradient's wall time per point of the gradient's starts over a forward
  rollout's per point of ``batch``) or a number [auto]; ``smooth_p``: exponent of the
  smooth maxima the gradient ascends [32];
* ``[setup]``: the base configuration (as a sweep's: ``gains``, ``x0``, any Config setting);
* ``[space]``: ``frequencies`` (K) [8], ``omega_min``, ``omega_max`` (rad/s) [0.2, 20.0],
  ``spacing`` ("log" or "linear") [log], ``bias`` [true], ``amplitude`` (the three peak
  bounds A_i, m/s^2, m/s^2, rad/s^2) [0.02 each], ``rate`` (bounds of |d_i'|, per second)
  [none], ``mass``, ``inertia`` ([low, high] boxes of the true vehicle) [nominal],
  ``x0_half_width`` (6 half-widths of the initial state's box about ``setup.x0``) [zeros];
* ``[[properties]]``: ``name`` (see :data:`fasjax.falsify.PROPERTIES`), ``threshold`` (in the
  property's unit), ``t_start`` (s) [horizon / 2], ``assumption2`` [false], ``penalty`` [10];
* ``[options.METHOD]``: the methods' settings: ``gradient.starts`` (the points ascended
  together) [8], ``gradient.optimizer`` ("vertex", "normalized_sgd"
  or "adam") [vertex], ``gradient.learning_rate`` (of the last two) [0.2],
  ``gradient.screen`` (the share of the budget spent on Monte-Carlo points whose best start
  the ascent) [0],
  ``cma_es.sigma`` [0.3], ``cma_es.popsize`` [``batch``], ``one_plus_one.sigma`` [0.3],
  ``monte_carlo.sample`` ("surface" or "uniform") [surface].
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping
from typing import Any

from .. import _budget, _spec
from .._io import gains_from_document
from .._setup import config_from_setup, normalise_setup
from .._simulate import steps_for
from ..controllers import parse_controllers
from ..errors import FasjaxError, SpecError
from ._objective import GRADIENT_MODES
from ._properties import ASSUMPTION2_CHANNEL, PROPERTIES
from ._search import METHODS, OPTIMIZERS

SPEC_FORMAT = "fasjax-falsify/1"
TOP_KEYS: tuple[str, ...] = ("name", "horizon", "dt", "precision", "controllers", "methods",
                             "seeds", "budget", "batch", "gradient", "gradient_cost",
                             "smooth_p", "setup", "space", "properties", "options")
SPACE_KEYS: tuple[str, ...] = ("frequencies", "omega_min", "omega_max", "spacing", "bias",
                               "amplitude", "rate", "mass", "inertia", "x0_half_width")
PROPERTY_KEYS: tuple[str, ...] = ("name", "threshold", "t_start", "assumption2", "penalty")
#: each method's settings and their defaults
METHOD_OPTIONS: dict[str, dict[str, Any]] = {
    "gradient": {"starts": 8, "optimizer": "vertex", "learning_rate": 0.2,
                 "sample": "surface", "screen": 0.0},
    "monte_carlo": {"sample": "surface"},
    "cma_es": {"sigma": 0.3, "penalty": 1.0, "popsize": None},
    "one_plus_one": {"sigma": 0.3, "sample": "surface"},
}
SAMPLES: tuple[str, ...] = ("surface", "uniform")


def _space(raw: Any) -> dict[str, Any]:
    tbl = _spec.table("space", raw)
    _spec.check_keys("space", tbl, SPACE_KEYS)
    out: dict[str, Any] = {
        "frequencies": _spec.integer("space.frequencies", tbl.get("frequencies", 8), 1, 256),
        "omega_min": _spec.positive("space.omega_min", tbl.get("omega_min", 0.2), "rad/s"),
        "omega_max": _spec.positive("space.omega_max", tbl.get("omega_max", 20.0), "rad/s"),
        "spacing": _spec.choice("space.spacing", tbl.get("spacing", "log"), ("log", "linear")),
        "bias": _spec.boolean("space.bias", tbl.get("bias", True)),
        "amplitude": _spec.vector("space.amplitude", tbl.get("amplitude", 0.02), 3),
        "rate": None if tbl.get("rate") is None else _spec.vector("space.rate", tbl["rate"], 3),
        "mass": None if tbl.get("mass") is None else _spec.pair("space.mass", tbl["mass"]),
        "inertia": None if tbl.get("inertia") is None else _spec.pair("space.inertia",
                                                                      tbl["inertia"]),
        "x0_half_width": _spec.vector("space.x0_half_width", tbl.get("x0_half_width", 0.0), 6),
    }
    _spec.require(out["omega_min"] <= out["omega_max"],
                  f"space.omega_min = {out['omega_min']:g} must be <= space.omega_max = "
                  f"{out['omega_max']:g} rad/s")
    _spec.require(all(a >= 0 for a in out["amplitude"]),
                  f"space.amplitude must be >= 0 (m/s^2, m/s^2, rad/s^2), got {out['amplitude']}")
    if out["rate"] is not None:
        _spec.require(all(r > 0 for r in out["rate"]),
                      f"space.rate must be > 0 (per second), got {out['rate']}")
    for key in ("mass", "inertia"):
        if out[key] is not None:
            _spec.require(out[key][0] > 0, f"space.{key} must be > 0, got {out[key]}")
    _spec.require(all(h >= 0 for h in out["x0_half_width"]),
                  f"space.x0_half_width must be >= 0, got {out['x0_half_width']}")
    return out


def _properties(raw: Any, horizon: float, dt: float) -> list[dict[str, Any]]:
    if not isinstance(raw, list) or not raw:
        raise SpecError("properties must be a non-empty list of tables [[properties]] with a "
                        "name and a threshold")
    out = []
    for i, item in enumerate(raw):
        where = f"properties[{i}]"
        tbl = _spec.table(where, item)
        _spec.check_keys(where, tbl, PROPERTY_KEYS)
        if "name" not in tbl:
            raise SpecError(f"{where} needs a 'name' (one of {', '.join(PROPERTIES)})")
        name = tbl["name"]
        if name not in PROPERTIES:
            raise _spec.unknown("property", str(name), PROPERTIES, where=where)
        if "threshold" not in tbl:
            raise SpecError(f"{where} needs a 'threshold' ({PROPERTIES[name][1]})")
        p = {"name": name,
             "threshold": _spec.positive(f"{where}.threshold", tbl["threshold"]),
             "t_start": _spec.bounded(f"{where}.t_start", tbl.get("t_start", horizon / 2),
                                      low=0.0, high=horizon, high_open=True, unit="s"),
             "assumption2": _spec.boolean(f"{where}.assumption2",
                                          tbl.get("assumption2", False)),
             "penalty": _spec.positive(f"{where}.penalty", tbl.get("penalty", 10.0))}
        if p["assumption2"] and name not in ASSUMPTION2_CHANNEL:
            raise SpecError(f"{where}.assumption2 applies to the Theorem 1 properties "
                            f"({', '.join(ASSUMPTION2_CHANNEL)}), not to {name!r}")
        if p["t_start"] > 0 and not _budget.too_many_steps(p["t_start"], dt):
            try:
                steps_for(p["t_start"], dt, name=f"{where}.t_start")
            except FasjaxError as exc:
                raise SpecError(str(exc)) from None
        out.append(p)
    labels = [p["name"] + ("_assumption2" if p["assumption2"] else "") for p in out]
    for lab in labels:
        _spec.require(labels.count(lab) == 1, f"properties: {lab!r} is listed twice")
    return out


def _options(raw: Any, methods: list[str]) -> dict[str, dict[str, Any]]:
    tbl = _spec.table("options", raw)
    _spec.check_keys("options", tbl, METHOD_OPTIONS)
    out = {}
    for m in methods:
        given = _spec.table(f"options.{m}", tbl.get(m, {}))
        _spec.check_keys(f"options.{m}", given, METHOD_OPTIONS[m])
        opts = dict(METHOD_OPTIONS[m])
        for key, value in given.items():
            where = f"options.{m}.{key}"
            if key == "sample":
                opts[key] = _spec.choice(where, value, SAMPLES)
            elif key == "optimizer":
                opts[key] = _spec.choice(where, value, OPTIMIZERS)
            elif key in ("starts", "popsize"):
                opts[key] = _spec.integer(where, value)
            elif key == "screen":
                opts[key] = _spec.number(where, value)
                if not 0.0 <= opts[key] <= 0.9:
                    raise SpecError(f"{where} must lie in [0, 0.9] (a share of the budget), "
                                    f"got {value!r}")
            else:
                opts[key] = _spec.positive(where, value)
        out[m] = opts
    return out


def spec_from_dict(doc: Mapping[str, Any], base_dir: str | os.PathLike = ".") -> dict[str, Any]:
    """The normal form of a falsify spec (plain JSON data, every default filled in)."""
    doc = dict(_spec.table("falsify spec", doc))
    doc.pop("format", None)
    _spec.check_keys("spec", doc, TOP_KEYS)
    out: dict[str, Any] = {"format": SPEC_FORMAT,
                           "name": _spec.string("name", doc.get("name", "falsify"))}
    out["horizon"] = _spec.positive("horizon", doc.get("horizon", 20.0), "s")
    out["dt"] = _spec.positive("dt", doc.get("dt", 1e-3), "s")
    try:
        if not _budget.too_many_steps(out["horizon"], out["dt"]):  # else: refused below
            steps_for(out["horizon"], out["dt"], name="horizon")
    except FasjaxError as exc:
        raise SpecError(str(exc)) from None
    out["precision"] = _spec.precision("precision", doc.get("precision", "float32"))
    methods = doc.get("methods", list(METHODS))
    if not isinstance(methods, list) or not methods:
        raise SpecError(f"methods must be a non-empty list of {', '.join(METHODS)}")
    for m in methods:
        if m not in METHODS:
            raise _spec.unknown("method", str(m), METHODS, where="methods")
    _spec.require(len(set(methods)) == len(methods), "methods lists a method twice")
    out["methods"] = list(methods)
    seeds = doc.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds:
        raise SpecError(f"seeds must be a non-empty list of integers, got {seeds!r}")
    out["seeds"] = [_spec.integer("seeds", s, 0, 2**31 - 1) for s in seeds]
    _spec.require(len(set(out["seeds"])) == len(out["seeds"]), "seeds lists a seed twice")
    out["budget"] = _spec.integer("budget", doc.get("budget", 2000), 1, 10**9)
    out["batch"] = _spec.integer("batch", doc.get("batch", 32), 1, 100_000)
    out["gradient"] = _spec.choice("gradient", doc.get("gradient", "reverse"), GRADIENT_MODES)
    cost = doc.get("gradient_cost", "auto")
    out["gradient_cost"] = "auto" if cost == "auto" else _spec.positive("gradient_cost", cost)
    out["smooth_p"] = _spec.bounded("smooth_p", doc.get("smooth_p", 32.0), low=1.0,
                                    high=1000.0)
    out["setup"] = normalise_setup(doc.get("setup", {}), disturbance=False, x0_default=None)
    if out["setup"].get("control_period") is not None:
        try:
            steps_for(out["setup"]["control_period"], out["dt"], name="setup.control_period")
        except FasjaxError as exc:
            raise SpecError(str(exc)) from None
    out["space"] = _space(doc.get("space", {}))
    out["properties"] = _properties(doc.get("properties"), out["horizon"], out["dt"])
    out["options"] = _options(doc.get("options", {}), out["methods"])
    setup = out["setup"]
    out["controllers"] = parse_controllers(doc.get("controllers", ["fas"]), pathlib.Path(base_dir),
                                           check=lambda g: config_from_setup(
                                               setup, **gains_from_document(g)))
    _budget.check(estimate(out))
    return out


def space_size(space: Mapping[str, Any]) -> int:
    """Coordinates of a point of the search space: 3 channels x (sin, cos per frequency, and
    a bias), the true mass and inertia where they vary, the initial state's 6 entries."""
    per_channel = 2 * space["frequencies"] + (1 if space["bias"] else 0)
    return 3 * per_channel + (space["mass"] is not None) + (space["inertia"] is not None) + 6


#: floats a call keeps per point beside the point itself (the smooth and exact objectives,
#: admissibility, timing)
CALL_FLOATS = 4


def estimate(spec: Mapping[str, Any]) -> _budget.Estimate:
    """What a falsify spec (its normal form) costs: every search's budget of rollouts, the
    gradient's calibration and each worst case re-simulated; in memory, each search's calls
    (kept, and rewritten to its cache after every call) and the rollouts in flight; the
    rewriting of the caches, whose size grows with every call, in time."""
    n = _budget.steps(spec["horizon"], spec["dt"])
    pairs = len(spec["controllers"]) * len(spec["properties"])
    searches = pairs * len(spec["methods"]) * len(spec["seeds"])
    budget, batch = _budget.as_float(spec["budget"]), spec["batch"]
    grad = "gradient" in spec["methods"]
    cost = spec["gradient_cost"] if spec["gradient_cost"] != "auto" else _budget.GRADIENT_COST
    dim = space_size(spec["space"])
    floats = dim + CALL_FLOATS + (dim if grad else 0)
    work = [(searches * budget, n, 1.0), (pairs, n, 1.0)]
    if grad and spec["gradient_cost"] == "auto":
        work.append((pairs * batch * (1.0 + _budget.GRADIENT_COST), n, 1.0))
    calls = budget / (batch * max(1.0, cost if grad else 1.0))
    written = searches * 0.5 * calls * calls * batch * floats * 8.0
    flight = batch * _budget.TRAJECTORY_BYTES * (2 if grad else 1)
    if grad and spec["gradient"] == "reverse":  # the stored RK4 stages of the horizon
        flight += batch * n * 4 * 6 * 8.0
    memory = _budget.RUNTIME_BYTES + 3 * budget * floats * 8.0 + flight
    c = _budget.count_text
    return _budget.estimate(
        "falsify", work, peak_bytes=memory, files=searches + 8,
        detail=f"{searches} search(es) x {c(budget)} rollouts x {c(n)} steps",
        extra_seconds=written / _budget.WRITE_BYTES_PER_SECOND,
        counts=[("steps per trajectory", n), ("budget", budget)])


def parse_spec(text: str, base_dir: str | os.PathLike = ".", source: str = "spec",
               overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Parse and validate the TOML text of a falsify spec; ``overrides`` replace top-level
    keys (None values are ignored)."""
    raw = _spec.parse_toml(text, source)
    raw.update({k: v for k, v in (overrides or {}).items() if v is not None})
    with _spec.in_file(source):
        return spec_from_dict(raw, base_dir)


def load_spec(path: str | os.PathLike, *,
              overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Read a falsify spec file; gains files are found relative to it."""
    p = pathlib.Path(path)
    return parse_spec(_spec.read_text(p, "falsify spec"), p.parent, str(p), overrides)
