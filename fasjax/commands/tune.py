"""``fasjax tune SPEC.toml --out DIR``: tune the F eigenvalues and eps by gradient descent.

Checkpoints every K iterations and resumes after being killed (same spec, same result);
writes tuned_gains.json (for ``fasjax reproduce --gains``, ``fasjax sweep`` and
``fj.load_gains``), history.csv, comparison.md and the plots. See ``docs/readme_tuning.md``.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", nargs="?", default=None,
                        help="tuning spec (TOML); default: the built-in defaults "
                             "(examples/tune_default.toml lists them)")
    parser.add_argument("--out", required=True, help="output directory (resumed if it holds "
                                                     "a checkpoint of the same spec)")
    parser.add_argument("--fresh", action="store_true",
                        help="discard a checkpoint in --out and start over")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--no-baseline", action="store_true",
                        help="skip the derivative-free baselines")
    parser.add_argument("--no-compare", action="store_true",
                        help="skip the comparison with the paper's gains")


def run(args: argparse.Namespace) -> int:
    from tuning import NonFiniteError, load_spec, tune

    spec = load_spec(args.spec)
    try:
        tune(spec, args.out, progress=not args.no_progress, fresh=args.fresh,
             baselines=not args.no_baseline, comparison=not args.no_compare,
             log=lambda s: print(s, flush=True))
    except NonFiniteError as exc:
        print(f"fasjax tune: {exc}", file=sys.stderr)
        return 1
    return 0
