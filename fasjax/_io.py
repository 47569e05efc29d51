"""Atomic file writes and the tuned-gains file format, shared by every long job.

A finished file is written to a temporary name in the same folder, flushed to disk and then
renamed over its final name, so that a job killed at any instant leaves either the old file
or the complete new one, never a half-written file under the final name.
"""

from __future__ import annotations

import io
import json
import math
import os
import pathlib
import tempfile
from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import ConfigError, ConfigTypeError, InputFileError, ResultsFolderError

GAINS_FORMAT = "fasjax-gains/1"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename).

    A failure of the file system (a read-only or full disk, a file where a folder belongs)
    raises :class:`~fasjax.errors.ResultsFolderError` naming the path; the file's previous
    version, if any, is left as it was.
    """
    path = pathlib.Path(path)
    try:
        _write(path, data)
    except OSError as exc:
        raise ResultsFolderError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None


def _write(path: pathlib.Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give what open() would
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 text atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def json_safe(obj: Any) -> Any:
    """Replace non-finite floats by strings so that the JSON stays standard."""
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else ("inf" if f > 0 else "-inf" if f < 0 else "nan")
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as standard JSON (non-finite floats as "inf"/"-inf"/"nan") atomically."""
    text = json.dumps(json_safe(obj), indent=2, default=json_default, allow_nan=False)
    atomic_write_text(path, text + "\n")


def atomic_write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """Write arrays as an ``.npz`` atomically (read back with ``allow_pickle=False``)."""
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})  # pyright: ignore[reportArgumentType]
    atomic_write_bytes(path, buf.getvalue())


def _poles_to_json(poles: Any) -> list:
    out = []
    for p in np.ravel(np.asarray(poles, dtype=complex)):
        out.append(float(p.real) if p.imag == 0 else [float(p.real), float(p.imag)])
    return out


