"""The results folder of a sweep: its spec, one ``.npz`` per finished chunk, run records.

Layout of ``DIR``::

    spec.toml                the spec as written (when it came from a file)
    spec.json                the normalised spec and its SHA-256 (identifies the results)
    chunks/chunk-NNNNNN.npz  per-trajectory metrics of every controller, and the draws
    runs/process-P-of-N.json what each process computed, on which devices, how fast
    summary.json, report.md, figures/   written once every chunk is there

Every file is written atomically (temporary name, fsync, rename), so a kill at any instant
leaves either no chunk file or a complete one. A chunk file counts as finished only if it
reads back completely (``allow_pickle=False``; zip CRCs checked) with this spec's hash, its
own index and every expected array; anything else is set aside and computed again.
"""

from __future__ import annotations

import json
import os
import pathlib
import zipfile
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from .._io import atomic_write_bytes, atomic_write_json, atomic_write_npz, atomic_write_text
from .._metrics import metric_names
from .spec import SpecError, SweepSpec

RESULTS_FORMAT = "fasjax-sweep-results/1"
CHUNK_DIGITS = 6


def chunk_path(out: str | os.PathLike, index: int) -> pathlib.Path:
    return pathlib.Path(out) / "chunks" / f"chunk-{index:0{CHUNK_DIGITS}d}.npz"


def metric_key(controller: int, metric: str) -> str:
    """The array name of a metric of the ``controller``-th controller in a chunk file."""
    return f"c{controller}__{metric}"


def expected_metrics(spec: SweepSpec) -> tuple[str, ...]:
    return metric_names(spec.diagnostics)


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


def spec_differences(old: Mapping, new: Mapping, limit: int = 4) -> list[str]:
    """``key: old -> new`` for the first settings that differ between two normalised specs."""
    a, b = _flat(old), _flat(new)
    diffs = []
    for key in sorted(set(a) | set(b)):
        if a.get(key, "<absent>") != b.get(key, "<absent>"):
            diffs.append(f"{key}: {a.get(key, '<absent>')!r} -> {b.get(key, '<absent>')!r}")
    return diffs[:limit] + ([f"... ({len(diffs) - limit} more)"] if len(diffs) > limit else [])


def _is_ours(name: str) -> bool:
    """Temporary files of our atomic writes (``.NAME.XXXX.tmp``) do not make a folder used."""
    return name.startswith(".") and name.endswith(".tmp")


def check_folder(out: str | os.PathLike, spec: SweepSpec) -> bool:
    """Raise unless ``out`` is absent, empty, or holds this very spec's results; returns
    whether it holds results of this spec already (a resume)."""
    out = pathlib.Path(out)
    if out.exists() and not out.is_dir():
        raise SpecError(f"--out {str(out)!r} is a file, not a folder")
    meta = out / "spec.json"
    if not meta.exists():
        used = [p.name for p in out.iterdir() if not _is_ours(p.name)] if out.exists() else []
        if not used:
            return False
        if "spec.json" not in used:  # (it may have appeared meanwhile: another process)
            raise SpecError(f"--out {str(out)!r} is not empty and holds no sweep (no "
                            f"spec.json; found {', '.join(sorted(used)[:3])}); choose an "
                            "empty or new folder")
    try:
        stored = json.loads(meta.read_text(encoding="utf-8"))
        stored_hash, stored_spec = stored["hash"], stored["spec"]
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError):
        raise SpecError(f"{meta} is not a fasjax sweep record; choose another --out "
                        "folder") from None
    if stored_hash != spec.hash:
        diff = "; ".join(spec_differences(stored_spec, spec.data))
        raise SpecError(
            f"--out {str(out)!r} holds the results of another sweep spec (stored "
            f"{stored_hash[:12]}, this spec {spec.hash[:12]}; {diff}). Resuming needs the "
            "same spec: use another --out folder, or delete this one to start afresh")
    return True


