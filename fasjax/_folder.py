"""A results folder that one command owns: its record, checksummed caches, quarantine.

Every command that writes results (``reproduce``, ``sweep``, ``tune``, ``compare``,
``falsify``) writes them into a folder it owns. The folder's ``spec.json`` records which
command made it, with which normalised settings and their hash (:func:`fasjax._spec.settings_hash`).
:meth:`ResultsFolder.claim` applies one policy everywhere:

* a new or empty folder is created and recorded;
* a folder recorded by the same command with the same settings is resumed;
* a folder recorded by the same command with other settings is refused, naming what differs,
  unless ``fresh``: then exactly the files that command writes are removed first;
* a folder of another command, a folder that holds other files, or a file where the folder
  belongs is refused, whatever ``fresh`` says (nothing is ever discarded silently).

Caches that a resumed run reads back (:func:`write_npz`, :func:`write_json_cache`) carry a
SHA-256 of their contents; a file that does not read back complete and with a matching
checksum is moved aside (its suffix replaced by ``.bad``, :func:`quarantine`) and computed
again.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import io
import json
import os
import pathlib
import shutil
import zipfile
import zlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._io import atomic_write_bytes, atomic_write_json, atomic_write_text, json_default, json_safe
from ._spec import canonical_json, differences, settings_hash
from .errors import ResultsFolderError

RECORD = "spec.json"
FOLDER_FORMAT = "fasjax-results/1"
#: records written before the command was named in them
_LEGACY_FORMATS = {"fasjax-sweep-results/1": "sweep"}
CHECKSUM_KEY = "__sha256__"
#: what reading a damaged ``.npz`` can raise (a truncated or bit-flipped zip archive: a bad
#: header, CRC or compression method, a short read, an impossible array header)
NPZ_ERRORS: tuple[type[BaseException], ...] = (
    zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, NotImplementedError,
    RuntimeError, zlib.error, MemoryError, OverflowError)


def _is_temporary(name: str) -> bool:
    """Temporary files of the atomic writes (``.NAME.XXXX.tmp``) do not make a folder used."""
    return name.startswith(".") and name.endswith(".tmp")


@dataclasses.dataclass(frozen=True)
class FolderRecord:
    """What ``spec.json`` says: the command, the settings' hash and the settings."""

    command: str
    hash: str
    spec: dict[str, Any]


