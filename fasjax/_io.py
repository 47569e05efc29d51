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

GAINS_FORMAT = "fasjax-gains/1"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename)."""
    path = pathlib.Path(path)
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


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _clean(obj: Any) -> Any:
    """Replace non-finite floats by strings so that the JSON stays standard."""
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else ("inf" if f > 0 else "-inf" if f < 0 else "nan")
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as standard JSON (non-finite floats as "inf"/"-inf"/"nan") atomically."""
    text = json.dumps(_clean(obj), indent=2, default=_json_default, allow_nan=False)
    atomic_write_text(path, text + "\n")


def atomic_write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray]) -> None:
    """Write arrays as an ``.npz`` atomically (read back with ``allow_pickle=False``)."""
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def _poles_to_json(poles: Any) -> list:
    out = []
    for p in np.ravel(np.asarray(poles, dtype=complex)):
        out.append(float(p.real) if p.imag == 0 else [float(p.real), float(p.imag)])
    return out


def _poles_from_json(name: str, values: Any) -> tuple:
    if not isinstance(values, list):
        raise ValueError(f"{name} must be a list of poles")
    out = []
    for v in values:
        if isinstance(v, list) and len(v) == 2:
            out.append(complex(float(v[0]), float(v[1])))
        elif isinstance(v, int | float):
            out.append(float(v))
        else:
            raise ValueError(f"{name}: each pole is a number or a [re, im] pair, got {v!r}")
    return tuple(out)


def save_gains(path: str | os.PathLike, *, x_poles: Any, z_poles: Any, epsilon: float,
               mu: float, **meta: Any) -> None:
    """Write a tuned-gains file (``fasjax-gains/1``), atomically.

    The file holds the eigenvalues (complex ones as [re, im]), eps and mu, plus any
    JSON-serialisable metadata (how they were obtained). :func:`load_gains` reads it back.
    """
    doc = {"format": GAINS_FORMAT, "x_poles": _poles_to_json(x_poles),
           "z_poles": _poles_to_json(z_poles), "epsilon": float(epsilon), "mu": float(mu),
           "meta": meta}
    atomic_write_json(path, doc)


def load_gains(path: str | os.PathLike) -> dict[str, Any]:
    """Read a tuned-gains file into :class:`fasjax.Config` settings.

    Use as ``cfg.replace(**fj.load_gains("tuned_gains.json"))``; the settings are validated
    again by ``replace`` (Condition 1 included).
    """
    p = pathlib.Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"gains file {str(p)!r} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"gains file {str(p)!r} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != GAINS_FORMAT:
        raise ValueError(f"{str(p)!r} is not a {GAINS_FORMAT} gains file")
    return {"x_poles": _poles_from_json("x_poles", doc.get("x_poles")),
            "z_poles": _poles_from_json("z_poles", doc.get("z_poles")),
            "epsilon": float(doc["epsilon"]), "mu": float(doc["mu"])}