def prepare(out: str | os.PathLike, spec: SweepSpec) -> bool:
    """Create (or check, for a resume) the results folder; returns True for a resume."""
    out = pathlib.Path(out)
    resume = check_folder(out, spec)
    if not resume:  # spec.json first: processes starting together must find it first
        atomic_write_json(out / "spec.json", {"format": RESULTS_FORMAT, "hash": spec.hash,
                                              "spec": spec.data})
        if spec.text is not None:
            atomic_write_text(out / "spec.toml", spec.text)
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    return resume


def stored_spec(out: str | os.PathLike) -> SweepSpec:
    """The spec a results folder was made with (from its ``spec.json``)."""
    meta = pathlib.Path(out) / "spec.json"
    if not meta.exists():
        raise FileNotFoundError(f"{str(out)!r} holds no sweep results (no spec.json)")
    doc = json.loads(meta.read_text(encoding="utf-8"))
    text = (meta.parent / "spec.toml").read_text(encoding="utf-8") \
        if (meta.parent / "spec.toml").exists() else None
    spec = SweepSpec.from_data(doc["spec"], text=text)
    if spec.hash != doc.get("hash"):
        raise SpecError(f"{meta}: the stored hash does not match the stored spec")
    return spec


def write_chunk(out: str | os.PathLike, spec: SweepSpec, index: int,
                metrics: list[dict[str, np.ndarray]], params: Mapping[str, np.ndarray]) -> None:
    """Write chunk ``index`` atomically: metrics per controller, draws, and identity."""
    info = spec.chunk(index)
    arrays: dict[str, np.ndarray] = {
        "spec_hash": np.asarray(spec.hash), "chunk": np.asarray(index, np.int64),
        "cell": np.asarray(info.cell, np.int64), "start": np.asarray(info.start, np.int64),
        "count": np.asarray(info.count, np.int64)}
    for i, m in enumerate(metrics):
        for name in expected_metrics(spec):
            arrays[metric_key(i, name)] = np.asarray(m[name])
    for name, value in params.items():
        arrays[f"param__{name}"] = np.asarray(value)
    atomic_write_npz(chunk_path(out, index), arrays)


def read_chunk(out: str | os.PathLike, spec: SweepSpec, index: int, *,
               set_aside: bool = True) -> dict[str, np.ndarray] | None:
    """The arrays of chunk ``index`` if its file is complete and belongs to ``spec``; a bad
    file is renamed ``*.bad`` (if ``set_aside``) so that it is computed again."""
    path = chunk_path(out, index)
    bad = _set_aside if set_aside else (lambda p: None)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        return None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError):
        return bad(path)
    info = spec.chunk(index)
    try:
        ok = (str(arrays["spec_hash"]) == spec.hash and int(arrays["chunk"]) == index
              and int(arrays["count"]) == info.count)
        ok = ok and all(arrays[metric_key(i, m)].shape == (info.count,)
                        for i in range(len(spec.controllers)) for m in expected_metrics(spec))
    except (KeyError, TypeError, ValueError):
        ok = False
    return arrays if ok else bad(path)


def _set_aside(path: pathlib.Path) -> None:
    """Move an unreadable or foreign chunk file out of the way (kept for inspection)."""
    try:
        os.replace(path, path.with_suffix(".bad"))
    except FileNotFoundError:
        pass
    return None


def clean_temporaries(out: str | os.PathLike, indices: Iterable[int]) -> int:
    """Delete left-over temporary files of the given chunks (a kill mid-write); other
    processes' chunks are not touched. Returns how many were removed."""
    folder = pathlib.Path(out) / "chunks"
    wanted = {chunk_path(out, i).name for i in indices}
    removed = 0
    for p in folder.glob(".chunk-*.tmp"):
        stem = p.name[1:].rsplit(".", 2)[0]  # ".chunk-000001.npz.abcd.tmp" -> "chunk-000001.npz"
        if stem in wanted:
            p.unlink(missing_ok=True)
            removed += 1
    return removed