def read_record(path: str | os.PathLike) -> FolderRecord | None:
    """The record of the results folder ``path``, or None if it has none.

    Raises :class:`ResultsFolderError` if ``spec.json`` exists but is not a fasjax record.
    """
    meta = pathlib.Path(path) / RECORD
    try:
        doc = json.loads(meta.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (ValueError, RecursionError, OSError):  # not JSON (or not UTF-8), too deep
        raise ResultsFolderError(f"{str(meta)!r} is not a fasjax results record; choose "
                                 "another --out folder") from None
    try:
        fmt = doc.get("format")
        command = doc.get("command") or _LEGACY_FORMATS.get(fmt)
        if not isinstance(command, str) or not isinstance(doc["hash"], str) or \
                not isinstance(doc["spec"], dict):
            raise KeyError
        return FolderRecord(command=command, hash=doc["hash"], spec=doc["spec"])
    except (KeyError, TypeError, AttributeError):
        raise ResultsFolderError(f"{str(meta)!r} is not a fasjax results record; choose "
                                 "another --out folder") from None


@dataclasses.dataclass(frozen=True)
class ResultsFolder:
    """The folder ``path`` as the results of ``command`` run with the settings ``spec``.

    Attributes:
        path: the folder.
        command: the command's name (``"sweep"``, ``"tune"``, ...).
        spec: the normalised settings (plain JSON data); their hash identifies the results.
        outputs: names (glob patterns, relative to ``path``) of everything the command
            writes there: what ``fresh`` removes, and what a folder without a record may
            hold and still be taken as this command's.
        text: the spec file's text, kept as ``spec.toml`` (None: not written).
    """

    path: pathlib.Path
    command: str
    spec: dict[str, Any]
    outputs: tuple[str, ...] = ()
    text: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", pathlib.Path(self.path))

    @property
    def hash(self) -> str:
        return settings_hash(self.spec)

    def _entries(self) -> list[str]:
        if not self.path.exists():
            return []
        return sorted(p.name for p in self.path.iterdir() if not _is_temporary(p.name))

    def _ours(self, name: str) -> bool:
        return name in (RECORD, "spec.toml") or any(fnmatch.fnmatch(name, pat)
                                                    for pat in self.outputs)

    def inspect(self) -> bool:
        """Check the folder without changing it; True if it holds these very results (a
        resume), False if it is new, empty or holds only this command's files without a
        record. Raises :class:`ResultsFolderError` for every folder that is refused."""
        return self._check(fresh=False)

    def _check(self, fresh: bool) -> bool:
        where = f"--out {str(self.path)!r}"
        if self.path.exists() and not self.path.is_dir():
            raise ResultsFolderError(f"{where} is a file, not a folder")
        record = read_record(self.path) if self.path.exists() else None
        if record is None:
            used = self._entries()
            foreign = [n for n in used if not self._ours(n)]
            if foreign:
                raise ResultsFolderError(
                    f"{where} is not empty and holds no {self.command} results (no {RECORD}; "
                    f"found {', '.join(foreign[:3])}); choose an empty or new folder")
            return False
        if record.command != self.command:
            raise ResultsFolderError(
                f"{where} holds the results of `fasjax {record.command}`, not of `fasjax "
                f"{self.command}`; choose another --out folder (--fresh only restarts a "
                "folder of the same command)")
        if record.hash != self.hash:
            if fresh:
                return False
            diff = "; ".join(differences(record.spec, self.spec))
            raise ResultsFolderError(
                f"{where} holds the results of another {self.command} spec (stored "
                f"{record.hash[:12]}, this spec {self.hash[:12]}; {diff}). Resuming needs the "
                "same spec: use another --out folder, or --fresh to discard those results")
        return True

    def claim(self, fresh: bool = False) -> bool:
        """Make the folder this run's: create and record it, or accept it for a resume.

        ``fresh`` removes everything this command writes (its :attr:`outputs`) first, in a
        folder of this command (whatever its settings). Returns True for a resume (the
        folder holds results of these very settings and ``fresh`` is off).
        """
        resume = self._check(fresh)
        if fresh:
            self.discard()
            resume = False
        if not resume:
            make_folder(self.path, "output folder")
            # the record first: processes starting together must find it first
            atomic_write_json(self.path / RECORD, {
                "format": FOLDER_FORMAT, "command": self.command, "hash": self.hash,
                "spec": self.spec})
            if self.text is not None:
                atomic_write_text(self.path / "spec.toml", self.text)
        return resume

    def discard(self) -> list[str]:
        """Remove what this command writes in the folder (its outputs, record included);
        other files stay. Returns the names removed."""
        removed = []
        for name in self._entries():
            if not self._ours(name):
                continue
            p = self.path / name
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink(missing_ok=True)
            removed.append(name)
        return removed


# ---------------------------------------------------------------------------------------
# checksummed caches
def make_folder(path: str | os.PathLike, what: str = "results folder") -> pathlib.Path:
    """Create the folder ``path`` (and its parents); a file in the way, a read-only or full
    disk raise :class:`ResultsFolderError` naming it."""
    path = pathlib.Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ResultsFolderError(f"cannot create the {what} {str(path)!r}: "
                                 f"{exc.strerror or exc}") from None
    return path


def quarantine(path: str | os.PathLike) -> pathlib.Path | None:
    """Move a damaged file aside, its suffix replaced by ``.bad`` (kept for inspection);
    returns the new path, or None if the file had gone meanwhile."""
    path = pathlib.Path(path)
    bad = path.with_suffix(".bad")
    try:
        os.replace(path, bad)
    except FileNotFoundError:
        return None
    return bad


def _digest(arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def npz_bytes(arrays: Mapping[str, Any]) -> bytes:
    """An ``.npz`` of ``arrays`` with a SHA-256 of their names, types, shapes and bytes."""
    data = {str(k): np.asarray(v) for k, v in arrays.items()}
    data[CHECKSUM_KEY] = np.asarray(_digest(data))
    buf = io.BytesIO()
    np.savez(buf, **data)  # pyright: ignore[reportArgumentType]  (NumPy's stub: kwargs as arrays)
    return buf.getvalue()


def write_npz(path: str | os.PathLike, arrays: Mapping[str, Any]) -> None:
    """Write a checksummed ``.npz`` atomically (read back with :func:`read_npz`)."""
    atomic_write_bytes(path, npz_bytes(arrays))


def read_npz(path: str | os.PathLike, *,
             set_aside: bool = True) -> dict[str, np.ndarray] | None:
    """The arrays of a checksummed ``.npz``: None if the file is absent; a file that is
    truncated, not an ``.npz``, without its checksum or with altered contents is moved aside
    (suffix ``.bad``, if ``set_aside``) and None returned."""
    path = pathlib.Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None
    except NPZ_ERRORS:
        return _bad(path, set_aside)
    stored = arrays.pop(CHECKSUM_KEY, None)
    if stored is None or str(stored) != _digest(arrays):
        return _bad(path, set_aside)
    return arrays


def _bad(path: pathlib.Path, set_aside: bool) -> None:
    if set_aside:
        quarantine(path)
    return None


def write_json_cache(path: str | os.PathLike, doc: Mapping[str, Any]) -> None:
    """Write a JSON cache with a SHA-256 of its canonical form, atomically."""
    body = {k: v for k, v in doc.items() if k != CHECKSUM_KEY}
    # the checksum covers the JSON as it is written (non-finite floats as strings)
    body = json.loads(json.dumps(json_safe(body), default=json_default, allow_nan=False))
    body[CHECKSUM_KEY] = hashlib.sha256(canonical_json(body).encode()).hexdigest()
    atomic_write_json(path, body)


def read_json_cache(path: str | os.PathLike, *, set_aside: bool = True) -> dict | None:
    """A JSON cache written by :func:`write_json_cache`; a damaged one is moved aside."""
    path = pathlib.Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (ValueError, RecursionError, OSError):  # not JSON (or not UTF-8), too deep
        return _bad(path, set_aside)
    if not isinstance(doc, dict):
        return _bad(path, set_aside)
    stored = doc.pop(CHECKSUM_KEY, None)
    try:
        ok = stored == hashlib.sha256(canonical_json(doc).encode()).hexdigest()
    except (TypeError, ValueError):
        ok = False
    return doc if ok else _bad(path, set_aside)
