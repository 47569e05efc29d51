"""The ``fasjax`` command line: ``fasjax <command> [options]``.

Each command lives in ``fasjax/commands/<name>.py`` and offers ``add_arguments(parser)`` and
``run(args) -> int``; it only parses its arguments and calls the library. The options every
command shares (``--out``, ``--precision``, ``--fresh``, ``--quiet``, ``--dry-run``) come
from :func:`add_common_options`, so that they mean the same everywhere; ``--dry-run`` prints
the estimated cost of the spec and stops (:func:`announce`).

Errors: a user's mistake raises a :class:`fasjax.errors.FasjaxError` anywhere in the library;
the command line prints it as one line and exits with status 2. Any other exception is a bug
and keeps its traceback (exit status 1). ``KeyboardInterrupt`` exits with 130, keeping what
was finished.

Every command turns on JAX's persistent compilation cache before it compiles anything
(:mod:`fasjax._compile_cache`), in ``$XDG_CACHE_HOME/fasjax/jax`` (``~/.cache/fasjax/jax``)
unless ``JAX_COMPILATION_CACHE_DIR`` names another folder, so that a second run of the same
program loads it instead of compiling it again. ``--no-compilation-cache`` (after the
command) or ``FASJAX_COMPILATION_CACHE=0`` turns it off.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from .errors import FasjaxError

#: command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "reproduce": ("fasjax.commands.reproduce",
                  "reproduce the paper's Section 5 (Figs. 2-5, error table) and audit it"),
    "sweep": ("fasjax.commands.sweep", "Monte-Carlo robustness sweep from a TOML spec"),
    "tune": ("fasjax.commands.tune", "tune the controller's design by gradient descent"),
    "compare": ("fasjax.commands.compare",
                "compare the FAS controller with cascaded PID and ESO baselines"),
    "falsify": ("fasjax.commands.falsify",
                "search for worst-case disturbances by gradient ascent through the rollout"),
}


class _Parser(argparse.ArgumentParser):
    """An argument parser that reports a user's mistake in one line, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_common_options(parser: argparse.ArgumentParser, *, out_help: str,
                       precision_default: str | None = None, fresh: bool = True,
                       out_required: bool = True) -> None:
    """The options every command takes, named and meaning the same everywhere.

    ``--precision`` overrides the spec's ``precision`` (``precision_default`` names the
    command's default when it has no spec, for the help text).
    """
    parser.add_argument("--out", required=out_required, metavar="DIR", help=out_help)
    default = f" (default: {precision_default})" if precision_default else \
        " (default: the spec's precision)"
    parser.add_argument("--precision", choices=("float32", "float64"), default=None,
                        help="floating-point precision of the simulation" + default)
    if fresh:
        parser.add_argument("--fresh", action="store_true",
                            help="discard this command's earlier results in --out and start "
                                 "over (other files in the folder are kept)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the estimated work (trajectory-steps), peak memory and "
                             "time of the spec on this machine, and exit without running or "
                             "writing anything")


def announce(args: argparse.Namespace, estimate: Any) -> bool:
    """For ``--dry-run``: print a spec's :class:`fasjax._budget.Estimate` (one line on
    stdout) and return True, the command stopping there; else False. A spec that cannot run
    never gets here: its check refuses it, quoting the estimate."""
    if getattr(args, "dry_run", False):
        print(f"fasjax {args.command}: {estimate.summary()}")
        return True
    return False


def use_all_cpu_cores() -> None:
    """Give JAX's CPU backend one device per core (must run before JAX initialises),
    unless ``JAX_NUM_CPU_DEVICES`` already says how many."""
    if os.environ.get("JAX_NUM_CPU_DEVICES"):
        return
    if "jax" in sys.modules:
        import jax

        try:
            jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
        except RuntimeError:  # backend already initialised: keep what it has
            pass
        return
    os.environ.setdefault("JAX_NUM_CPU_DEVICES", str(os.cpu_count() or 1))


def add_cache_option(parser: argparse.ArgumentParser) -> None:
    """``--no-compilation-cache``, which every command takes."""
    parser.add_argument(
        "--no-compilation-cache", action="store_true",
        help="do not use JAX's persistent compilation cache (on by default, in "
             "$XDG_CACHE_HOME/fasjax/jax or ~/.cache/fasjax/jax, or JAX_COMPILATION_CACHE_DIR "
             "where set; FASJAX_COMPILATION_CACHE=0 also turns it off)")


def use_compilation_cache(args: argparse.Namespace) -> str | None:
    """Turn the persistent compilation cache on (or off, by the flag or the environment)
    before the command compiles anything; its folder, or None when off."""
    from ._compile_cache import enable_compilation_cache

    return enable_compilation_cache(
        enabled=False if getattr(args, "no_compilation_cache", False) else None)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="fasjax", description="Robust FAS control of a planar quadrotor, in JAX.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        add_cache_option(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fasjax`` script."""
    use_all_cpu_cores()
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from fasjax import __version__

        print(f"fasjax {__version__}")
        return 0
    if args.command is None:
        parser.print_help()
        return 2
    use_compilation_cache(args)
    try:
        return int(args._run(args) or 0)
    except FasjaxError as exc:
        if os.environ.get("FASJAX_DEBUG"):
            raise
        message = " ".join(str(exc).split())  # one line, whatever the message holds
        print(f"fasjax {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fasjax {args.command}: interrupted; finished work is kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
