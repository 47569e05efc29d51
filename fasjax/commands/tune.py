"""``fasjax tune [SPEC.toml] --out DIR``: tune the controller's design by gradient descent.

Checkpoints every K iterations and resumes after being killed (same spec, same result);
writes tuned_gains.json (for ``fasjax reproduce --gains``, ``fasjax sweep`` and
``fj.load_gains``), history.csv, comparison.md and the plots. The logic lives in
:func:`tuning.tune`.
"""

from __future__ import annotations

import argparse
import sys

from ..cli import add_common_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", nargs="?", default=None, metavar="SPEC.toml",
                        help="tuning spec (TOML); default: the built-in defaults "
                             "(examples/tune_default.toml lists them)")
    add_common_options(parser, out_help="output folder (a folder of the same spec resumes "
                                        "from its checkpoint)",
                       precision_default="the spec's [simulation] precision, float32")
    parser.add_argument("--no-baseline", action="store_true",
                        help="skip the derivative-free baselines")
    parser.add_argument("--no-compare", action="store_true",
                        help="skip the comparison with the paper's gains")


def run(args: argparse.Namespace) -> int:
    import tuning
    from fasjax._spec import enable_precision
    from tuning.spec import estimate

    from ..cli import announce

    spec = tuning.load_spec(args.spec, overrides={"simulation.precision": args.precision})
    if announce(args, estimate(spec)):
        return 0
    enable_precision(spec.simulation.precision)
    try:
        tuning.tune(spec, args.out, progress=not args.quiet, fresh=args.fresh,
                    baselines=not args.no_baseline, comparison=not args.no_compare,
                    log=lambda s: print(s, flush=True))
    except tuning.NonFiniteError as exc:
        print(f"fasjax tune: {exc}", file=sys.stderr)
        return 1
    return 0
