"""The sensitivity table: the two reductions against every choice the paper leaves unstated.

Dimensions: the gains (as printed / F as stated / tuned), the P method (Lyapunov with
Q = q I; V^-T V^-1), mu (fractions of the largest value Condition 1 allows), eq. (19)
(corrected; as printed, with ``full``) and the initial state (each named start, batched in
one :func:`fasjax.simulate_batch` call; 16 random starts with ``full``). The compensator is
off in the nominal runs, so they depend on neither P nor mu and run once per gain set.

Every finished run is written at once (atomically, with a checksum) to ``sensitivity.json``;
a run killed at any instant resumes from it and recomputes nothing that is already there (a
damaged file is set aside as ``sensitivity.bad`` and its runs computed again).
"""

from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Callable, Iterable
from typing import Any

import jax
import numpy as np

from .._config import P_METHODS, Config
from .._folder import read_json_cache, write_json_cache
from .._simulate import simulate_batch
from .._spec import settings_hash
from ..families import perturb_states
from ._cases import reduction_percent
from ._settings import (
    INITIAL_STATES,
    PAPER_REDUCTIONS,
    ReproduceSettings,
    base_config,
    dtype_of,
    initial_state,
    tuned_config,
)

MU_FRACTIONS: tuple[float, ...] = (0.05, 0.25, 0.5, 0.75, 0.95)
MU_FRACTIONS_FULL: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9,
                                        0.95)
N_RANDOM_STARTS = 16
RANDOM_SCALE: tuple[float, ...] = (0.05, 0.05, 0.05, 0.05, 0.05, 0.05)
RUN_METRICS: tuple[str, ...] = ("max_abs_ex", "max_abs_ez", "peak_u1", "peak_u2",
                                "bound_violation", "failed", "t_fail")
CACHE_FORMAT = "fasjax-reproduce-sensitivity/1"


def mu_limit(cfg: Config) -> float:
    """The largest mu that Condition 1 allows for ``cfg``'s poles: 2 min_i |Re lambda_i| (1/s)."""
    re = [np.real(complex(p)) for p in tuple(cfg.x_poles) + tuple(cfg.z_poles)]
    return -2.0 * max(re)


def gain_sets(settings: ReproduceSettings) -> dict[str, Config]:
    """The gain sets of the table (robust configs with the settings' eq. 19 and mu)."""
    out = {"printed": base_config(settings, "printed"), "stated": base_config(settings, "stated")}
    tuned = tuned_config(settings)
    if tuned is not None:
        out["tuned"] = tuned
    return out


def start_states(settings: ReproduceSettings, cfg: Config) -> tuple[list[str], np.ndarray]:
    """Names and (B, 6) initial states of the table's starts."""
    names = list(INITIAL_STATES)
    x0s = [initial_state(n, cfg) for n in names]
    if settings.full:
        on_ref = initial_state("on_reference", cfg)
        rand = perturb_states(jax.random.PRNGKey(0), N_RANDOM_STARTS, on_ref, RANDOM_SCALE,
                              cfg.theta_limit)
        names += [f"random_{i:02d}" for i in range(N_RANDOM_STARTS)]
        x0s += list(rand)
    return names, np.asarray(x0s, dtype=float)


def _fingerprint(settings: ReproduceSettings) -> str:
    keys = dict(t_final=settings.sens_t_final, dt=settings.dt, precision=settings.precision,
                lyapunov_q=settings.lyapunov_q, saturate=settings.saturate,
                gains_file=None if settings.gains_file is None
                else pathlib.Path(settings.gains_file).read_text())
    return settings_hash(keys)


def _plan(settings: ReproduceSettings) -> list[dict[str, Any]]:
    """Every run of the table: one per (gain set, eq. 19, nominal) and (..., P, mu)."""
    fractions = MU_FRACTIONS_FULL if settings.full else MU_FRACTIONS
    eq19s = ("corrected", "printed") if settings.full else (settings.eq19,)
    runs = []
    for gname, cfg in gain_sets(settings).items():
        limit = mu_limit(cfg)
        for eq19 in eq19s:
            runs.append(dict(gains=gname, eq19=eq19, robust=False, p_method=None, mu=None))
            for p_method in P_METHODS:
                for frac in fractions:
                    mu = float(f"{frac * limit:.6g}")
                    runs.append(dict(gains=gname, eq19=eq19, robust=True, p_method=p_method,
                                     mu=mu))
    return runs


def _key(run: dict[str, Any]) -> str:
    return json.dumps(run, sort_keys=True)


def _run_config(settings: ReproduceSettings, run: dict[str, Any]) -> Config:
    cfg = gain_sets(settings)[run["gains"]].replace(eq19=run["eq19"], robust=run["robust"])
    if run["robust"]:
        cfg = cfg.replace(p_method=run["p_method"], mu=run["mu"])
    return cfg


def _simulate(settings: ReproduceSettings, cfg: Config, x0s: np.ndarray) -> dict[str, list]:
    with jax.enable_x64(settings.precision == "float64"):
        out = simulate_batch(cfg, x0s, t_final=settings.sens_t_final, dt=settings.dt,
                             metrics_only=True, diagnostics="basic", dtype=dtype_of(settings))
    # non-finite values (t_fail of a run that never failed) as None, as in the JSON cache
    return {k: [v if math.isfinite(v) else None
                for v in np.asarray(out.metrics[k], dtype=float).tolist()]
            for k in RUN_METRICS}


