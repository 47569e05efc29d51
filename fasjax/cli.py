"""The ``fasjax`` command line: ``fasjax <command> [options]``.

Each command lives in ``fasjax/commands/<name>.py`` and offers ``add_arguments(parser)`` and
``run(args) -> int``. A user's mistake ends with a one-line message and exit status 2, never
a traceback (set ``FASJAX_DEBUG=1`` to see the traceback anyway).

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
from typing import NoReturn

#: command name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "reproduce": ("fasjax.commands.reproduce",
                  "reproduce the paper's Section 5 (Figs. 2-5, error table) and audit it"),
    "sweep": ("fasjax.commands.sweep", "Monte-Carlo robustness sweep from a TOML spec"),
    "tune": ("fasjax.commands.tune", "tune the F eigenvalues and eps by gradient descent"),
    "compare": ("fasjax.commands.compare",
                "compare the FAS controller with cascaded PID and ESO baselines"),
}


class UsageError(Exception):
    """A mistake in the user's input: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """An argument parser that reports a user's mistake in one line, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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
    parser.add_argument("--x64", action="store_true", help="simulate in float64")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            p.set_defaults(_missing=name)
            continue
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
    if getattr(args, "_missing", None):
        print(f"fasjax: the '{args._missing}' command is not available in this build",
              file=sys.stderr)
        return 2
    if args.x64:
        import jax

        jax.config.update("jax_enable_x64", True)
    use_compilation_cache(args)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ValueError, TypeError, FileNotFoundError, PermissionError) as exc:
        if os.environ.get("FASJAX_DEBUG") or (
                isinstance(exc, TypeError | ValueError) and not _from_user_input(exc)):
            raise
        print(f"fasjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fasjax {args.command}: interrupted; finished work is kept", file=sys.stderr)
        return 130


def _from_user_input(exc: BaseException) -> bool:
    """Our own validation errors are user errors; anything raised deep inside JAX is a bug."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    filename = tb.tb_frame.f_code.co_filename if tb is not None else ""
    return "fasjax" in filename or "tuning" in filename or isinstance(exc, UsageError)


if __name__ == "__main__":
    sys.exit(main())
