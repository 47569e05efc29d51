"""The settings layer shared by every command: TOML in, names and values checked, one hash.

Every command (``reproduce``, ``sweep``, ``tune``, ``compare``, ``falsify``) reads its settings
through these functions, so that the same kind of mistake gets the same kind of one-line
message from each of them:

* :func:`read_toml` reads a spec file (``tomllib``; ``tomli`` on Python 3.10): a missing file,
  a folder, a file that is not UTF-8 or not TOML each raise one :class:`~fasjax.errors.SpecError`
  (or :class:`~fasjax.errors.InputFileError`) naming the path;
* :func:`unknown` is the one place that suggests the nearest valid name
  (``unknown key 'amplitud'; did you mean 'amplitude'?``), :func:`check_keys` applies it to a
  table;
* :func:`number`, :func:`integer`, :func:`boolean`, :func:`choice`, :func:`vector`,
  :func:`pair` check a value's type and range and return it in normal form;
* :func:`settings_hash` is the canonical hash of normalised settings (SHA-256 of their sorted
  JSON), and :func:`differences` names what differs between two of them;
* :data:`PRECISIONS` and :func:`enable_precision` are the one convention for float32/float64.

A value's location in a message (``where``) is the spec key (``families.sinusoid.frequency``,
``[optimizer] learning_rate``) or, for a value given on the command line, the flag (``--dt``).
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import pathlib
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from .errors import InputFileError, SpecError, SpecTypeError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as a package
    try:
        import tomli as tomllib  # type: ignore[no-redef]
    except ModuleNotFoundError:
        tomllib = None  # type: ignore[assignment]

#: the two floating-point precisions a spec or a ``--precision`` flag may name
PRECISIONS: tuple[str, ...] = ("float32", "float64")


# ---------------------------------------------------------------------------------------
# files
def read_text(path: str | os.PathLike, what: str = "spec file") -> str:
    """The UTF-8 text of an input file; a missing path, a folder or an unreadable file raise
    :class:`InputFileError` naming ``what`` and the path."""
    p = pathlib.Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError(f"{what} {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise InputFileError(f"{what} {str(p)!r} is a folder, not a file") from None
    except UnicodeDecodeError:
        raise InputFileError(f"{what} {str(p)!r} is not a UTF-8 text file") from None
    except OSError as exc:
        raise InputFileError(f"cannot read the {what} {str(p)!r}: "
                             f"{exc.strerror or exc}") from None


def parse_toml(text: str, source: str = "spec") -> dict[str, Any]:
    """Parse TOML text (no eval, no pickle); malformed text raises :class:`SpecError`."""
    if tomllib is None:  # pragma: no cover - Python 3.10 without tomli
        raise SpecError("reading a spec needs Python >= 3.11 (tomllib) or the 'tomli' package")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source} is not valid TOML: {exc}") from None
    except RecursionError:
        raise SpecError(f"{source} is nested too deeply to be a spec") from None


@contextmanager
def in_file(source: str | os.PathLike | None) -> Iterator[None]:
    """Put the spec file ``source`` at the head of a :class:`SpecError` raised while its
    settings are read (``spec.toml: [train]: unknown key 'bach'; ...``), keeping the error's
    type; an error that names a command-line option (``--dt must be ...``) keeps its own
    head, and None (settings not from a file) changes nothing."""
    try:
        yield
    except SpecError as exc:
        message = str(exc)
        head = f"{os.fspath(source)}: " if source is not None else ""
        if not head or message.startswith((head, "--")):
            raise
        raise type(exc)(head + message) from None


def read_toml(path: str | os.PathLike, what: str = "spec file") -> tuple[dict[str, Any], str]:
    """``(data, text)`` of a TOML spec file, every failure one :class:`SpecError` line."""
    text = read_text(path, what)
    return parse_toml(text, f"{what} {str(path)!r}"), text


# ---------------------------------------------------------------------------------------
# names
def nearest(name: str, known: Iterable[str]) -> str | None:
    """The known name closest to ``name`` (case-insensitive), or None if none is close."""
    known = list(known)
    lower = {str(k).lower(): k for k in known}
    found = difflib.get_close_matches(str(name).lower(), list(lower), n=1, cutoff=0.5)
    return lower[found[0]] if found else None


def unknown(noun: str, name: str, known: Iterable[str], *, where: str = "",
            shown: str | None = None) -> SpecError:
    """The error for an unknown name, with the nearest valid one and the valid set.

    ``where`` is the table the name was found in, written before the message
    (``families.sinusoid: unknown key 'amplitud'; did you mean 'amplitude'? (valid: ...)``).
    ``shown`` replaces the quoted name (``[optimiser]`` for a section).
    """
    known = [str(k) for k in known]
    near = nearest(name, known)
    hint = f"; did you mean {near!r}?" if near is not None else ""
    what = repr(name) if shown is None else shown
    valid = f" (valid: {', '.join(known)})" if known else ""
    prefix = f"{where}: " if where else ""
    return SpecError(f"{prefix}unknown {noun} {what}{hint}{valid}")


def check_keys(where: str, table: Mapping[str, Any], allowed: Iterable[str], *,
               noun: str = "key") -> None:
    """Raise :func:`unknown` for the first key of ``table`` not in ``allowed``."""
    allowed = list(allowed)
    for key in table:
        if key not in allowed:
            raise unknown(noun, key, allowed, where=where)


def table(where: str, value: Any) -> dict[str, Any]:
    """A TOML table (a mapping) as a dict."""
    if not isinstance(value, Mapping):
        raise SpecTypeError(f"{where} must be a table, got {value!r}")
    return dict(value)


# ---------------------------------------------------------------------------------------
# values
def require(ok: bool, message: str) -> None:
    """Raise :class:`SpecError` with ``message`` unless ``ok``."""
    if not ok:
        raise SpecError(message)


def number(where: str, value: Any) -> float:
    """A finite real number (a boolean is not a number)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SpecTypeError(f"{where} must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise SpecError(f"{where} must be finite, got an integer of {len(str(value))} "
                        "digits") from None
    if not math.isfinite(v):
        raise SpecError(f"{where} must be finite, got {value!r}")
    return v