def load_cache(path: pathlib.Path, fingerprint: str) -> dict[str, Any]:
    """Finished runs of an earlier call with the same settings (empty if none or stale)."""
    doc = read_json_cache(path)  # a damaged file is set aside (*.bad) and the runs redone
    if doc is None or doc.get("format") != CACHE_FORMAT or doc.get("fingerprint") != fingerprint:
        return {}
    runs = doc.get("runs", {})
    return dict(runs) if isinstance(runs, dict) else {}


def run_sensitivity(settings: ReproduceSettings, cache_path: str | pathlib.Path | None = None,
                    progress: Callable[[Iterable], Iterable] | None = None) -> dict[str, Any]:
    """Run (or resume) the table; returns its JSON-friendly record (see ``tabulate``)."""
    fingerprint = _fingerprint(settings)
    path = None if cache_path is None else pathlib.Path(cache_path)
    done = {} if path is None else load_cache(path, fingerprint)
    plan = _plan(settings)
    starts = {}
    wrap = progress or (lambda it: it)
    for run in wrap(plan):
        key = _key(run)
        if key in done:
            continue
        cfg = _run_config(settings, run)
        if run["gains"] not in starts:
            starts[run["gains"]] = start_states(settings, cfg)
        done[key] = dict(run=run, metrics=_simulate(settings, cfg, starts[run["gains"]][1]))
        if path is not None:
            write_json_cache(path, {"format": CACHE_FORMAT, "fingerprint": fingerprint,
                                    "runs": done})
    sets = gain_sets(settings)
    names = {g: start_states(settings, cfg)[0] for g, cfg in sets.items()}
    table = tabulate(settings, [done[_key(r)] for r in plan], names)
    first, x0s = start_states(settings, next(iter(sets.values())))
    table["settings"]["initial_state_values"] = {n: x.tolist() for n, x in zip(first, x0s,
                                                                               strict=True)}
    return table


def _nan_if_failed(value: float, failed: bool) -> float:
    return float("nan") if failed else float(value)


def tabulate(settings: ReproduceSettings, runs: list[dict[str, Any]],
             names: dict[str, list[str]]) -> dict[str, Any]:
    """Rows (one per robust run and start) with the reductions, divergence and bound flags,
    and the verdict on the paper's 40.9 % / 53.0 %."""
    nominal = {(r["run"]["gains"], r["run"]["eq19"]): r["metrics"] for r in runs
               if not r["run"]["robust"]}
    tol = settings.tolerance_pp
    rows = []
    for r in runs:
        run, m = r["run"], r["metrics"]
        if not run["robust"]:
            continue
        nom = nominal[(run["gains"], run["eq19"])]
        for i, start in enumerate(names[run["gains"]]):
            diverged = bool(m["failed"][i]) or bool(nom["failed"][i])
            red = {k: _nan_if_failed(reduction_percent(m[k][i], nom[k][i]), diverged)
                   for k in PAPER_REDUCTIONS}
            row = dict(gains=run["gains"], p_method=run["p_method"], mu=run["mu"],
                       eq19=run["eq19"], initial_state=start,
                       reduction_ex_percent=red["max_abs_ex"],
                       reduction_ez_percent=red["max_abs_ez"],
                       robust={k: m[k][i] for k in RUN_METRICS},
                       nominal={k: nom[k][i] for k in RUN_METRICS},
                       diverged=diverged,
                       bounds_broken=bool(m["bound_violation"][i] or nom["bound_violation"][i]))
            gap = [abs(red[k] - PAPER_REDUCTIONS[k]) for k in PAPER_REDUCTIONS]
            row["distance_pp"] = float("nan") if diverged else math.hypot(*gap)
            row["reproduces"] = (not diverged) and max(gap) <= tol
            rows.append(row)
    finite = [r for r in rows if math.isfinite(r["distance_pp"])]
    closest = min(finite, key=lambda r: r["distance_pp"]) if finite else None
    matches = [r for r in rows if r["reproduces"]]
    return dict(
        settings=dict(t_final=settings.sens_t_final, dt=settings.dt, precision=settings.precision,
                      integrator="rk4", mu_fractions=list(
                          MU_FRACTIONS_FULL if settings.full else MU_FRACTIONS),
                      p_methods=list(P_METHODS), lyapunov_q=settings.lyapunov_q,
                      gain_sets=list(names), eq19=sorted({r["eq19"] for r in rows}),
                      initial_states=sorted({s for v in names.values() for s in v}),
                      tolerance_pp=tol, full=settings.full,
                      random_starts=(f"{N_RANDOM_STARTS} starts on_reference + "
                                     f"{RANDOM_SCALE} * N(0, 1) per entry, "
                                     "jax.random.PRNGKey(0)") if settings.full else None),
        rows=rows, n_rows=len(rows), n_diverged=sum(r["diverged"] for r in rows),
        n_bounds_broken=sum(r["bounds_broken"] for r in rows),
        reproduces_paper=bool(matches), matches=matches, closest=closest)
