"""The results folder of a sweep: its spec, one ``.npz`` per finished chunk, run records.

Layout of ``DIR``::

    spec.toml                the spec as written (when it came from a file)
    spec.json                the normalised spec and its SHA-256 (identifies the results)
    chunks/chunk-NNNNNN.npz  per-trajectory metrics of every controller, and the draws
    chunks/blocks/*.npz      blocks of unfinished chunks computed apart (local workers
                             sharing a sweep of fewer chunks than workers), until assembled
    runs/process-P-of-N.json what each process computed, on which devices, how fast
    runs/progress-worker-I.json  the trajectory-steps local worker I has computed
    summary.json, report.md, figures/   written once every chunk is there

Every file is written atomically (temporary name, fsync, rename), so a kill at any instant
leaves either no chunk file or a complete one. A chunk file counts as finished only if it
reads back completely (``allow_pickle=False``; zip CRCs checked) with the SHA-256 of its
contents, this spec's hash, its own index and every expected array; anything else is set
aside (``*.bad``) and computed again.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from .._folder import (
    ResultsFolder,
    make_folder,
    quarantine,
    read_npz,
    read_record,
    write_npz,
)
from .._io import atomic_write_bytes, atomic_write_json
from .._metrics import metric_names
from .._spec import differences
from ..errors import InputFileError, ResultsFolderError, SpecError
from .spec import SweepSpec

CHUNK_DIGITS = 6


def chunk_path(out: str | os.PathLike, index: int) -> pathlib.Path:
    return pathlib.Path(out) / "chunks" / f"chunk-{index:0{CHUNK_DIGITS}d}.npz"


def metric_key(controller: int, metric: str) -> str:
    """The array name of a metric of the ``controller``-th controller in a chunk file."""
    return f"c{controller}__{metric}"


def expected_metrics(spec: SweepSpec) -> tuple[str, ...]:
    return metric_names(spec.diagnostics)


#: everything a sweep writes into its folder (what ``--fresh`` removes)
OUTPUTS: tuple[str, ...] = ("chunks", "runs", "summary.json", "report.md", "figures")


def results_folder(out: str | os.PathLike, spec: SweepSpec) -> ResultsFolder:
    """The sweep's results folder ``out`` for ``spec`` (a :class:`fasjax._folder.ResultsFolder`)."""
    return ResultsFolder(pathlib.Path(out), "sweep", spec.data, OUTPUTS, spec.text)


def check_folder(out: str | os.PathLike, spec: SweepSpec) -> bool:
    """Raise unless ``out`` is absent, empty, or holds this very spec's results; returns
    whether it holds results of this spec already (a resume)."""
    return results_folder(out, spec).inspect()


def prepare(out: str | os.PathLike, spec: SweepSpec, fresh: bool = False) -> bool:
    """Create (or check, for a resume) the results folder; returns True for a resume.
    ``fresh`` discards an earlier sweep's results in ``out`` first."""
    resume = results_folder(out, spec).claim(fresh)
    make_folder(pathlib.Path(out) / "chunks", "chunk folder")
    return resume


def stored_spec(out: str | os.PathLike) -> SweepSpec:
    """The spec a results folder was made with (from its ``spec.json``)."""
    folder = pathlib.Path(out)
    if not folder.is_dir():
        raise InputFileError(f"{str(out)!r} is not a results folder")
    record = read_record(folder)
    if record is None:
        raise InputFileError(f"{str(out)!r} holds no sweep results (no spec.json)")
    if record.command != "sweep":
        raise ResultsFolderError(f"{str(out)!r} holds the results of `fasjax "
                                 f"{record.command}`, not of a sweep")
    text = (folder / "spec.toml").read_text(encoding="utf-8") \
        if (folder / "spec.toml").exists() else None
    spec = SweepSpec.from_data(record.spec, text=text)
    if spec.hash != record.hash:
        raise SpecError(f"{folder / 'spec.json'}: the stored hash does not match the stored "
                        "spec")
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
    write_npz(chunk_path(out, index), arrays)


def read_chunk(out: str | os.PathLike, spec: SweepSpec, index: int, *,
               set_aside: bool = True) -> dict[str, np.ndarray] | None:
    """The arrays of chunk ``index`` if its file is complete and belongs to ``spec``; a bad
    file is renamed ``*.bad`` (if ``set_aside``) so that it is computed again."""
    path = chunk_path(out, index)
    bad = _set_aside if set_aside else (lambda p: None)
    arrays = read_npz(path, set_aside=set_aside)
    if arrays is None:
        return None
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
    """Move a foreign chunk file out of the way (kept for inspection as ``*.bad``)."""
    quarantine(path)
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
        raise ResultsFolderError(
            f"{str(out)!r}: {len(missing)} of {spec.n_chunks} chunks are not finished ({head}); "
            "run the sweep again to resume, or merge the other hosts' folders with `fasjax "
            "sweep merge`")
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
            diff = "; ".join(differences(other_spec.data, spec.data))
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
