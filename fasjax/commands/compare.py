"""``fasjax compare [SPEC.toml] --out DIR``: the FAS controller against the baselines on the
same plant, scenarios and metrics (the paper's scenario and a seeded Monte-Carlo batch).

The settings are those of :mod:`fasjax.compare` (``examples/compare.toml`` lists them); the
options below override the spec. The logic lives in :func:`fasjax.compare.run_compare`.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from ..cli import add_common_options

#: option destination -> (spec key, the option's name in messages)
_OPTIONS = {"controllers": ("controllers", "--controllers"),
            "paper_gains": ("gains", "--paper-gains"),
            "t_final": ("t_final", "--t-final"), "dt": ("dt", "--dt"),
            "precision": ("precision", "--precision"), "batch": ("batch.n", "--batch"),
            "batch_t_final": ("batch.t_final", "--batch-t-final"),
            "seed": ("batch.seed", "--seed")}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..compare import DEFAULT_CONTROLLERS

    parser.add_argument("spec", nargs="?", default=None, metavar="SPEC.toml",
                        help="comparison spec (TOML); default: the built-in settings "
                             "(examples/compare.toml lists them)")
    add_common_options(parser, out_help="output folder (created; a folder of the same spec "
                                        "resumes, reusing every finished part)",
                       precision_default="float32")
    parser.add_argument("--controllers", metavar="A,B,...",
                        help="comma-separated registered controller names (default: "
                             f"{','.join(DEFAULT_CONTROLLERS)})")
    parser.add_argument("--paper-gains", choices=("printed", "stated"),
                        help="the paper's gain set the FAS design (and the matched "
                             "baselines) use (default: printed)")
    parser.add_argument("--t-final", type=float, metavar="S",
                        help="paper-scenario horizon in s (default 20)")
    parser.add_argument("--dt", type=float, metavar="S", help="RK4 step in s (default 1e-3)")
    parser.add_argument("--batch", type=int, metavar="N",
                        help="Monte-Carlo trajectories (default 64)")
    parser.add_argument("--batch-t-final", type=float, metavar="S",
                        help="Monte-Carlo horizon in s (default 10)")
    parser.add_argument("--seed", type=int, help="Monte-Carlo seed (default 0)")


def run(args: argparse.Namespace) -> int:
    from .._spec import enable_precision
    from ..cli import announce
    from ..compare import load_spec, run_compare
    from ..compare._spec import estimate

    overrides, names = {}, {}
    for dest, (key, flag) in _OPTIONS.items():
        value = getattr(args, dest)
        if value is None:  # not given: the spec's value, named as the spec names it
            continue
        if dest == "controllers":
            value = [c.strip() for c in value.split(",") if c.strip()]
        overrides[key], names[key] = value, flag
    spec = load_spec(args.spec, overrides=overrides, names=names)
    if announce(args, estimate(spec)):
        return 0
    enable_precision(spec["precision"])
    run_compare(spec, args.out, fresh=args.fresh, quiet=args.quiet,
                command="fasjax " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    return 0
