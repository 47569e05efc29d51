"""How ``fasjax sweep`` runs a spec: in worker processes (one per core on a CPU host), in
this process on its local devices, or as one process of a ``jax.distributed`` job; then the
summary. The command line only parses its options into a :class:`Launch` and calls
:func:`launch`.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys

from .._spec import enable_precision
from ..errors import SpecError
from . import store, workers
from .budget import worker_bytes
from .spec import SweepSpec


@dataclasses.dataclass(frozen=True)
class Distributed:
    """A ``jax.distributed`` job: the coordinator ``HOST:PORT``, the number of processes and
    this process's index; all None with ``auto`` for the cluster's own detection (SLURM,
    Open MPI, ...)."""

    coordinator: str | None = None
    num_processes: int | None = None
    process_id: int | None = None
    auto: bool = False

    @property
    def requested(self) -> bool:
        return self.auto or any(v is not None for v in (self.coordinator, self.num_processes,
                                                        self.process_id))

    def start(self) -> None:
        """Join the job (before anything else touches JAX's backends)."""
        import jax

        given = [self.coordinator, self.num_processes, self.process_id]
        if self.auto and all(v is None for v in given):
            jax.distributed.initialize()
            return
        if any(v is None for v in given):
            raise SpecError("--coordinator, --num-processes and --process-id go together (or "
                            "use --distributed for automatic cluster detection)")
        assert self.num_processes is not None and self.process_id is not None
        if self.num_processes < 1 or not 0 <= self.process_id < self.num_processes:
            raise SpecError(f"--process-id must lie in 0..{self.num_processes - 1} and "
                            f"--num-processes >= 1, got {self.process_id} of "
                            f"{self.num_processes}")
        jax.distributed.initialize(coordinator_address=self.coordinator,
                                   num_processes=self.num_processes, process_id=self.process_id)


@dataclasses.dataclass(frozen=True)
class Launch:
    """How to run a sweep.

    Attributes:
        workers: local worker processes (None: automatic, one per core on a CPU host).
        devices: use only the first N local devices (implies one process).
        quiet: no progress bar. summary, figures: write them once complete.
        fresh: discard an earlier sweep's results in the folder first.
        distributed: a ``jax.distributed`` job, or None.
        worker: (index, count) when this process is a worker of a local parent.
        share: how a worker's share is cut: "chunks", or "blocks" when the sweep has fewer
            unfinished chunks than workers (see :func:`fasjax.sweep.run_sweep`).
    """

    workers: int | None = None
    devices: int | None = None
    quiet: bool = False
    summary: bool = True
    figures: bool = True
    fresh: bool = False
    distributed: Distributed = Distributed()
    worker: tuple[int, int] | None = None
    share: str = "chunks"


def launch(spec: SweepSpec, out: str | pathlib.Path, how: Launch) -> int:
    """Run (or resume) ``spec`` into ``out`` as ``how`` says; returns the exit status."""
    out = str(out)
    if how.fresh and how.worker is None:
        store.prepare(out, spec, fresh=True)  # discard the earlier results, once, here
    store.check_folder(out, spec)  # refuse another spec's folder before anything starts
    enable_precision(spec.precision)
    import jax

    from .runner import run_sweep

    devices = None
    if how.devices is not None:
        local = jax.local_devices()
        if not 1 <= how.devices <= len(local):
            raise SpecError(f"--devices must lie in 1..{len(local)}, got {how.devices}")
        devices = local[:how.devices]
    n_workers = worker_count(how, spec, out)
    if n_workers > 1:
        return _run_in_workers(spec, out, n_workers, how)
    place = how.worker or (None, None)
    progress_file = None if how.worker is None else workers.progress_path(out, how.worker[0])
    res = run_sweep(spec, out, devices=devices, progress=not how.quiet, summarize=how.summary,
                    figures=how.figures, process_index=place[0], process_count=place[1],
                    share=how.share if how.worker is not None else "chunks",
                    progress_file=progress_file)
    rec = res.record
    rate = rec["rollouts_per_s"]
    print(f"process {rec['process']}/{rec['processes']}: {len(res.computed)} chunk(s) computed, "
          f"{len(res.skipped)} already finished"
          + (f", {rate:.4g} trajectories/s" if rate and res.computed else ""), file=sys.stderr)
    if res.summary is not None:
        print(f"wrote {out}/summary.json, {out}/report.md and {out}/figures/")
    elif not res.complete and how.worker is None:  # (a worker's parent summarises)
        print(f"this process finished its share; once every process has finished, run "
              f"`fasjax sweep merge {out} [OTHER_HOSTS_FOLDERS ...]` (or `fasjax sweep "
              f"report {out}` on a shared file system)", file=sys.stderr)
    return 0


def worker_count(how: Launch, spec: SweepSpec, out: str) -> int:
    """How many local worker processes: 1 inside a worker, a jax.distributed process, with
    ``devices``, or on an accelerator (automatic); else ``workers``, capped at the blocks of
    ``out`` still to compute (a finished sweep is only summarised, in this process)."""
    if how.worker is not None or how.distributed.requested:
        return 1
    if how.workers is None:
        if how.devices is not None:
            return 1
        n = workers.automatic_workers(worker_bytes(spec.data))
    else:
        if how.workers > 1 and how.devices is not None:
            raise SpecError("--devices applies to a sweep in this process: use it with "
                            "--workers 1")
        n = how.workers
    if n <= 1:
        return 1
    return max(1, min(n, workers.unfinished_blocks(out, spec)))


def _run_in_workers(spec: SweepSpec, out: str, n_workers: int, how: Launch) -> int:
    from .runner import assemble_blocks
    from .summary import write_summary

    # fewer chunks than workers: the workers share the chunks' blocks instead
    share = "blocks" if workers.unfinished_count(out, spec) < n_workers else "chunks"
    try:
        run = workers.run_in_workers(spec, out, n_workers, progress=not how.quiet,
                                     x64=spec.precision == "float64", share=share)
    except workers.WorkerError as exc:
        print(f"fasjax sweep: error: {exc}", file=sys.stderr)
        return 1
    assembled = assemble_blocks(out, spec)
    rate = run["rollouts_per_s"]
    print(f"{n_workers} worker processes: {len(run['computed']) + len(assembled)} chunk(s) "
          "computed" + (" (their blocks shared out)" if share == "blocks" else "")
          + (f", {rate:.4g} trajectories/s" if rate and run["rollouts"] else ""),
          file=sys.stderr)
    if len(store.finished_chunks(out, spec)) != spec.n_chunks:
        print(f"fasjax sweep: error: the workers ended but chunks of {out} are missing; run "
              "the command again to resume", file=sys.stderr)
        return 1
    if how.summary:
        write_summary(out, spec, figures=how.figures)
        print(f"wrote {out}/summary.json, {out}/report.md and {out}/figures/")
    return 0


def report(out: str | pathlib.Path, others: tuple[str, ...] = (), *,
           figures: bool = True) -> None:
    """Merge other hosts' folders into ``out`` (if any), then write its summary."""
    from .summary import write_summary

    spec = store.stored_spec(out)
    if others:
        copied = store.merge_folders(out, others)
        print(f"merged {copied} chunk file(s) into {out}", file=sys.stderr)
    enable_precision(spec.precision)
    write_summary(out, spec, figures=figures)
    print(f"wrote {out}/summary.json, {out}/report.md and {out}/figures/")