def _real(where: str, v: Any) -> float:
    """A finite real number from a gains document (a boolean or a string is not one)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ConfigTypeError(f"{where} must be a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:
        raise ConfigError(f"{where} must be finite, got an integer of {len(str(v))} "
                          "digits") from None
    if not math.isfinite(f):
        raise ConfigError(f"{where} must be finite, got {v!r}")
    return f


def _poles_from_json(name: str, values: Any) -> tuple:
    if not isinstance(values, list):
        raise ConfigError(f"{name} must be a list of poles, got {values!r}")
    out: list[complex | float] = []
    for v in values:
        if isinstance(v, list) and len(v) == 2:
            re, im = (_real(f"{name}: a pole's part", a) for a in v)
            out.append(complex(re, im) if im else re)
        elif isinstance(v, int | float) and not isinstance(v, bool):
            out.append(_real(name, v))
        else:
            raise ConfigError(f"{name}: each pole is a number or a [re, im] pair, got {v!r}")
    return tuple(out)


#: the settings a gains document must carry (plus eps: ``epsilon`` or ``epsilon_x`` and
#: ``epsilon_z``); ``Q_x``, ``Q_z`` may be absent (the identity)
GAINS_KEYS: tuple[str, ...] = ("x_poles", "z_poles", "mu")


def _at(where: str, key: str) -> str:
    """``gains.epsilon`` for a spec key, ``gains file 'g.json': epsilon`` for a file."""
    return f"{where}: {key}" if " " in where else f"{where}.{key}"


def _matrix(where: str, value: Any, n: int) -> tuple:
    if not (isinstance(value, list) and len(value) == n and
            all(isinstance(r, list) and len(r) == n for r in value)):
        raise ConfigError(f"{where} must be a {n} x {n} matrix (a list of {n} rows), got "
                          f"{value!r}")
    return tuple(tuple(_real(where, v) for v in row) for row in value)


def gains_from_document(doc: Mapping[str, Any], where: str = "gains") -> dict[str, Any]:
    """The :class:`fasjax.Config` settings of a gains document (the JSON of a
    ``fasjax-gains/1`` file, or the same keys in a spec), every value typed strictly:
    ``x_poles``, ``z_poles``, ``mu``, eps as ``epsilon`` or the pair ``epsilon_x``,
    ``epsilon_z``, and the Lyapunov weights ``Q_x`` (4 x 4), ``Q_z`` (2 x 2) (absent: the
    identity)."""
    if not isinstance(doc, Mapping):
        raise ConfigTypeError(f"{where} must be a table of gains, got {doc!r}")
    missing = [k for k in GAINS_KEYS if k not in doc]
    has_pair = "epsilon_x" in doc and "epsilon_z" in doc
    if "epsilon" not in doc and not has_pair:
        missing.append("epsilon")
    if missing:
        raise ConfigError(f"{where} needs {', '.join(repr(k) for k in missing)} (a gains "
                          f"document holds x_poles, z_poles, mu and epsilon, or epsilon_x and "
                          f"epsilon_z)")
    out: dict[str, Any] = {"x_poles": _poles_from_json(_at(where, "x_poles"), doc["x_poles"]),
                           "z_poles": _poles_from_json(_at(where, "z_poles"), doc["z_poles"]),
                           "mu": _real(_at(where, "mu"), doc["mu"])}
    if has_pair:
        pair = (_real(_at(where, "epsilon_x"), doc["epsilon_x"]),
                _real(_at(where, "epsilon_z"), doc["epsilon_z"]))
        if "epsilon" in doc and not (pair[0] == pair[1] == _real(_at(where, "epsilon"),
                                                                 doc["epsilon"])):
            raise ConfigError(f"{where}: epsilon = {doc['epsilon']!r} is given beside "
                              f"epsilon_x, epsilon_z = {pair}; it may only repeat them when "
                              "they are equal")
        out["epsilon"] = pair[0] if pair[0] == pair[1] else pair
    else:
        out["epsilon"] = _real(_at(where, "epsilon"), doc["epsilon"])
    for key, n in (("Q_x", 4), ("Q_z", 2)):
        out[key] = None if doc.get(key) is None else _matrix(_at(where, key), doc[key], n)
    return out


def gains_to_document(settings: Mapping[str, Any], *, file: bool = False) -> dict[str, Any]:
    """The JSON form of gain settings: complex poles as [re, im]; eps as ``epsilon`` when
    the channels share it, else ``epsilon_x``, ``epsilon_z`` (``file``: the file format's
    form, ``epsilon_x``, ``epsilon_z`` always, ``epsilon`` beside them when equal);
    ``Q_x``, ``Q_z`` when given. Non-finite values are refused: no file could hold them and
    be read back."""
    eps = settings["epsilon"]
    ex, ez = (float(eps), float(eps)) if np.ndim(eps) == 0 else (float(eps[0]), float(eps[1]))
    doc: dict[str, Any] = {"x_poles": _poles_to_json(settings["x_poles"]),
                           "z_poles": _poles_to_json(settings["z_poles"])}
    if file or ex != ez:
        doc.update(epsilon_x=ex, epsilon_z=ez)
    if ex == ez:
        doc["epsilon"] = ex
    doc["mu"] = float(settings["mu"])
    values = [v for p in doc["x_poles"] + doc["z_poles"]
              for v in (p if isinstance(p, list) else [p])] + [ex, ez, doc["mu"]]
    for key in ("Q_x", "Q_z"):
        if settings.get(key) is not None:
            doc[key] = np.asarray(settings[key], float).tolist()
            values += [v for row in doc[key] for v in row]
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"gains must be finite to be saved, got {doc}")
    return doc


def save_gains(path: str | os.PathLike, *, x_poles: Any, z_poles: Any, epsilon: Any,
               mu: float, Q_x: Any = None, Q_z: Any = None, **meta: Any) -> None:
    """Write a tuned-gains file (``fasjax-gains/1``), atomically.

    The file holds the eigenvalues (complex ones as [re, im]), eps (one value, or the pair
    (eps_x, eps_z)), mu and, when given, the Lyapunov weights Q_x (4 x 4) and Q_z (2 x 2),
    plus any JSON-serialisable metadata (how they were obtained). :func:`load_gains` reads it
    back. Non-finite values are refused (:class:`~fasjax.errors.ConfigError`).
    """
    doc = {"format": GAINS_FORMAT, **gains_to_document(
        {"x_poles": x_poles, "z_poles": z_poles, "epsilon": epsilon, "mu": mu, "Q_x": Q_x,
         "Q_z": Q_z}, file=True), "meta": meta}
    atomic_write_json(path, doc)


def load_gains(path: str | os.PathLike) -> dict[str, Any]:
    """Read a tuned-gains file into :class:`fasjax.Config` settings.

    Use as ``cfg.replace(**fj.load_gains("tuned_gains.json"))``; the settings are validated
    again by ``replace`` (Condition 1 included).
    """
    p = pathlib.Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputFileError(f"gains file {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise InputFileError(f"gains file {str(p)!r} is a folder, not a file") from None
    except RecursionError:
        raise ConfigError(f"gains file {str(p)!r} is nested too deeply") from None
    except ValueError as exc:  # not JSON, not UTF-8, or an integer of over 4300 digits
        raise ConfigError(f"gains file {str(p)!r} is not valid JSON: {exc}") from None
    except OSError as exc:
        raise InputFileError(f"cannot read the gains file {str(p)!r}: "
                             f"{exc.strerror or exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != GAINS_FORMAT:
        raise ConfigError(f"{str(p)!r} is not a {GAINS_FORMAT} gains file")
    return gains_from_document(doc, f"gains file {str(p)!r}")
