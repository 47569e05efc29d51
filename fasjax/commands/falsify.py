"""``fasjax falsify SPEC.toml --out DIR``: worst-case disturbances for each controller and
property of the spec, found by gradient ascent through the rollout and, at the same budget,
by Monte Carlo, CMA-ES and a (1+1)-ES. The logic lives in :func:`fasjax.falsify.falsify`."""

from __future__ import annotations

import argparse
import shlex
import sys

from ..cli import add_common_options


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC.toml",
                        help="falsification spec (examples/falsify_paper.toml)")
    add_common_options(parser, out_help="output folder (created; a folder of the same spec "
                                        "resumes every search where it stopped)")
    parser.add_argument("--budget", type=int, metavar="N",
                        help="rollouts per search (overrides the spec's budget)")
    parser.add_argument("--seeds", type=int, nargs="+", metavar="S",
                        help="seeds (overrides the spec's seeds)")


def run(args: argparse.Namespace) -> int:
    from .._spec import enable_precision
    from ..cli import announce
    from ..falsify import falsify, load_spec
    from ..falsify._spec import estimate

    spec = load_spec(args.spec, overrides={"precision": args.precision,
                                           "budget": args.budget, "seeds": args.seeds})
    if announce(args, estimate(spec)):
        return 0
    enable_precision(spec["precision"])
    falsify(spec, args.out, fresh=args.fresh, quiet=args.quiet,
            command="fasjax " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    return 0
