"""The settings of ``fasjax compare``: a TOML spec (or a mapping), validated in one place.

Keys (defaults in brackets; times in s):

* ``controllers``: registered names or tables ``{name, label, gains}`` with tuned gains
  [``["fas", "fas_nominal", "cascaded_pid", "eso_fas"]``];
* ``gains``: the paper's gain set the FAS design and the matched baselines use,
  ``"printed"`` or ``"stated"`` [printed];
* ``t_final``, ``dt``: the paper scenario's horizon and the RK4 step [20.0, 0.001];
* ``precision``: ``"float32"`` or ``"float64"`` [float32];
* ``[batch]``: the Monte-Carlo batch: ``n`` trajectories [64], ``t_final`` [10.0], ``seed``
  [0], ``state_scale`` (6 standard deviations of the initial state about the reference's
  start, m, m, rad, m/s, m/s, rad/s) [0.2, 0.2, 0.05, 0.2, 0.2, 0.1] and ``mismatch`` (the
  true mass and inertia drawn within this fraction of nominal) [0.1].
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Mapping
from typing import Any

from .. import _budget, _spec
from .._config import paper_setup
from .._io import gains_from_document
from .._simulate import steps_for
from ..controllers import parse_controllers
from ..errors import FasjaxError, SpecError

SPEC_FORMAT = "fasjax-compare/1"
DEFAULT_CONTROLLERS: tuple[str, ...] = ("fas", "fas_nominal", "cascaded_pid", "eso_fas")
#: initial states: spread (std) about the reference's start (0, 1, 0, 1, 0, 0)
STATE_SCALE: tuple[float, ...] = (0.2, 0.2, 0.05, 0.2, 0.2, 0.1)
#: true mass and inertia drawn within this fraction of nominal
MISMATCH = 0.1
TOP_KEYS: tuple[str, ...] = ("controllers", "gains", "t_final", "dt", "precision", "batch")
BATCH_KEYS: tuple[str, ...] = ("n", "t_final", "seed", "state_scale", "mismatch")


def spec_from_dict(doc: Mapping[str, Any], base_dir: str | os.PathLike = ".", *,
                   names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The normal form of a compare spec (plain JSON data, every default filled in).

    ``names`` maps a key (``"batch.n"``) to the name a message should use for it (the
    command line's ``--batch``).
    """
    names = dict(names or {})

    def at(key: str) -> str:
        return names.get(key, key)

    doc = _spec.table("compare spec", doc)
    doc.pop("format", None)
    _spec.check_keys("spec", doc, TOP_KEYS)
    batch = _spec.table("batch", doc.get("batch", {}))
    _spec.check_keys("batch", batch, BATCH_KEYS)
    gains = _spec.choice(at("gains"), doc.get("gains", "printed"), ("printed", "stated"))
    out: dict[str, Any] = {"format": SPEC_FORMAT, "gains": gains}
    out["t_final"] = _spec.positive(at("t_final"), doc.get("t_final", 20.0), "s")
    out["dt"] = _spec.positive(at("dt"), doc.get("dt", 1e-3), "s")
    out["precision"] = _spec.precision(at("precision"), doc.get("precision", "float32"))
    b = {"n": _spec.integer(at("batch.n"), batch.get("n", 64)),
         "t_final": _spec.positive(at("batch.t_final"), batch.get("t_final", 10.0), "s"),
         "seed": _spec.integer(at("batch.seed"), batch.get("seed", 0), low=0, high=2**31 - 1),
         "state_scale": _spec.vector(at("batch.state_scale"),
                                     batch.get("state_scale", list(STATE_SCALE)), 6),
         "mismatch": _spec.bounded(at("batch.mismatch"), batch.get("mismatch", MISMATCH),
                                   low=0.0, high=1.0, high_open=True)}
    _spec.require(all(v >= 0 for v in b["state_scale"]),
                  f"{at('batch.state_scale')} must be >= 0, got {b['state_scale']}")
    out["batch"] = b
    for key, value in (("t_final", out["t_final"]), ("batch.t_final", b["t_final"])):
        if _budget.too_many_steps(value, out["dt"]):
            continue  # refused below, with the estimate
        try:
            steps_for(value, out["dt"], name=at(key))
        except FasjaxError as exc:
            raise SpecError(str(exc)) from None
    base = paper_setup(gains)

    def check(g: dict[str, Any]) -> None:
        try:
            base.replace(**gains_from_document(g))
        except FasjaxError as exc:
            raise SpecError(f"controllers: {exc}") from None

    controllers = doc.get("controllers", list(DEFAULT_CONTROLLERS))
    out["controllers"] = parse_controllers(controllers, pathlib.Path(base_dir),
                                           where=at("controllers"),
                                           check=check)
    _budget.check(estimate(out))
    return out


#: floats of one Monte-Carlo trajectory's draws (x0, sinusoid, gust, bias, true plant)
DRAW_FLOATS = 6 + 12 + 9 + 3 + 3
#: the paper scenario's recorded samples: every 10 ms
SAMPLE_PERIOD = 0.01


def estimate(spec: Mapping[str, Any]) -> _budget.Estimate:
    """What a compare spec (its normal form) costs: every controller on the paper's scenario
    (its trajectory kept every 10 ms) and on the Monte-Carlo batch (metrics only)."""
    k = len(spec["controllers"])
    dt, n = spec["dt"], spec["batch"]["n"]
    paper = _budget.steps(spec["t_final"], dt)
    batch = _budget.steps(spec["batch"]["t_final"], dt)
    samples = paper / max(1.0, round(SAMPLE_PERIOD / dt))
    memory = (_budget.RUNTIME_BYTES + 2 * samples * _budget.SAMPLE_BYTES
              + 3 * 8.0 * DRAW_FLOATS * _budget.as_float(n)
              + min(n, 2048) * _budget.TRAJECTORY_BYTES)
    c = _budget.count_text
    return _budget.estimate(
        "compare", [(k, paper, 1.0), (k * _budget.as_float(n), batch, 1.0)], peak_bytes=memory,
        detail=f"{k} controller(s) x ({c(paper)} steps + {c(n)} trajectories x {c(batch)} "
               "steps)",
        counts=[("steps per trajectory of the paper scenario", paper),
                ("steps per trajectory of the batch", batch), ("batch.n", n)])


def load_spec(path: str | os.PathLike | None = None, *,
              overrides: Mapping[str, Any] | None = None,
              names: Mapping[str, str] | None = None) -> dict[str, Any]:
    """A compare spec file (None: every default) with ``overrides`` applied: top-level keys,
    or ``"batch.KEY"`` for the batch's; None values are ignored."""
    doc: dict[str, Any] = {}
    base = pathlib.Path(".")
    if path is not None:
        doc, _ = _spec.read_toml(path, "compare spec")
        base = pathlib.Path(path).parent
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        head, _, tail = key.partition(".")
        if tail:
            doc[head] = {**_spec.table(head, doc.get(head, {})), tail: value}
        else:
            doc[key] = value
    with _spec.in_file(path):
        return spec_from_dict(doc, base, names=names)
