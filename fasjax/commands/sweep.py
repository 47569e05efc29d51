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
from typing import Any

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
    from fasjax.cli import announce
    from fasjax.sweep.budget import estimate
    from fasjax.sweep.launch import Distributed, Launch, launch, report
    from fasjax.sweep.workers import parse_workers, worker_place, worker_share

    worker = worker_place()  # a worker: pinned before JAX starts its backend
    _from_environment(args)
    how = Launch(workers=parse_workers(args.workers), devices=args.devices, quiet=args.quiet,
                 summary=not args.no_summary, figures=not args.no_figures, fresh=args.fresh,
                 distributed=Distributed(args.coordinator, args.num_processes,
                                         args.process_id, args.distributed), worker=worker,
                 share=worker_share() if worker is not None else "chunks")
    if args.spec in ACTIONS:
        if not args.folders:
            raise UsageError(f"`fasjax sweep {args.spec}` needs a results folder DIR")
        if args.spec == "resume":
            if len(args.folders) != 1:
                raise UsageError("`fasjax sweep resume DIR` takes one folder")
            if how.distributed.requested and not args.dry_run:
                how.distributed.start()
            spec = sweep.stored_spec(args.folders[0])
            if announce(args, estimate(spec.data)):
                return 0
            if args.precision not in (None, spec.precision):
                raise UsageError(f"the sweep in {args.folders[0]!r} runs in {spec.precision}; "
                                 f"--precision {args.precision} would make it another sweep")
            return launch(spec, args.folders[0], how)
        if args.spec == "report" and len(args.folders) != 1:
            raise UsageError("`fasjax sweep report DIR` takes one folder")
        if args.dry_run:  # no simulation: the estimate is the stored spec's
            announce(args, estimate(sweep.stored_spec(args.folders[0]).data))
            return 0
        report(args.folders[0], tuple(args.folders[1:]), figures=not args.no_figures)
        return 0
    if args.folders:
        raise UsageError(f"unexpected argument(s) {' '.join(args.folders)}; the results "
                         "folder is given with --out DIR")
    if not args.out:
        raise UsageError("--out DIR is required: the folder for the results")
    if how.distributed.requested and not args.dry_run:
        how.distributed.start()  # before the spec is read: that already touches JAX
    spec = sweep.load_spec(args.spec, overrides={"precision": args.precision})
    if announce(args, estimate(spec.data)):
        return 0
    return launch(spec, args.out, how)
