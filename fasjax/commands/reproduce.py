"""``fasjax reproduce [SPEC.toml] --out DIR``: the paper's Section 5 (Figs. 2-5, the error
table, a sensitivity table) with every unstated choice explicit, and ``--audit``: the notes on
the paper's mathematics, measured.

The settings are :class:`fasjax.reproduce.ReproduceSettings`: a spec file may set any of them
(``examples/reproduce_paper.toml`` lists them with their defaults) and the options below
override it. The logic lives in :mod:`fasjax.reproduce`; this module only maps options to
settings.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from ..cli import add_common_options
from ..reproduce._settings import INITIAL_STATES, JUSTIFICATIONS, ReproduceSettings

_DEFAULTS = ReproduceSettings()
#: option destination -> setting name (options left out keep the spec's value)
_SETTINGS = {"t_final": "t_final", "dt": "dt", "save_every": "save_every",
             "initial_state": "initial_state", "x0": "x0", "paper_gains": "gains", "mu": "mu",
             "p_method": "p_method", "q": "lyapunov_q", "eq19": "eq19",
             "saturate": "saturate", "precision": "precision", "gains_file": "gains_file",
             "compare": "compare", "sensitivity": "sensitivity",
             "sensitivity_t_final": "sensitivity_t_final", "full": "full",
             "tolerance": "tolerance_pp", "dpi": "dpi"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``fasjax reproduce`` (defaults: the project's documented choices)."""
    d = _DEFAULTS
    parser.add_argument("spec", nargs="?", default=None, metavar="SPEC.toml",
                        help="settings file (any ReproduceSettings field; the options below "
                             "override it); default: the documented choices")
    add_common_options(parser, out_help="output folder (created; a folder of the same "
                                        "settings is resumed)",
                       precision_default=d.precision)
    g = parser.add_argument_group("scenario (the paper states none of these)")
    g.add_argument("--t-final", type=float, metavar="S",
                   help=f"horizon in s (default {d.t_final:g})")
    g.add_argument("--dt", type=float, metavar="S", help=f"RK4 step in s (default {d.dt:g})")
    g.add_argument("--save-every", type=int, metavar="N",
                   help=f"figure sampling in steps (default {d.save_every})")
    g.add_argument("--initial-state", choices=INITIAL_STATES,
                   help=f"named initial state (default {d.initial_state})")
    g.add_argument("--x0", type=float, nargs=6, default=None,
                   metavar=("X", "Z", "THETA", "XDOT", "ZDOT", "THETADOT"),
                   help="explicit initial state (m, m, rad, m/s, m/s, rad/s)")
    g = parser.add_argument_group("design")
    g.add_argument("--paper-gains", choices=("printed", "stated"),
                   help="the paper's gains as printed, or those of F as stated (default "
                        f"{d.gains})")
    g.add_argument("--mu", type=float, help=f"mu in 1/s (default {d.mu:g}; Condition 1 needs "
                                            "Re(lambda) < -mu/2)")
    g.add_argument("--p-method", choices=("lyapunov", "eigvec"),
                   help=f"how P is chosen (default {d.p_method})")
    g.add_argument("--q", type=float,
                   help=f"Q = q I in the Lyapunov equation (default {d.lyapunov_q:g})")
    g.add_argument("--eq19", choices=("corrected", "printed"),
                   help=f"eq. (19) variant (default {d.eq19})")
    g.add_argument("--saturate", action="store_true", default=None,
                   help="clip |u1|, |u2| to 50")
    g.add_argument("--gains", default=None, metavar="FILE", dest="gains_file",
                   help="a tuned-gains file (fj.save_gains format): adds a case 'tuned'")
    g.add_argument("--compare", action="store_true", default=None,
                   help="add the registered baseline controllers to the report")
    g = parser.add_argument_group("sensitivity table")
    g.add_argument("--no-sensitivity", action="store_false", dest="sensitivity", default=None,
                   help="skip the sensitivity table")
    g.add_argument("--sensitivity-t-final", type=float, metavar="S",
                   help="horizon of the sensitivity runs in s (default: --t-final)")
    g.add_argument("--full", action="store_true", default=None,
                   help="larger study: 11 mu values, eq. 19 as printed too, 16 random starts")
    g.add_argument("--tolerance", type=float, metavar="PP",
                   help="percentage points within which a reduction counts as reproduced "
                        f"(default {d.tolerance_pp:g})")
    g = parser.add_argument_group("output")
    g.add_argument("--dpi", type=int, help=f"PNG resolution (>= 150, default {d.dpi})")
    g.add_argument("--audit", action="store_true",
                   help="instead: measure every item of the notes on the paper's mathematics, "
                        "writing paper_audit.md and paper_audit.json into --out")
    g.add_argument("--audit-t-final", type=float, default=10.0, metavar="S",
                   help="horizon of the audit runs in s (default 10)")
    parser.epilog = "Defaults and why: " + "; ".join(
        f"{k}: {v}" for k, v in JUSTIFICATIONS.items())


def settings_from_args(args: argparse.Namespace) -> ReproduceSettings:
    """Validated settings: the spec file's, with every option given on the command line
    applied (a :class:`fasjax.errors.SpecError` names the bad setting)."""
    from ..reproduce._settings import load_settings

    overrides: dict[str, Any] = {}
    for dest, name in _SETTINGS.items():
        value = getattr(args, dest, None)
        if value is not None:
            overrides[name] = list(value) if dest == "x0" else value
    return load_settings(args.spec, overrides)


def _command_line(argv: list[str] | None) -> str:
    if argv is None:
        return "fasjax reproduce"
    return "fasjax " + " ".join(shlex.quote(a) for a in argv)


def _argv() -> list[str] | None:
    argv = sys.argv[1:]
    return argv if "reproduce" in argv else None


def run(args: argparse.Namespace) -> int:
    """Run the reproduction (or the audit); 0 on success."""
    from ..cli import announce

    if args.audit:
        from ..reproduce._audit import AuditSettings
        from ..reproduce._pipeline import audit

        dt = _DEFAULTS.dt if args.dt is None else args.dt
        if announce(args, AuditSettings(t_final=args.audit_t_final, dt=dt).estimate()):
            return 0
        audit(args.out, t_final=args.audit_t_final, dt=dt, quiet=args.quiet, fresh=args.fresh)
        return 0
    from ..reproduce._pipeline import reproduce
    from ..reproduce._settings import estimate

    settings = settings_from_args(args)
    if announce(args, estimate(settings)):
        return 0
    reproduce(settings, args.out, command=_command_line(_argv()), quiet=args.quiet,
              fresh=args.fresh)
    return 0