def finished_chunks(out: str | os.PathLike, spec: SweepSpec,
                    indices: Iterable[int] | None = None) -> set[int]:
    """The chunks whose files are complete (each file read back and checked)."""
    indices = range(spec.n_chunks) if indices is None else indices
    return {i for i in indices if chunk_path(out, i).exists() and read_chunk(out, spec, i)
            is not None}


def load_results(out: str | os.PathLike, spec: SweepSpec | None = None, *,
                 metrics: Iterable[str] | None = None, params: bool = True) -> dict[str, Any]:
    """Every trajectory's metrics, in sweep order.

    Returns ``{"cell": (N,), "index": (N,), "metrics": {label: {metric: (N,)}},
    "params": {name: (N, ...)}}`` with N = cells x samples (only the ``metrics`` named, and
    no draws unless ``params``: memory for the summary of a large sweep). Raises
    ``ValueError`` naming the missing chunks if the sweep is not complete.
    """
    spec = stored_spec(out) if spec is None else spec
    names = expected_metrics(spec) if metrics is None else \
        tuple(m for m in expected_metrics(spec) if m in set(metrics))
    chunks, missing = [], []
    for i in range(spec.n_chunks):
        arrays = read_chunk(out, spec, i)
        if arrays is not None:
            arrays = {k: v for k, v in arrays.items()
                      if (params or not k.startswith("param__")) and
                      (not k.startswith("c") or "__" not in k or k.split("__", 1)[1] in names)}
        (missing.append(i) if arrays is None else chunks.append(arrays))
    if missing:
        head = ", ".join(map(str, missing[:8])) + (" ..." if len(missing) > 8 else "")
        raise ValueError(f"{str(out)!r}: {len(missing)} of {spec.n_chunks} chunks are not "
                         f"finished ({head}); run the sweep again to resume, or merge the "
                         "other hosts' folders with `fasjax sweep merge`")
    labels = [c["label"] for c in spec.controllers]
    cat = lambda key: np.concatenate([c[key] for c in chunks])  # noqa: E731
    res: dict[str, Any] = {
        "cell": np.concatenate([np.full(int(c["count"]), int(c["cell"])) for c in chunks]),
        "index": np.concatenate([int(c["start"]) + np.arange(int(c["count"]))
                                 for c in chunks]),
        "metrics": {lab: {m: cat(metric_key(i, m)) for m in names}
                    for i, lab in enumerate(labels)},
        "params": {k[len("param__"):]: cat(k) for k in chunks[0] if k.startswith("param__")},
    }
    return res


def merge_folders(out: str | os.PathLike, others: Iterable[str | os.PathLike]) -> int:
    """Copy the finished chunks of other hosts' folders (same spec) into ``out``; returns
    how many were copied. Each file is checked before it is copied, atomically."""
    spec = stored_spec(out)
    copied = 0
    for other in others:
        other_spec = stored_spec(other)
        if other_spec.hash != spec.hash:
            diff = "; ".join(spec_differences(other_spec.data, spec.data))
            raise SpecError(f"{str(other)!r} holds another sweep spec than {str(out)!r} "
                            f"({diff}); only folders of the same spec can be merged")
        for i in range(spec.n_chunks):
            theirs = read_chunk(other, spec, i, set_aside=False)
            if theirs is not None and read_chunk(out, spec, i) is None:
                atomic_write_bytes(chunk_path(out, i), chunk_path(other, i).read_bytes())
                copied += 1
    return copied


def run_record_path(out: str | os.PathLike, process: int, n_processes: int) -> pathlib.Path:
    """Where process ``process`` of ``n_processes`` records its run (JSON)."""
    return pathlib.Path(out) / "runs" / f"process-{process:04d}-of-{n_processes:04d}.json"


def write_run_record(out: str | os.PathLike, process: int, n_processes: int,
                     record: Mapping[str, Any]) -> None:
    atomic_write_json(run_record_path(out, process, n_processes), record)
