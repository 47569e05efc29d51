"""``fasjax compare``: the FAS controller against the baselines on the same plant, scenarios
and metrics: the paper's scenario and a seeded Monte-Carlo batch.

Writes ``report.md``, ``summary.json`` and PNG figures into ``--out``, each atomically. Every
finished (scenario, controller) result is kept in ``--out/parts`` under a fingerprint of the
settings, so a run killed at any point resumes where it stopped and loses nothing.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import pathlib
import sys
from typing import Any

import numpy as np

DEFAULT_CONTROLLERS = ("fas", "fas_nominal", "cascaded_pid", "eso_fas")
#: initial states: spread (std) about the reference's start (0, 1, 0, 1, 0, 0)
STATE_SCALE = (0.2, 0.2, 0.05, 0.2, 0.2, 0.1)
#: true mass and inertia drawn within this fraction of nominal
MISMATCH = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (created; resumable)")
    parser.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                        help="comma-separated registered controller names "
                             f"(default: {','.join(DEFAULT_CONTROLLERS)})")
    parser.add_argument("--gains", choices=("printed", "stated"), default="printed",
                        help="the paper's gain set the FAS design (and the matched "
                             "baselines) use (default: printed)")
    parser.add_argument("--t-final", type=float, default=20.0,
                        help="paper-scenario horizon in s (default 20)")
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step in s (default 1e-3)")
    parser.add_argument("--batch", type=int, default=64,
                        help="Monte-Carlo trajectories (default 64)")
    parser.add_argument("--batch-t-final", type=float, default=10.0,
                        help="Monte-Carlo horizon in s (default 10)")
    parser.add_argument("--seed", type=int, default=0, help="Monte-Carlo seed (default 0)")
    parser.add_argument("--fresh", action="store_true",
                        help="recompute everything instead of reusing finished parts")


def _settings(args: argparse.Namespace, controllers: list[str]) -> dict[str, Any]:
    import jax

    import fasjax as fj

    if not isinstance(args.batch, int) or args.batch < 1:
        raise ValueError(f"--batch must be a positive integer, got {args.batch}")
    fj.steps_for(args.t_final, args.dt, name="--t-final")
    fj.steps_for(args.batch_t_final, args.dt, name="--batch-t-final")
    dtype = "float64" if jax.config.jax_enable_x64 else "float32"
    command = (f"fasjax compare --out {args.out} --controllers {','.join(controllers)} "
               f"--gains {args.gains} --t-final {args.t_final:g} --dt {args.dt:g} --batch "
               f"{args.batch} --batch-t-final {args.batch_t_final:g} --seed {args.seed}")
    return {"command": command,
            "version": fj.__version__, "gains": args.gains, "t_final": float(args.t_final),
            "dt": float(args.dt), "dtype": dtype, "controllers": controllers,
            "batch": {"n": int(args.batch), "seed": int(args.seed),
                      "t_final": float(args.batch_t_final), "state_scale": list(STATE_SCALE),
                      "mismatch": MISMATCH}}


def _fingerprint(settings: dict[str, Any], part: str, controller: Any) -> str:
    """Settings + the controller's structure and parameter values (a finished part is reused
    only under the same fingerprint; after editing a controller's code, pass --fresh)."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(controller)
    h = hashlib.sha256(str(treedef).encode())
    for leaf in leaves:
        h.update(np.ascontiguousarray(np.asarray(leaf, dtype=float)).tobytes())
    keep = {k: v for k, v in settings.items() if k not in ("command", "controllers")}
    text = json.dumps({"part": part, "controller": h.hexdigest(), **keep}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _load_part(path: pathlib.Path, key: str) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError):
        return None
    return data if str(data.get("key", "")) == key else None


def _batch_scenarios(cfg: Any, settings: dict[str, Any]) -> tuple:
    import jax

    import fasjax as fj
    from fasjax import families as fam

    b = settings["batch"]
    n, T = b["n"], b["t_final"]
    k = jax.random.split(jax.random.PRNGKey(b["seed"]), 5)
    x0s = fam.perturb_states(k[0], n, (0.0, 1.0, 0.0, 1.0, 0.0, 0.0), STATE_SCALE,
                             theta_limit=cfg.theta_limit)
    dist = fj.SumOf((fam.sample_sinusoids(k[1], n, amplitude=(0.0, 0.05)),
                     fam.sample_gusts(k[2], n, onset=(0.0, T / 2), duration=(0.5, 3.0),
                                      size=(-0.1, 0.1)),
                     fam.sample_biases(k[3], n, size=(-0.02, 0.02))))
    plants = fam.sample_plants(k[4], n, mass=(cfg.mass * (1 - MISMATCH), cfg.mass * (1 + MISMATCH)),
                               inertia=(cfg.inertia * (1 - MISMATCH),
                                        cfg.inertia * (1 + MISMATCH)),
                               gravity=(cfg.gravity, cfg.gravity))
    return x0s, dist, plants


