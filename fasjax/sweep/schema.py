"""What a sweep spec may hold, and how each value is checked.

Every mistake is a :class:`~fasjax.errors.SpecError` (a ``ValueError``) naming the key
(``families.sinusoid.frequency``), the allowed range and unit, and for an unknown key the
nearest valid one. The defaults of the families' parameters are those of the samplers in
:mod:`fasjax.families` (read from their signatures, so they live in one place).
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

from .. import families as fam
from .._spec import integer as _integer
from .._spec import number, pair, vector
from ..errors import SpecError

SPEC_FORMAT = "fasjax-sweep/1"
DIAGNOSTICS = ("basic", "lyapunov", "full")

#: top-level keys and their defaults (``...``: required)
TOP_DEFAULTS: dict[str, Any] = {
    "name": "sweep", "samples": ..., "horizon": 20.0, "dt": 1e-3, "precision": "float32",
    "seed": 0, "chunk_size": 2048, "block": 1024, "diagnostics": "lyapunov",
    "diagnostics_every": 1,
    "controllers": ["fas", "fas_nominal"], "theorem1_tol": 1e-3, "worst": 3,
    "setup": {}, "families": {}, "grid": {},
}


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


def _signed(where: str, values: list[float], sign: str, unit: str) -> None:
    if sign == "nonneg" and any(v < 0 for v in values):
        raise SpecError(f"{where} must be >= 0 ({unit}), got a negative value {min(values):g}")
    if sign == "positive" and any(v <= 0 for v in values):
        raise SpecError(f"{where} must be > 0 ({unit}), got {min(values):g}")


def normalise_param(where: str, p: Param, value: Any) -> Any:
    """A family parameter in normal form (lists of floats), validated."""
    if p.kind == "range3":
        if isinstance(value, list) and len(value) == 3 and all(isinstance(v, list)
                                                               for v in value):
            out = [pair(f"{where}[{i}]", v) for i, v in enumerate(value)]
        else:
            out = [pair(where, value)] * 3
        _signed(where, [v for pr in out for v in pr], p.sign, p.unit)
        return out
    if p.kind == "range1":
        out = pair(where, value)
    elif p.kind in ("vec3", "vec6"):
        out = vector(where, value, 3 if p.kind == "vec3" else 6)
    elif p.kind == "number":
        out = number(where, value)
    elif p.kind == "count":
        return _integer(where, value)
    else:  # choices
        if not isinstance(value, list) or not value:
            raise SpecError(f"{where} must be a non-empty list of values ({p.unit})")
        out = [number(where, v) for v in value]
    _signed(where, out if isinstance(out, list) else [out], p.sign, p.unit)
    return out


def grid_value(p: Param, v: float) -> Any:
    """What one grid value means for a parameter: a point range, a constant, one choice."""
    return {"range3": [[v, v]] * 3, "range1": [v, v], "vec3": [v] * 3, "vec6": [v] * 6,
            "number": v, "count": v, "choices": [v]}[p.kind]
