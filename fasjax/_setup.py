"""The ``[setup]`` table of a spec: the base :class:`fasjax.Config` of a sweep or a
falsification, validated and in normal form.

Keys: ``gains`` ("printed" or "stated": the paper's two gain sets), ``disturbance`` ("none"
or "paper", where the command has a base disturbance), ``x0`` (the initial state, 6 numbers)
and any :class:`fasjax.Config` setting of :data:`CONFIG_KEYS` (``mu``, ``epsilon``, ``rho``,
``u_max``, ``saturate``, ``control_period``, ``x_poles`` with complex poles as ``[re, im]``,
...). Every value is checked by the configuration itself (Condition 1 included).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from ._config import Config, paper_setup
from ._disturbance import paper_disturbance
from ._io import _poles_from_json, _poles_to_json
from ._spec import check_keys, number, table, vector
from .errors import FasjaxError, SpecError

#: ``[setup]`` keys that are :class:`fasjax.Config` settings
CONFIG_KEYS: tuple[str, ...] = (
    "mass", "inertia", "gravity", "x_poles", "z_poles", "gain_method", "mu", "p_method",
    "lyapunov_q", "epsilon", "rho", "eq19", "u_max", "saturate", "control_period",
    "theta_limit", "r1_min", "divergence_limit")
#: ``[setup]`` settings that a sweep's grid axis ``setup.NAME`` may vary
SETUP_GRID_KEYS: tuple[str, ...] = ("mass", "inertia", "gravity", "mu", "epsilon", "lyapunov_q",
                                    "control_period", "theta_limit", "r1_min")
#: the paper's reference x* = sin t, z* = cos t at t = 0, with the matching velocities
ON_REFERENCE_X0: tuple[float, ...] = (0.0, 1.0, 0.0, 1.0, 0.0, 0.0)
DISTURBANCE_BASES: tuple[str, ...] = ("none", "paper")


def normalise_setup(raw: Any, *, disturbance: bool = True,
                    x0_default: Sequence[float] | None = ON_REFERENCE_X0) -> dict[str, Any]:
    """A ``[setup]`` table in normal form (JSON data), every setting validated.

    ``disturbance``: whether the table may name a base disturbance. ``x0_default``: the
    initial state when the table gives none (None: no ``x0`` in the normal form).
    """
    tbl = table("setup", raw)
    keys = ("gains",) + (("disturbance",) if disturbance else ()) + ("x0",) + CONFIG_KEYS
    check_keys("setup", tbl, keys)
    out: dict[str, Any] = {"gains": tbl.get("gains", "printed"),
                           "disturbance": tbl.get("disturbance", "none")}
    if out["gains"] not in ("printed", "stated"):
        raise SpecError(f"setup.gains must be 'printed' or 'stated', got {out['gains']!r}")
    if out["disturbance"] not in DISTURBANCE_BASES:
        raise SpecError(f"setup.disturbance must be one of {DISTURBANCE_BASES} (the base "
                        f"disturbance added to the sampled families), got "
                        f"{out['disturbance']!r}")
    if "x0" in tbl or x0_default is not None:
        out["x0"] = vector("setup.x0", tbl.get("x0", list(x0_default or ())), 6)
    for key in CONFIG_KEYS:
        if key not in tbl:
            continue
        v = tbl[key]
        if key in ("x_poles", "z_poles"):
            try:
                v = _poles_to_json(_poles_from_json(f"setup.{key}", v))
            except FasjaxError as exc:
                raise SpecError(f"setup.{key}: {exc} (complex poles as [re, im])") from None
        elif key in ("rho", "u_max"):
            v = vector(f"setup.{key}", v, 2)
        elif key in ("saturate",):
            if not isinstance(v, bool):
                raise SpecError(f"setup.{key} must be true or false, got {v!r}")
        elif key in ("gain_method", "p_method", "eq19"):
            if not isinstance(v, str):
                raise SpecError(f"setup.{key} must be a string, got {v!r}")
        else:
            v = number(f"setup.{key}", v)
        out[key] = v
    limit = config_from_setup(out).theta_limit  # validates every setting (Condition 1 too)
    if "x0" in out and abs(out["x0"][2]) >= limit:
        raise SpecError(f"setup.x0: |theta0| = {abs(out['x0'][2]):g} rad must be < "
                        f"theta_limit = {limit:g} rad")
    return out


def config_from_setup(setup: Mapping[str, Any], **overrides: Any) -> Config:
    """The :class:`fasjax.Config` of a normalised ``[setup]`` (plus overrides such as a grid
    cell's values or tuned gains in their JSON form)."""
    kwargs: dict[str, Any] = {k: v for k, v in setup.items() if k in CONFIG_KEYS}
    kwargs.update(overrides)
    for key in ("x_poles", "z_poles"):
        if isinstance(kwargs.get(key), list):  # the JSON form: complex poles as [re, im]
            kwargs[key] = _poles_from_json(key, kwargs[key])
    for key in ("rho", "u_max"):
        if key in kwargs:
            kwargs[key] = tuple(kwargs[key])
    base = paper_disturbance() if setup.get("disturbance") == "paper" else None
    try:
        return paper_setup(setup["gains"], disturbance=base, **kwargs)
    except FasjaxError as exc:
        raise SpecError(f"setup: {exc}") from None