def positive(where: str, value: Any, unit: str = "") -> float:
    """A finite number > 0 (``unit`` is named in the message)."""
    v = number(where, value)
    if not v > 0:
        raise SpecError(f"{where} must be finite and > 0{f' {unit}' if unit else ''}, got "
                        f"{value!r}")
    return v


def bounded(where: str, value: Any, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, high_open: bool = False, unit: str = "") -> float:
    """A finite number in the interval given by ``low``/``high`` (closed unless ``*_open``)."""
    v = number(where, value)
    bad = ((low is not None and (v <= low if low_open else v < low))
           or (high is not None and (v >= high if high_open else v > high)))
    if bad:
        lo = "" if low is None else f"{'(' if low_open else '['}{low:g}"
        hi = "" if high is None else f"{high:g}{')' if high_open else ']'}"
        if low is not None and high is not None:
            rng = f"lie in {lo}, {hi}"
        elif low is not None:
            rng = f"be {'>' if low_open else '>='} {low:g}"
        else:
            rng = f"be {'<' if high_open else '<='} {high:g}"
        raise SpecError(f"{where} must {rng}{f' {unit}' if unit else ''}, got {value!r}")
    return v


def integer(where: str, value: Any, low: int = 1, high: int | None = None) -> int:
    """An integer in ``[low, high]`` (a boolean or a float is not an integer)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (
            high is not None and value > high):
        rng = f">= {low}" if high is None else f"in {low}..{high}"
        cls = SpecTypeError if isinstance(value, bool) or not isinstance(value, int) \
            else SpecError
        raise cls(f"{where} must be an integer {rng}, got {value!r}")
    return int(value)


def boolean(where: str, value: Any) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise SpecTypeError(f"{where} must be true or false, got {value!r}")
    return value


def string(where: str, value: Any) -> str:
    """A string."""
    if not isinstance(value, str):
        raise SpecTypeError(f"{where} must be a string, got {value!r}")
    return value


def choice(where: str, value: Any, choices: Iterable[str]) -> str:
    """One of ``choices`` (an unknown one names the nearest)."""
    choices = tuple(choices)
    if not isinstance(value, str) or value not in choices:
        near = nearest(value, choices) if isinstance(value, str) else None
        hint = f"; did you mean {near!r}?" if near is not None else ""
        raise SpecError(f"{where} must be one of {choices}, got {value!r}{hint}")
    return value


def vector(where: str, value: Any, n: int) -> list[float]:
    """``n`` finite numbers (one number stands for all ``n``)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return [number(where, value)] * n
    if not isinstance(value, list | tuple) or len(value) != n:
        raise SpecError(f"{where} must be a number or a list of {n} numbers, got {value!r}")
    return [number(where, v) for v in value]


