"""``fasjax reproduce``: the paper's Section 5 (Figs. 2-5, the error table, a sensitivity
table) with every unstated choice explicit, and ``--audit``: the paper notes, measured.

The logic lives in :mod:`fasjax.reproduce`; this module only maps options to settings.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from ..reproduce._settings import INITIAL_STATES, JUSTIFICATIONS, ReproduceSettings

_DEFAULTS = ReproduceSettings()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``fasjax reproduce`` (defaults: the project's documented choices)."""
    d = _DEFAULTS
    parser.add_argument("--out", default="results", metavar="DIR",
                        help="output folder (created if needed; default: results)")
    g = parser.add_argument_group("scenario (the paper states none of these)")
    g.add_argument("--t-final", type=float, default=d.t_final, metavar="S",
                   help=f"horizon in s (default {d.t_final:g})")
    g.add_argument("--dt", type=float, default=d.dt, metavar="S",
                   help=f"RK4 step in s (default {d.dt:g})")
    g.add_argument("--save-every", type=int, default=d.save_every, metavar="N",
                   help=f"figure sampling in steps (default {d.save_every})")
    g.add_argument("--initial-state", choices=INITIAL_STATES, default=d.initial_state,
                   help=f"named initial state (default {d.initial_state})")
    g.add_argument("--x0", type=float, nargs=6, default=None,
                   metavar=("X", "Z", "THETA", "XDOT", "ZDOT", "THETADOT"),
                   help="explicit initial state (m, m, rad, m/s, m/s, rad/s)")
    g = parser.add_argument_group("design")
    g.add_argument("--paper-gains", choices=("printed", "stated"), default=d.gains,
                   help="the paper's gains as printed, or those of F as stated (default "
                        f"{d.gains})")
    g.add_argument("--mu", type=float, default=d.mu, help=f"mu in 1/s (default {d.mu:g}; "
                   "Condition 1 needs Re(lambda) < -mu/2)")
    g.add_argument("--p-method", choices=("lyapunov", "eigvec"), default=d.p_method,
                   help=f"how P is chosen (default {d.p_method})")
    g.add_argument("--q", type=float, default=d.lyapunov_q,
                   help=f"Q = q I in the Lyapunov equation (default {d.lyapunov_q:g})")
    g.add_argument("--eq19", choices=("corrected", "printed"), default=d.eq19,
                   help=f"eq. (19) variant (default {d.eq19})")
    g.add_argument("--saturate", action="store_true", help="clip |u1|, |u2| to 50")
    g.add_argument("--float32", action="store_true", help="simulate in float32 (default "
                   "float64)")
    g.add_argument("--gains", default=None, metavar="FILE", dest="gains_file",
                   help="a tuned-gains file (fj.save_gains format): adds a case 'tuned'")
    g.add_argument("--compare", action="store_true",
                   help="add the registered baseline controllers to the report")
    g = parser.add_argument_group("sensitivity table")
    g.add_argument("--no-sensitivity", action="store_true", help="skip the sensitivity table")
    g.add_argument("--sensitivity-t-final", type=float, default=None, metavar="S",
                   help="horizon of the sensitivity runs in s (default: --t-final)")
    g.add_argument("--full", action="store_true", help="larger study: 11 mu values, eq. 19 "
                   "as printed too, 16 random starts")
    g.add_argument("--tolerance", type=float, default=d.tolerance_pp, metavar="PP",
                   help="percentage points within which a reduction counts as reproduced "
                        f"(default {d.tolerance_pp:g})")
    g.add_argument("--fresh", action="store_true",
                   help="ignore finished runs of an interrupted earlier call")
    g = parser.add_argument_group("output")
    g.add_argument("--dpi", type=int, default=d.dpi, help=f"PNG resolution (>= 150, default "
                   f"{d.dpi})")
    g.add_argument("--audit", action="store_true",
                   help="instead: measure every item of the paper notes, writing "
                        "paper_audit.md and paper_audit.json into --out (e.g. --out docs)")
    g.add_argument("--audit-t-final", type=float, default=10.0, metavar="S",
                   help="horizon of the audit runs in s (default 10)")
    g.add_argument("--quiet", action="store_true", help="no progress output")
    parser.epilog = "Defaults and why: " + "; ".join(
        f"{k}: {v}" for k, v in JUSTIFICATIONS.items())


def settings_from_args(args: argparse.Namespace) -> ReproduceSettings:
    """Validated settings (a ValueError names the bad option)."""
    return ReproduceSettings(
        t_final=args.t_final, dt=args.dt, save_every=args.save_every,
        initial_state=args.initial_state, x0=None if args.x0 is None else tuple(args.x0),
        gains=args.paper_gains, mu=args.mu, p_method=args.p_method, lyapunov_q=args.q,
        eq19=args.eq19, saturate=args.saturate,
        dtype="float32" if args.float32 else "float64", gains_file=args.gains_file,
        compare=args.compare, sensitivity=not args.no_sensitivity,
        sensitivity_t_final=args.sensitivity_t_final, full=args.full,
        tolerance_pp=args.tolerance, dpi=args.dpi)


def _command_line(argv: list[str] | None) -> str:
    if argv is None:
        return "fasjax reproduce"
    return "fasjax " + " ".join(shlex.quote(a) for a in argv)


def _argv() -> list[str] | None:
    argv = sys.argv[1:]
    return argv if "reproduce" in argv else None


def _run_audit(args: argparse.Namespace) -> int:
    from .._io import atomic_write_json, atomic_write_text
    from ..reproduce._audit import AuditSettings, run_audit
    from ..reproduce._audit_report import render_audit
    from ..reproduce._pipeline import Stages, check_writable
    from ..reproduce._report import jsonable

    s = AuditSettings(t_final=args.audit_t_final, dt=args.dt)
    out = check_writable(args.out)
    stages = Stages(1, args.quiet)
    stages("paper audit")
    audit = jsonable(run_audit(s, stages.say))
    command = "fasjax reproduce --audit --out " + shlex.quote(str(args.out)) + (
        "" if args.audit_t_final == 10.0 else f" --audit-t-final {args.audit_t_final:g}") + (
        "" if args.dt == _DEFAULTS.dt else f" --dt {args.dt:g}")
    audit["command"] = command
    audit["timing_s"] = stages.done()
    atomic_write_json(out / "paper_audit.json", audit)
    atomic_write_text(out / "paper_audit.md", render_audit(audit, command))
    stages.say(f"wrote paper_audit.md and paper_audit.json to {out} in "
               f"{audit['timing_s']['total']:.1f} s")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the reproduction (or the audit); 0 on success."""
    import matplotlib

    matplotlib.use("Agg")
    if args.audit:
        return _run_audit(args)
    from ..reproduce._pipeline import reproduce

    settings = settings_from_args(args)
    reproduce(settings, args.out, command=_command_line(_argv()), quiet=args.quiet,
              fresh=args.fresh)
    return 0


def main(argv: list[str] | None = None) -> Any:  # pragma: no cover - convenience
    from ..cli import main as cli_main

    return cli_main(["reproduce", *(argv or [])])
