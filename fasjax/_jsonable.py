"""Plain JSON for the commands' summaries: numbers as numbers, pytrees as their parameters.

:func:`jsonable` turns what a report holds into JSON types that any program reads: NumPy and
JAX arrays become (nested) lists of numbers, a complex number the pair ``[re, im]``, and a
dataclass (a disturbance, a reference, plant parameters, a Config) an object naming its
class, ``{"type": "Sinusoid", "amplitude": [...], "frequency": [...], ...}``, with its fields
converted the same way. A function field is named by its qualified name. Non-finite floats
become ``None`` (JSON ``null``) unless ``nonfinite="string"`` keeps the project's
``"inf"``/``"-inf"``/``"nan"`` strings of :func:`fasjax._io.atomic_write_json`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np


def _float(f: float, nonfinite: str) -> Any:
    if math.isfinite(f):
        return f
    if nonfinite == "null":
        return None
    return "inf" if f > 0 else "-inf" if f < 0 else "nan"


def jsonable(obj: Any, nonfinite: str = "null") -> Any:
    """``obj`` in plain JSON types (see the module docstring); raises TypeError for a value
    that has no JSON form, so that no Python repr reaches a summary."""
    def conv(v: Any) -> Any:
        return jsonable(v, nonfinite)

    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return _float(float(obj), nonfinite)
    if isinstance(obj, complex | np.complexfloating):
        c = complex(obj)
        return [_float(c.real, nonfinite), _float(c.imag, nonfinite)]
    if isinstance(obj, Mapping):
        return {str(k): conv(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [conv(v) for v in obj]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"type": type(obj).__name__,
                **{f.name: conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if hasattr(obj, "__array__") or isinstance(obj, np.ndarray):
        return conv(np.asarray(obj).tolist())
    if callable(obj):
        return getattr(obj, "__qualname__", type(obj).__name__)
    raise TypeError(f"no plain JSON form for a {type(obj).__name__}")
