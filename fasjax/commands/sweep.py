"""``fasjax sweep``: Monte-Carlo robustness sweeps from a TOML spec.

    fasjax sweep SPEC.toml --out DIR        run, or resume, a sweep
    fasjax sweep resume DIR                 resume with the spec stored in DIR
    fasjax sweep merge DIR [OTHER_DIR ...]  join other hosts' folders, then summarise
    fasjax sweep report DIR                 write summary.json, report.md, figures again

Several hosts: start the same command on every host with ``--coordinator HOST:PORT
--num-processes N --process-id I`` (or the variables FASJAX_COORDINATOR,
FASJAX_NUM_PROCESSES, FASJAX_PROCESS_ID; or ``--distributed`` for the cluster detection of
``jax.distributed.initialize``). Process I computes the chunks i with i % N == I.

On a CPU-only host the sweep runs in one worker process per core (``--workers auto``, the
default; see :mod:`fasjax.sweep.workers` for why), each with one JAX device; ``--workers 1``
runs it in this process on all local devices.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from fasjax._spec import enable_precision
from fasjax.cli import add_common_options
from fasjax.errors import SpecError as UsageError

ACTIONS = ("merge", "report", "resume")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC.toml | merge | report | resume",
                        help="the sweep spec to run, or an action on a results folder")
    parser.add_argument("folders", nargs="*", metavar="DIR",
                        help="results folder(s) of merge / report / resume")
    add_common_options(parser, out_help="results folder (created, or resumed; needed to run "
                                        "a spec)", out_required=False)
    parser.add_argument("--no-summary", action="store_true",
                        help="do not write summary.json, report.md and figures at the end")
    parser.add_argument("--no-figures", action="store_true",
                        help="write summary.json and report.md but no figures")
    parser.add_argument("--devices", type=int, metavar="N",
                        help="use only the first N local devices (default: all); implies "
                             "--workers 1")
    parser.add_argument("--workers", default="auto", metavar="N|auto",
                        help="local worker processes, each with one JAX CPU device pinned to "
                             "its own core (default auto: one per core on a CPU-only host, "
                             "else 1; 1 runs in this process on all local devices)")
    dist = parser.add_argument_group("several processes or hosts (jax.distributed)")
    dist.add_argument("--coordinator", metavar="HOST:PORT",
                      help="address of process 0 (env FASJAX_COORDINATOR)")
    dist.add_argument("--num-processes", type=int, metavar="N",
                      help="number of processes (env FASJAX_NUM_PROCESSES)")
    dist.add_argument("--process-id", type=int, metavar="I",
                      help="this process, 0..N-1 (env FASJAX_PROCESS_ID)")
    dist.add_argument("--distributed", action="store_true",
                      help="call jax.distributed.initialize() with its own cluster detection "
                           "(SLURM, Open MPI, ...)")


def _env_int(name: str) -> int | None:
    value = os.environ.get(name)
    if value in (None, ""):
        return None
    try:
        return int(value)
    except ValueError:
        raise UsageError(f"{name} must be an integer, got {value!r}") from None


def _from_environment(args: Any) -> None:
    """Fill the distributed options the command line left out from FASJAX_* variables."""
    if args.coordinator is None:
        args.coordinator = os.environ.get("FASJAX_COORDINATOR") or None
    if args.num_processes is None:
        args.num_processes = _env_int("FASJAX_NUM_PROCESSES")
    if args.process_id is None:
        args.process_id = _env_int("FASJAX_PROCESS_ID")


def run(args: Any) -> int:
    from fasjax import sweep
    from fasjax.sweep import workers

    args.worker = workers.worker_place()  # a worker: pinned before JAX starts its backend
    args.workers = workers.parse_workers(args.workers)
    _from_environment(args)
    if args.spec in ACTIONS:
        if not args.folders:
            raise UsageError(f"`fasjax sweep {args.spec}` needs a results folder DIR")
        if args.spec == "resume":
            if len(args.folders) != 1:
                raise UsageError("`fasjax sweep resume DIR` takes one folder")
            if _distributed_requested(args):
                _start_distributed(args)
            spec = sweep.stored_spec(args.folders[0])
            if args.precision not in (None, spec.precision):
                raise UsageError(f"the sweep in {args.folders[0]!r} runs in {spec.precision}; "
                                 f"--precision {args.precision} would make it another sweep")
            return _run(spec, args.folders[0], args)
        if args.spec == "report" and len(args.folders) != 1:
            raise UsageError("`fasjax sweep report DIR` takes one folder")
        out, others = args.folders[0], args.folders[1:]
        spec = sweep.stored_spec(out)
        copied = sweep.merge_folders(out, others) if others else 0
        if others:
            print(f"merged {copied} chunk file(s) into {out}", file=sys.stderr)
        enable_precision(spec.precision)
        sweep.write_summary(out, spec, figures=not args.no_figures)
        print(f"wrote {out}/summary.json, {out}/report.md and {out}/figures/")
        return 0
    if args.folders:
        raise UsageError(f"unexpected argument(s) {' '.join(args.folders)}; the results "
                         "folder is given with --out DIR")
    if not args.out:
        raise UsageError("--out DIR is required: the folder for the results")
    if _distributed_requested(args):
        _start_distributed(args)  # before the spec is read: that already touches JAX
    spec = sweep.load_spec(args.spec, overrides={"precision": args.precision})
    return _run(spec, args.out, args)


def _run(spec: Any, out: str, args: Any) -> int:
    from fasjax.sweep import store

    if args.fresh and args.worker is None:
        store.prepare(out, spec, fresh=True)  # discard the earlier results, once, here
    store.check_folder(out, spec)  # refuse another spec's folder before anything starts
    enable_precision(spec.precision)
    import jax

    from fasjax.sweep import run_sweep

    devices = None
    if args.devices is not None:
        local = jax.local_devices()
        if not 1 <= args.devices <= len(local):
            raise UsageError(f"--devices must lie in 1..{len(local)}, got {args.devices}")
        devices = local[:args.devices]
    n_workers = _workers(args, spec, out)
    if n_workers > 1:
        return _run_in_workers(spec, out, n_workers, args)
    place = args.worker or (None, None)
    res = run_sweep(spec, out, devices=devices, progress=not args.quiet,
                    summarize=not args.no_summary, figures=not args.no_figures,
                    process_index=place[0], process_count=place[1])
    rec = res.record
    rate = rec["rollouts_per_s"]
    print(f"process {rec['process']}/{rec['processes']}: {len(res.computed)} chunk(s) computed, "
          f"{len(res.skipped)} already finished"
          + (f", {rate:.4g} trajectories/s" if rate and res.computed else ""), file=sys.stderr)
    if res.summary is not None:
        print(f"wrote {out}/summary.json, {out}/report.md and {out}/figures/")
    elif not res.complete and args.worker is None:  # (a worker's parent summarises)
        print(f"this process finished its share; once every process has finished, run "
              f"`fasjax sweep merge {out} [OTHER_HOSTS_FOLDERS ...]` (or `fasjax sweep "
              f"report {out}` on a shared file system)", file=sys.stderr)
    return 0


def _workers(args: Any, spec: Any, out: str) -> int:
    """How many local worker processes: 1 inside a worker, a jax.distributed process, with
    --devices, or on an accelerator (``auto``); else --workers, capped at the chunks of
    ``out`` still to compute (a finished sweep is only summarised, in this process)."""
    from fasjax.sweep import workers

    if args.worker is not None or _distributed_requested(args):
        return 1
    if args.workers is None:
        if args.devices is not None:
            return 1
        n = workers.automatic_workers()
    else:
        if args.workers > 1 and args.devices is not None:
            raise UsageError("--devices applies to a sweep in this process: use it with "
                             "--workers 1")
        n = args.workers
    if n <= 1:
        return 1
    return max(1, min(n, workers.unfinished_count(out, spec)))


def _run_in_workers(spec: Any, out: str, n_workers: int, args: Any) -> int:

    from fasjax.sweep import workers, write_summary
    from fasjax.sweep.store import finished_chunks

    try:
        run = workers.run_in_workers(spec, out, n_workers, progress=not args.quiet,
                                     x64=spec.precision == "float64")
    except workers.WorkerError as exc:
        print(f"fasjax sweep: error: {exc}", file=sys.stderr)
        return 1
    rate = run["rollouts_per_s"]
    print(f"{n_workers} worker processes: {len(run['computed'])} chunk(s) computed"
          + (f", {rate:.4g} trajectories/s" if rate and run["computed"] else ""),
          file=sys.stderr)
    if len(finished_chunks(out, spec)) != spec.n_chunks:
        print(f"fasjax sweep: error: the workers ended but chunks of {out} are missing; run "
              "the command again to resume", file=sys.stderr)
        return 1
    if not args.no_summary:
        write_summary(out, spec, figures=not args.no_figures)
        print(f"wrote {out}/summary.json, {out}/report.md and {out}/figures/")
    return 0


def _distributed_requested(args: Any) -> bool:
    return args.distributed or any(
        v is not None for v in (args.coordinator, args.num_processes, args.process_id))


def _start_distributed(args: Any) -> None:
    given = [args.coordinator, args.num_processes, args.process_id]
    import jax

    if args.distributed and all(v is None for v in given):
        jax.distributed.initialize()
        return
    if any(v is None for v in given):
        raise UsageError("--coordinator, --num-processes and --process-id go together "
                         "(or use --distributed for automatic cluster detection)")
    if args.num_processes < 1 or not 0 <= args.process_id < args.num_processes:
        raise UsageError(f"--process-id must lie in 0..{args.num_processes - 1} and "
                         f"--num-processes >= 1, got {args.process_id} of {args.num_processes}")
    jax.distributed.initialize(coordinator_address=args.coordinator,
                               num_processes=args.num_processes, process_id=args.process_id)