def _run_paper(cfg: Any, ctrl: Any, settings: dict[str, Any]) -> dict[str, np.ndarray]:
    import fasjax as fj

    dt = settings["dt"]
    n = fj.steps_for(settings["t_final"], dt)
    every = max(1, round(0.01 / dt))
    every = every if n % every == 0 else 1
    res = fj.simulate(cfg, np.zeros(6), t_final=settings["t_final"], dt=dt, save_every=every,
                      controller=ctrl, diagnostics="basic")
    out = {"time": res.time, "errors": res.errors, "inputs": res.inputs_raw}
    out.update({f"m_{k}": np.asarray(v) for k, v in res.metrics.items()})
    return out


def _run_batch(cfg: Any, ctrl: Any, settings: dict[str, Any], scen: tuple) -> dict:
    import fasjax as fj

    x0s, dist, plants = scen
    out = fj.simulate_batch(cfg, x0s, dist, plants=plants, t_final=settings["batch"]["t_final"],
                            dt=settings["dt"], controller=ctrl, diagnostics="basic")
    return {f"m_{k}": np.asarray(v) for k, v in out.metrics.items()}


def run(args: argparse.Namespace) -> int:
    import fasjax as fj
    from fasjax.cli import UsageError
    from fasjax.controllers import controller_names, describe_controllers, get_controller

    from ._compare_report import (
        batch_statistics,
        markdown_report,
        plot_batch,
        plot_paper,
        scalar_metrics,
    )

    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    known = controller_names()
    if not names:
        raise UsageError("--controllers needs at least one name")
    for name in names:
        if name not in known:
            raise UsageError(f"unknown controller {name!r} in --controllers; known: "
                             f"{', '.join(known)}")
    if len(set(names)) != len(names):
        raise UsageError("--controllers lists a name twice")
    settings = _settings(args, names)
    cfg = fj.paper_setup(args.gains)
    out_dir = pathlib.Path(args.out)
    parts = out_dir / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    scen = None
    paper, batch = {}, {}
    for name in names:
        ctrl = get_controller(name, cfg)
        for kind in ("paper", "batch"):
            key = _fingerprint(settings, f"{kind}/{name}", ctrl)
            path = parts / f"{kind}__{name}.npz"
            data = None if args.fresh else _load_part(path, key)
            if data is None:
                print(f"compare: {kind} scenario, {name} ...", file=sys.stderr, flush=True)
                if kind == "paper":
                    data = _run_paper(cfg, ctrl, settings)
                else:
                    scen = _batch_scenarios(cfg, settings) if scen is None else scen
                    data = _run_batch(cfg, ctrl, settings, scen)
                fj.atomic_write_npz(path, {**data, "key": np.asarray(key)})
            else:
                print(f"compare: {kind} scenario, {name}: reusing {path}", file=sys.stderr)
            (paper if kind == "paper" else batch)[name] = data

    def metrics_of(data: dict) -> dict:
        return {k[2:]: data[k] for k in data if k.startswith("m_")}

    summary = {"settings": settings,
               "controllers": {n: describe_controllers()[n] for n in names},
               "paper": {n: scalar_metrics(metrics_of(paper[n])) for n in names},
               "batch": {n: batch_statistics(metrics_of(batch[n])) for n in names}}
    figures = plot_paper({n: paper[n] for n in names}, cfg.u_max, out_dir)
    figures += plot_batch({n: metrics_of(batch[n]) for n in names}, cfg.u_max, out_dir)
    fj.atomic_write_json(out_dir / "summary.json", summary)
    fj.atomic_write_text(out_dir / "report.md", markdown_report(summary, figures))
    print(f"compare: wrote {out_dir / 'report.md'}, summary.json and {len(figures)} figures")
    if any(not math.isfinite(summary["paper"][n]["max_abs_ex"]) for n in names):
        print("compare: note: a paper-scenario run failed; see the report", file=sys.stderr)
    return 0