def pair(where: str, value: Any) -> list[float]:
    """A ``[low, high]`` range with low <= high."""
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise SpecError(f"{where} must be a [low, high] pair, got {value!r}")
    lo, hi = (number(where, v) for v in value)
    if hi < lo:
        raise SpecError(f"{where}: a range needs low <= high, got [{lo:g}, {hi:g}]")
    return [lo, hi]


def precision(where: str, value: Any) -> str:
    """``"float32"`` or ``"float64"``."""
    if value not in PRECISIONS:
        raise SpecError(f"{where} must be one of {PRECISIONS}, got {value!r}")
    return str(value)


def enable_precision(name: str) -> None:
    """Switch JAX to 64-bit floats for ``"float64"`` (before any array is made in the
    command); ``"float32"`` leaves the setting as it is."""
    precision("precision", name)
    if name == "float64":
        import jax

        jax.config.update("jax_enable_x64", True)


def check_precision_enabled(name: str) -> None:
    """Raise :class:`SpecError` if ``name`` is float64 and JAX runs with 32-bit floats."""
    import jax

    if name == "float64" and not jax.config.read("jax_enable_x64"):
        raise SpecError("precision = 'float64' needs jax_enable_x64: pass --precision float64 "
                        "on the command line, or call jax.config.update('jax_enable_x64', "
                        "True) first")


# ---------------------------------------------------------------------------------------
# identity
def canonical_json(data: Any) -> str:
    """The canonical JSON text of normalised settings (sorted keys, no spaces, no NaN)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _hashable(obj: Any) -> Any:
    """``obj`` as plain JSON values: mappings and sequences (lists, tuples) element by
    element, numpy scalars as Python numbers, and an array (anything with ``__array__``:
    numpy, JAX) as its dtype, shape and the SHA-256 of its C-ordered bytes, so that its
    values count exactly (non-finite ones included) whatever its size."""
    if isinstance(obj, Mapping):
        return {k: _hashable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_hashable(v) for v in obj]
    if obj is None or isinstance(obj, (str, int, float)):
        return obj
    import numpy as np

    if isinstance(obj, np.generic):
        return _hashable(obj.item())
    if hasattr(obj, "__array__"):
        arr = np.ascontiguousarray(np.asarray(obj))
        if arr.dtype.hasobject:
            raise TypeError(f"cannot hash an array of Python objects ({arr.dtype})")
        return {"array": {"dtype": arr.dtype.str, "shape": list(arr.shape),
                          "sha256": hashlib.sha256(arr.tobytes()).hexdigest()}}
    raise TypeError(f"cannot hash a value of type {type(obj).__name__} as settings")


def settings_hash(data: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of normalised settings: what identifies a run.

    Besides JSON values, ``data`` may hold tuples, numpy scalars and arrays (numpy, JAX);
    see :func:`_hashable`. Plain JSON values hash as their canonical JSON text alone."""
    return hashlib.sha256(canonical_json(_hashable(data)).encode("utf-8")).hexdigest()


def _flat(obj: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(obj, list) and obj and all(isinstance(v, Mapping) for v in obj):
        out = {}
        for i, v in enumerate(obj):
            out.update(_flat(v, f"{prefix}[{i}]"))
        return out
    return {prefix: obj}


def differences(old: Mapping[str, Any], new: Mapping[str, Any], limit: int = 4) -> list[str]:
    """``key: old -> new`` for the first settings that differ between two normalised
    settings (nested keys dotted)."""
    a, b = _flat(old), _flat(new)
    diffs = []
    for key in sorted(set(a) | set(b)):
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            diffs.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return diffs[:limit] + ([f"... ({len(diffs) - limit} more)"] if len(diffs) > limit else [])
