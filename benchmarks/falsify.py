"""Benchmark of ``fasjax falsify``: the gradient search against Monte Carlo, CMA-ES and a
(1+1)-ES on the same space, objective, budget and clock, over several seeds.

    python benchmarks/falsify.py            # examples/falsify_paper.toml, 3 seeds, 1e4 rollouts
    python benchmarks/falsify.py --quick    # a small budget and horizon, to check it works

For the spec's first property (post-transient max |e_x| of the paper's controller; 48
disturbance coefficients, mass, inertia and three initial-state entries) every method runs
with a budget of 10^4 rollouts (a gradient counted at its measured cost in rollouts); the
printout gives, side by side, the best objective each reaches within 10^2, 10^3 and 10^4
rollouts (median over the seeds), the rollouts and the wall time each needs to reach 95 % of
the best value any method found, and their ratios to the gradient's; and the measured cost
of a gradient in reverse and in forward mode at this parameter count. CMA-ES runs twice: at
the spec's batch (every method's) and at the ``cma`` package's default population for the
space's dimension; its verdict takes the better. Last, a reference independent of every
search: the largest objective any vertex of the space reaches if the closed loop superposes
(one rollout per coordinate and corner of the vehicle's box), the ceiling of what a search
can find were the loop linear. The figures are also written as JSON (``--json``, default
``benchmarks/results/falsify.json``).

Targets: the gradient search reaches 95 % of the best with at least 10x fewer rollouts than
Monte Carlo and 3x fewer than CMA-ES, in less wall time than both, and at 10^4 rollouts its
worst case is at least 1.5x Monte Carlo's.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("JAX_NUM_CPU_DEVICES", str(os.cpu_count() or 1))

import _side_by_side  # noqa: E402
import numpy as np  # noqa: E402

from fasjax import falsify as fz  # noqa: E402
from fasjax.falsify._report import REACH, best_at, reach  # noqa: E402
from fasjax.falsify._run import (  # noqa: E402
    base_config,
    make_objective,
    make_space,
    measure_gradient_cost,
)
from fasjax.falsify._search import method_batch  # noqa: E402

BUDGETS = (100, 1000, 10000)
TARGET_MC, TARGET_CMA, TARGET_VALUE = 10.0, 3.0, 1.5


def _median(values: list[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(finite)) if len(finite) == len(values) and finite else math.nan


def _value(v: float) -> str:
    """A best value, or a dash where a method had no complete evaluation within the budget
    (a gradient step of the whole batch costs more than 10^2 rollouts)."""
    return f"{v:.4g}" if math.isfinite(v) else "-"


def report_verdicts(rows: dict, budgets: tuple[int, ...]) -> dict:
    """Print the targets' verdicts and return them. A method that did not reach 95 % of the
    best on every seed needs more than the whole budget there: its ratio to the gradient's
    rollouts (and seconds) is then a lower bound, written "> r"."""
    g = rows.get("gradient")
    verdicts: dict = {}
    if g is None:
        return verdicts
    budget = budgets[-1]
    cma = [k for k in rows if k.startswith("cma_es")]
    best_cma = min(cma, key=lambda k: (  # the CMA-ES population that needed fewer rollouts
        rows[k]["reached"] < rows[k]["seeds"], rows[k]["rollouts_to_reach"]
        if rows[k]["reached"] == rows[k]["seeds"] else -rows[k]["best_at"][budget]),
        default="cma_es")
    for other, need in (("monte_carlo", TARGET_MC), (best_cma, TARGET_CMA)):
        if other not in rows:
            continue
        o = rows[other]
        censored = o["reached"] < o["seeds"]
        roll = (budget if censored else o["rollouts_to_reach"]) / g["rollouts_to_reach"]
        secs = (o["seconds"] if censored else o["seconds_to_reach"]) / g["seconds_to_reach"]
        mark = "> " if censored else ""
        verdicts["cma_es" if other in cma else other] = {
            "method": other, "rollout_ratio": f"{mark}{roll:.3g}",
            "time_ratio": f"{mark}{secs:.3g}", "target": need,
            "met": bool(roll >= need and secs > 1) if not censored or roll >= need else None}
        print(f"{other}: needs {mark}{roll:.3g}x the gradient's rollouts (target >= {need:g}: "
              f"{'met' if roll >= need else 'missed' if not censored else 'not decided'}) "
              f"and {mark}{secs:.3g}x its wall time (target > 1: "
              f"{'met' if secs > 1 else 'missed' if not censored else 'not decided'})")
    if "monte_carlo" in rows:
        vr = g["best_at"][budget] / rows["monte_carlo"]["best_at"][budget]
        verdicts["value_vs_mc"] = {"ratio": vr, "target": TARGET_VALUE,
                                   "met": bool(vr >= TARGET_VALUE)}
        print(f"at {budget:g} rollouts the gradient's worst case is {vr:.3g}x Monte Carlo's "
              f"(target >= {TARGET_VALUE:g}: {'met' if vr >= TARGET_VALUE else 'missed'})")
    return verdicts


def gradient_costs(spec: dict, prop: fz.Property) -> dict[str, float]:
    """What a gradient of a batch costs in forward rollouts, reverse and forward mode."""
    from fasjax.controllers import entry_config, get_controller

    cfg = entry_config(base_config(spec), spec["controllers"][0])
    ctrl = get_controller(spec["controllers"][0]["name"], cfg)
    space = make_space(spec, cfg, prop)
    out = {}
    for mode in ("reverse", "forward"):
        obj = make_objective(dict(spec, gradient=mode), cfg, ctrl, space, prop)
        out[mode] = measure_gradient_cost(spec, obj, space)
    return out


def cma_default_popsize(spec: dict, prop: fz.Property) -> int:
    """The ``cma`` package's default population for the space's dimension n:
    4 + floor(3 ln n)."""
    from fasjax.controllers import entry_config

    n = make_space(spec, entry_config(base_config(spec), spec["controllers"][0]), prop).size
    return 4 + int(3 * math.log(n))


def superposition_peak(spec: dict, prop: fz.Property) -> float:
    """The largest post-transient ``max |e_x| / threshold`` of any vertex of the space, were
    the closed loop linear in the disturbance and the initial state: at each corner of the
    mass and inertia box, with ``e_b(t)`` the error of that vehicle undisturbed and ``r_j(t)``
    the change one coordinate j at +1 makes, the vertices reach at most
    ``max_t |e_b(t)| + sum_channels max_j |r_j(t)| + sum_x0 |r_j(t)|`` (every term's sign
    chosen to add). One batch of 4 x (1 + 48 + 3) rollouts, independent of every search."""
    import itertools

    import jax
    import jax.numpy as jnp

    import fasjax as fj
    from fasjax.controllers import entry_config

    cfg = entry_config(base_config(spec), spec["controllers"][0])
    space = make_space(spec, cfg, prop)
    m = len(space.active) * space.n_coefficients
    boxes = [j for j, name in enumerate(space.names) if name in ("mass", "inertia")]
    linear = [j for j in range(space.size) if j not in boxes]
    points, corners = [], list(itertools.product((-1.0, 1.0), repeat=len(boxes)))
    for corner in corners:
        base = np.zeros(space.size)
        base[boxes] = corner
        points.append(base)
        for j in linear:
            p = base.copy()
            p[j] = 1.0
            points.append(p)
    z = np.asarray(points)
    x0s, dist, plants = space.scenarios(z)
    res = fj.simulate_batch(cfg, np.asarray(x0s), dist, plants=plants, t_final=spec["horizon"],
                            dt=spec["dt"], metrics_only=False, diagnostics="basic")
    t = res.time
    ref = np.asarray(jax.vmap(cfg.reference)(jnp.asarray(t)))  # (N, 2): x*, z*
    ex = (res.trajectories["states"][..., 0] - ref[:, 0])[:, t >= prop.t_start]
    best = 0.0
    per = 1 + len(linear)
    for c in range(len(corners)):
        e = ex[c * per:(c + 1) * per]
        r = np.abs(e[1:] - e[0])
        coef = r[:m].reshape(len(space.active), space.n_coefficients, -1).max(axis=1).sum(0)
        peak = np.abs(e[0]) + coef + r[m:].sum(axis=0)
        best = max(best, float(peak.max()))
    return best / prop.threshold


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a small budget and horizon")
    ap.add_argument("--spec", default=str(ROOT / "examples" / "falsify_paper.toml"))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "falsify.json"))
    ap.add_argument("--screen", type=float, default=None,
                    help="the gradient search's [options.gradient] screen (default: the spec's)")
    ap.add_argument("--horizon", type=float, default=None,
                    help="s; a shorter horizon than the spec's, its property's t_start scaled "
                         "in proportion (default: the spec's)")
    ap.add_argument("--dt", type=float, default=None, help="s (default: the spec's)")
    ap.add_argument("--report", metavar="JSON",
                    help="print the verdicts of a results file this script wrote (and store "
                         "them in it) instead of running")
    args = ap.parse_args()
    if args.report:
        path = pathlib.Path(args.report)
        data = json.loads(path.read_text())
        budgets_done = tuple(int(b) for b in next(iter(data["methods"].values()))["best_at"])
        for r in data["methods"].values():
            r["best_at"] = {int(b): float(v) for b, v in r["best_at"].items()}
        data["verdicts"] = report_verdicts(data["methods"], budgets_done)
        path.write_text(json.dumps(data, indent=2, default=str) + "\n")
        return
    budgets = (100, 1000) if args.quick else BUDGETS
    overrides = {"seeds": list(range(1 if args.quick else args.seeds)),
                 "budget": budgets[-1]}
    spec = fz.load_spec(args.spec, overrides=overrides)
    if args.quick:
        spec = dict(spec, horizon=4.0)
        spec["properties"] = [dict(spec["properties"][0], t_start=2.0)]
    spec["properties"] = spec["properties"][:1]
    if args.horizon is not None:
        scale = args.horizon / spec["horizon"]
        spec = dict(spec, horizon=args.horizon)
        spec["properties"] = [dict(spec["properties"][0],
                                   t_start=spec["properties"][0]["t_start"] * scale)]
    if args.dt is not None:
        spec = dict(spec, dt=args.dt)
    if args.screen is not None:
        spec["options"] = dict(spec["options"], gradient=dict(spec["options"]["gradient"],
                                                              screen=args.screen))
    prop = fz.Property(**spec["properties"][0])
    print(f"falsify benchmark: {pathlib.Path(args.spec).name}, property {prop.name} "
          f"(threshold {prop.threshold:g}, t >= {prop.t_start:g} s), {spec['horizon']:g} s at "
          f"dt {spec['dt']:g}, {len(spec['seeds'])} seeds, budget {budgets[-1]} rollouts per "
          f"search, batch {spec['batch']}; {_side_by_side.machine()}, "
          f"{os.cpu_count()} cores", flush=True)
    t0 = time.perf_counter()
    costs = gradient_costs(spec, prop)
    starts = method_batch("gradient", spec["batch"], spec["options"]["gradient"])
    print(f"gradient cost (rollouts per point, {starts} points): reverse "
          f"{costs['reverse']:.2f}, forward {costs['forward']:.2f} "
          f"({'reverse' if costs['reverse'] <= costs['forward'] else 'forward'} is faster)",
          flush=True)
    spec["gradient"] = "reverse" if costs["reverse"] <= costs["forward"] else "forward"
    spec["gradient_cost"] = round(min(costs.values()), 3)
    with tempfile.TemporaryDirectory() as tmp:
        result = fz.falsify(spec, pathlib.Path(tmp) / "out", quiet=False)
        runs = next(iter(result.runs.values()))
        groups = {m: [r for r in runs if r.method == m] for m in spec["methods"]}
        if "cma_es" in spec["methods"]:
            # CMA-ES also at the cma package's own population for this dimension (the
            # spec's batch is every method's; the verdict takes the better of the two)
            pop = cma_default_popsize(spec, prop)
            opts = dict(spec["options"], cma_es=dict(spec["options"]["cma_es"], popsize=pop))
            more = fz.falsify(dict(spec, methods=["cma_es"], options=opts),
                              pathlib.Path(tmp) / "cma", quiet=False)
            groups[f"cma_es_pop{pop}"] = next(iter(more.runs.values()))
    best_all = max(r.best_value for mine in groups.values() for r in mine)
    target = REACH * best_all
    rows = {}
    for m, mine in groups.items():
        hits = [reach(r, target) for r in mine]
        rows[m] = {
            "best_at": {b: _median([best_at(r, b) for r in mine]) for b in budgets},
            "rollouts_to_reach": _median([h[0] if h else math.inf for h in hits]),
            "seconds_to_reach": _median([h[1] if h else math.inf for h in hits]),
            "reached": sum(h is not None for h in hits), "seeds": len(mine),
            "seconds": _median([r.seconds[-1] for r in mine]),
            "compile_s": max(r.compile_seconds for r in mine)}
    head = "| method | " + " | ".join(f"best at {b:g}" for b in budgets) + \
        f" | rollouts to {REACH:.0%} of best | s to {REACH:.0%} | s per search |"
    print(f"\nbest value any search found: {best_all:.4g} (objective = max|e_x| / threshold)")
    print(head)
    print("|---" * (len(budgets) + 4) + "|")
    for m, r in rows.items():
        print(f"| {m} | " + " | ".join(_value(r["best_at"][b]) for b in budgets) +
              f" | {r['rollouts_to_reach']:.4g} ({r['reached']}/{r['seeds']}) | "
              f"{r['seconds_to_reach']:.3g} | {r['seconds']:.3g} |")
    verdicts = report_verdicts(rows, budgets)
    ceiling = superposition_peak(spec, prop)
    print(f"the largest value any vertex of the space reaches if the closed loop superposes "
          f"(one rollout per coordinate and vehicle corner): {ceiling:.4g}, "
          f"{ceiling / best_all:.3g}x the best found"
          + (f"; {ceiling / rows['monte_carlo']['best_at'][budgets[-1]]:.3g}x Monte Carlo's "
             f"best at {budgets[-1]:g}" if "monte_carlo" in rows else ""))
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    out = pathlib.Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    command = "python benchmarks/falsify.py" + "".join(
        f" --{k} {v}" for k, v in (("seeds", args.seeds), ("horizon", args.horizon),
                                   ("dt", args.dt), ("screen", args.screen))
        if v is not None and not (k == "seeds" and v == 3)) + (" --quick" if args.quick else "")
    out.write_text(json.dumps({"benchmark": "falsify", "command": command,
                               "spec": pathlib.Path(args.spec).name,
                               "quick": args.quick, "horizon": spec["horizon"], "dt": spec["dt"],
                               "t_start": prop.t_start, "machine": _side_by_side.machine(),
                               "cores": os.cpu_count(), "gradient_cost": costs,
                               "best_value": best_all, "superposition_peak": ceiling,
                               "methods": rows, "verdicts": verdicts},
                              indent=2, default=str) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
