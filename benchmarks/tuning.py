"""Benchmark of the tuner: the race, robust tuning, gradient cost, peak memory.

    PYTHONPATH=. python benchmarks/tuning.py            # full (a quiet machine, ~40 min)
    PYTHONPATH=. python benchmarks/tuning.py --quick    # small sizes, a few minutes

Prints, in one run, and writes ``benchmarks/results/tuning.json`` (``--json``):
1. the race on the default problem (about 20 parameters: eigenvalues, eps_x, eps_z, mu and
   the Cholesky factors of Q_x, Q_z) and on the 7-parameter problem (the six eigenvalues and
   one eps), over three seeds (each a new training batch): Adam and L-BFGS against CMA-ES and
   a (1+1)-ES given the rollouts of the Adam run. For each method, the median best training
   merit, the rollouts and seconds to come within 1 % of the best merit any method reached
   on that seed, and the held-out test loss (256 trajectories, never trained on). Targets
   (medians): on the 20-parameter problem the gradient method needs at most 1/5 of the
   rollouts and 1/3 of the seconds of the best derivative-free method and its test loss is
   at least as good; on the 7-parameter problem it is no slower in seconds;
2. min-max robust tuning from the Adam result of seed 0: the worst loss of one trajectory a
   fresh search (new starts) finds against the paper's printed gains, the mean-loss-tuned
   gains and the robust gains, and their held-out mean losses and input peaks; beside them
   the same rounds without the input bound, which shows how much of the worst case the bound
   holds. Targets: the robust worst case at least 30 % below the paper's and the
   mean-tuned; its held-out loss at most 10 % above the mean-tuned;
3. the cost of one gradient relative to one forward rollout, for each gradient mode;
4. the peak resident memory of a rollout and of each gradient (B = 256, 2*10^4 steps).
The CPU backend gets one device per core (as ``fasjax`` does).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("JAX_NUM_CPU_DEVICES", str(os.cpu_count() or 1))
ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
MODES = ("forward_K", "forward", "reverse")


def _spec(batch: int, t_final: float, dt: float, control_period: float, mode: str) -> object:
    from tuning import spec_from_dict

    return spec_from_dict({"train": {"batch": batch},
                           "simulation": {"t_final": t_final, "dt": dt,
                                          "control_period": control_period},
                           "gradient": {"mode": mode}})


#: the race's problems: the default (about 20 parameters) and the 7-parameter one
PROBLEMS: dict[str, dict] = {
    "20 parameters": {},
    "7 parameters": {"params": {"tune_mu": False, "per_channel_epsilon": False,
                                "tune_Q": False}},
}
DFO = ("cma", "random_search")
LABELS = {"adam": "gradient (adam)", "lbfgs": "gradient (lbfgs)", "cma": "CMA-ES",
          "random_search": "(1+1)-ES"}


def _merged(*dicts: dict) -> dict:
    out: dict = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = _merged(out.get(k, {}), v) if isinstance(v, dict) else v
    return out


def _finite(data: object) -> object:
    """``data`` with every non-finite float replaced by None (JSON has no infinity)."""
    if isinstance(data, dict):
        return {k: _finite(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_finite(v) for v in data]
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def _sizes(quick: bool) -> dict:
    if quick:
        return {"train": {"batch": 16}, "test": {"batch": 32, "section5": False},
                "simulation": {"t_final": 3.0}, "optimizer": {"iterations": 30},
                "robust": {"rounds": 2, "steps": 10, "starts": 4, "search_steps": 8,
                           "keep": 4}}
    return {}


#: the derivative-free methods get this many times the Adam run's rollouts, so that the
#: rollouts they need to reach a target are measured (not cut off at the gradient's budget)
DFO_BUDGET = 5.0


def _at_budget(run: object, rollouts: float) -> float:
    """The best merit ``run`` had reached within ``rollouts`` rollouts."""
    best = math.inf
    for n, m in zip(run.rollouts, run.merit, strict=True):  # type: ignore[attr-defined]
        if n > rollouts * (1 + 1e-9):
            break
        best = m
    return best


def race_problem(label: str, overrides: dict, seeds: int, quick: bool,
                 work: pathlib.Path) -> dict:
    """The race on one problem over ``seeds`` seeds; returns per-method medians, the
    per-seed figures and, for robust tuning, seed 0's problem and Adam result."""
    import dataclasses

    import numpy as np

    from tuning import compare, race, spec_from_dict

    spec = spec_from_dict(_merged(overrides, _sizes(quick),
                                  {"baseline": {"budget_factor": DFO_BUDGET}}))
    lbfgs = dataclasses.replace(spec, optimizer=dataclasses.replace(spec.optimizer,
                                                                    name="lbfgs"))
    per_seed: list[dict] = []
    keep: dict = {}
    t_label = time.perf_counter()
    for k in range(seeds):
        folder = work / label.replace(" ", "_") / f"seed_{k}"
        problem, state, runs = race.run_seed(spec, k, folder / "adam", log=lambda s: None)
        runs = {("adam" if m == "gradient" else m): r for m, r in runs.items()}
        lb_problem = dataclasses.replace(problem, spec=race.seed_spec(lbfgs, k) if k else
                                         lbfgs)
        _, _, lruns = race.run_seed(lbfgs, k, folder / "lbfgs", problem=lb_problem,
                                    baselines=False, log=lambda s: None)
        runs["lbfgs"] = lruns["gradient"]
        budget = runs["adam"].rollouts[-1]
        best = min(r.best_merit for r in runs.values())
        target = best * (1 + race.REACH) if best > 0 else best + race.REACH
        row: dict = {"best_merit": best, "gradient_cost": state.gradient_cost,
                     "adam_rollouts": budget}
        for m, r in runs.items():
            hit = race.reach(r, target)
            test = compare.evaluate_test(problem, r.values, spec.test.seed, spec.test.batch)
            row[m] = {"merit": r.best_merit, "merit_at_adam_budget": _at_budget(r, budget),
                      "rollouts": r.rollouts[-1], "seconds": r.seconds[-1],
                      "reached": hit is not None,
                      "rollouts_to_reach": hit[0] if hit else math.inf,
                      "seconds_to_reach": hit[1] if hit else math.inf,
                      "test_loss": test["loss"], "test_violation_rate": test["violation_rate"],
                      "test_failure_rate": test["failure_rate"]}
        # the tuner's own result: its best iterate that keeps the bound on the training batch
        kept_theta = state.best_theta if state.best_theta is not None else state.theta
        test = compare.evaluate_test(problem, problem.pmap.values(kept_theta),
                                     spec.test.seed, spec.test.batch)
        row["adam_kept"] = {"train_loss": state.best_loss, "feasible": state.best_feasible,
                            "test_loss": test["loss"],
                            "test_violation_rate": test["violation_rate"],
                            "test_failure_rate": test["failure_rate"]}
        per_seed.append(row)
        if k == 0:
            keep = {"problem": problem, "theta": state.best_theta}
        print(f"   {label}, seed {k}: best merit {best:.5g}; " + "; ".join(
            f"{LABELS[m]} {row[m]['merit']:.5g}"
            + (f" (within 1 % at {row[m]['rollouts_to_reach']:.0f} rollouts, "
               f"{row[m]['seconds_to_reach']:.1f} s)" if row[m]["reached"] else
               f" (not within 1 % in {row[m]['rollouts']:.0f} rollouts)") for m in runs),
            flush=True)
    medians: dict = {}
    for m in ("adam", "lbfgs", *DFO):
        rows = [r[m] for r in per_seed]

        def med(key: str, rows: list = rows) -> float:
            # a seed the method never reached counts as infinitely many rollouts: the median
            # is then a measured figure whenever most seeds reached the target
            return float(np.median([r[key] for r in rows]))
        medians[m] = {key: med(key) for key in (
            "merit", "merit_at_adam_budget", "test_loss", "rollouts", "seconds",
            "rollouts_to_reach", "seconds_to_reach", "test_violation_rate",
            "test_failure_rate")}
        medians[m].update(reached=sum(r["reached"] for r in rows), seeds=len(rows))
    kept_rows = [r["adam_kept"] for r in per_seed]
    medians_kept = {key: float(np.median([r[key] for r in kept_rows])) for key in (
        "train_loss", "test_loss", "test_violation_rate", "test_failure_rate")}
    medians_kept["feasible"] = sum(bool(r["feasible"]) for r in kept_rows)
    print(f"   ({time.perf_counter() - t_label:.0f} s for the {label} race)")
    return {"spec": spec, "medians": medians, "kept": medians_kept, "per_seed": per_seed,
            **keep}


def _reach_text(r: dict, key: str, fmt: str) -> str:
    if math.isfinite(r[key]):
        return format(r[key], fmt)
    budget = r["rollouts" if key.startswith("rollouts") else "seconds"]
    return "> " + format(budget, fmt)


def race_report(label: str, result: dict, rows: list[dict]) -> None:
    """Print the race's medians side by side and its targets; append JSON rows."""
    med = result["medians"]
    seeds = med["adam"]["seeds"]
    print(f"\n[race] {label}, medians over {seeds} seeds; the derivative-free methods get "
          f"{DFO_BUDGET:g} x the Adam run's rollouts (their best merit at Adam's budget in "
          "its own column); '> N': not within 1 % of the best on most seeds in all N")
    print(f"   {'method':17s} {'best merit':>10s} {'at Adam budget':>14s} {'rollouts':>8s} "
          f"{'seconds':>7s} {'to 1 %: rollouts':>16s} {'seconds':>8s} {'test loss':>9s} "
          f"{'test >bound':>11s} {'failed':>6s}")
    for m, r in med.items():
        print(f"   {LABELS[m]:17s} {r['merit']:10.5g} {r['merit_at_adam_budget']:14.5g} "
              f"{r['rollouts']:8.0f} {r['seconds']:7.1f} "
              f"{_reach_text(r, 'rollouts_to_reach', '.0f'):>16s} "
              f"{_reach_text(r, 'seconds_to_reach', '.1f'):>8s} {r['test_loss']:9.5g} "
              f"{r['test_violation_rate']:11.3f} {r['test_failure_rate']:6.3f}")
        rows.append({"what": f"{label}: {LABELS[m]}: rollouts / seconds to within 1 % of the "
                             "best, held-out loss (medians)",
                     "value": f"{_reach_text(r, 'rollouts_to_reach', '.0f')} / "
                              f"{_reach_text(r, 'seconds_to_reach', '.1f')} s / "
                              f"{r['test_loss']:.4g}", "target": ""})
    k = result["kept"]
    print(f"   the tuner's result (tuned_gains.json: Adam's best iterate that keeps the input "
          f"bound on the training batch, {k['feasible']}/{seeds} seeds feasible): training "
          f"loss {k['train_loss']:.5g}, test loss {k['test_loss']:.5g}, test >bound "
          f"{k['test_violation_rate']:.3f}, failed {k['test_failure_rate']:.3f}")
    rows.append({"what": f"{label}: the tuner's result (bound kept on the training batch): "
                         "held-out loss / share beyond the bound (medians)",
                 "value": f"{k['test_loss']:.4g} / {k['test_violation_rate']:.3f}",
                 "target": ""})
    grad = min(("adam", "lbfgs"), key=lambda m: (med[m]["seconds_to_reach"],
                                                  med[m]["merit"]))
    dfo = min(DFO, key=lambda m: (med[m]["seconds_to_reach"], med[m]["merit"]))
    g, d = med[grad], med[dfo]

    def ratio(key: str) -> tuple[float, str]:
        """g / d, or its upper bound g / (d's whole budget) where d never got there."""
        if math.isfinite(d[key]):
            v = g[key] / d[key]
            return v, f"{v:.3g}"
        v = g[key] / d["rollouts" if key.startswith("rollouts") else "seconds"]
        return v, f"< {v:.3g}"
    r_roll, t_roll = ratio("rollouts_to_reach")
    r_sec, t_sec = ratio("seconds_to_reach")
    best_test = min(med[m]["test_loss"] for m in DFO)
    print(f"   fastest gradient method: {LABELS[grad]}; fastest derivative-free: "
          f"{LABELS[dfo]}; rollouts to within 1 %: {t_roll} x, seconds {t_sec} x; held-out "
          f"loss {g['test_loss']:.5g} against the best derivative-free {best_test:.5g}")
    if label.startswith("20"):
        targets = [("rollouts to within 1 %, gradient / best derivative-free", r_roll,
                    t_roll, "<= 0.2", r_roll <= 0.2),
                   ("seconds to within 1 %, gradient / best derivative-free", r_sec, t_sec,
                    "<= 0.333", r_sec <= 1 / 3),
                   ("held-out loss, gradient / best derivative-free", g["test_loss"] /
                    best_test, f"{g['test_loss'] / best_test:.3g}", "<= 1",
                    g["test_loss"] <= best_test)]
    else:
        targets = [("seconds to within 1 %, gradient / best derivative-free", r_sec, t_sec,
                    "<= 1", r_sec <= 1.0)]
    for what, _value, text, target, ok in targets:
        print(f"   target: {what} {target}: {text} -> {'met' if ok else 'MISSED'}")
        rows.append({"what": f"{label}: {what} ({LABELS[grad]} / {LABELS[dfo]})",
                     "value": text, "target": target, "met": bool(ok)})


def robust_report(result: dict, work: pathlib.Path, rows: list[dict]) -> None:
    """Min-max robust tuning from seed 0's Adam result; fresh worst-case searches against
    the paper's printed gains, the mean-tuned gains, the robust gains and the robust gains
    tuned without the input bound."""
    import dataclasses

    from tuning import compare, robust

    problem, theta = result["problem"], result["theta"]
    spec = problem.spec
    t = time.perf_counter()
    theta_r, kept = robust.robust_tune(problem, theta, work / "robust", log=lambda s: None)
    seconds = time.perf_counter() - t
    # the same rounds without the input bound: how much of the worst case the bound holds
    free = dataclasses.replace(problem, spec=dataclasses.replace(spec, constraint=(
        dataclasses.replace(spec.constraint, input_bound="none"))))
    theta_f, _ = robust.robust_tune(free, theta, work / "robust_free", log=lambda s: None)
    sets = {"paper printed": compare.paper_gain_sets(spec.design.mu)["paper printed"],
            "mean-tuned (adam)": problem.pmap.values(theta),
            "robust (min-max)": problem.pmap.values(theta_r),
            "robust, no input bound": problem.pmap.values(theta_f)}
    u_max = tuple(problem.cfg.u_max)
    print(f"\n[robust] min-max tuning from the Adam result (seed 0): {spec.robust.rounds} "
          f"rounds of {spec.robust.steps} steps, {sum(len(k) for k in kept)} worst cases kept, "
          f"{seconds:.0f} s; fresh searches ({spec.robust.starts} new starts x "
          f"{spec.robust.search_steps} steps) against each gain set")
    worst, mean = {}, {}
    for i, (name, values) in enumerate(sets.items()):
        worst[name], _ = robust.worst_case(problem, values, spec.baseline.seed + 7 + i,
                                           work / "robust" / f"fresh_{i}.npz")
        test = compare.evaluate_test(problem, values, spec.test.seed, spec.test.batch)
        mean[name] = test["loss"]
        print(f"   {name:22s} worst case {worst[name]:10.5g}   held-out mean loss "
              f"{mean[name]:.5g}   held-out input peaks {test['peak_u1'] / u_max[0]:.3g}, "
              f"{test['peak_u2'] / u_max[1]:.3g} x the bound")
    w_r = worst["robust (min-max)"]
    others = min(worst["paper printed"], worst["mean-tuned (adam)"])
    r_w = w_r / others
    r_m = mean["robust (min-max)"] / mean["mean-tuned (adam)"]
    for what, value, target, ok in [
            ("robust worst case / the lower of the paper's and the mean-tuned", r_w, "<= 0.7",
             r_w <= 0.7),
            ("robust held-out mean loss / the mean-tuned", r_m, "<= 1.1", r_m <= 1.1)]:
        print(f"   target {what} {target}: {value:.3g} -> {'met' if ok else 'MISSED'}")
        rows.append({"what": what, "value": round(float(value), 4), "target": target,
                     "met": bool(ok)})
    rows += [{"what": f"worst case (fresh search) against {k}", "value": round(v, 5),
              "target": ""} for k, v in worst.items()]


def _best(fn: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def gradient_cost(batch: int, t_final: float, repeats: int) -> None:
    import numpy as np

    from tuning import build_problem

    print(f"\n[gradient cost] gradient / forward rollout, B = {batch}, {t_final:g} s at dt = 4 ms "
          f"(sample-and-hold 4 ms), {os.environ['JAX_NUM_CPU_DEVICES']} CPU device(s); best of "
          f"{repeats} after compilation")
    prob = build_problem(_spec(batch, t_final, 0.004, 0.004, "forward_K"))
    theta = prob.theta0
    t0 = time.perf_counter()
    prob.value(theta)
    compile_fwd = time.perf_counter() - t0
    t_fwd = _best(lambda: prob.value(theta), repeats)
    steps = round(t_final / 0.004)
    print(f"   forward rollout: {t_fwd * 1e3:9.1f} ms ({batch * steps / t_fwd:.3g} "
          f"trajectory-steps/s; compile {compile_fwd:.1f} s)")
    grads = {}
    for mode in MODES:
        t0 = time.perf_counter()
        prob.value_and_grad(theta, mode)
        compile_g = time.perf_counter() - t0
        t_g = _best(lambda m=mode: prob.value_and_grad(theta, m), repeats)
        grads[mode] = prob.value_and_grad(theta, mode)[1]
        print(f"   gradient {mode:10s}: {t_g * 1e3:9.1f} ms = {t_g / t_fwd:5.2f} x forward "
              f"(compile {compile_g:.1f} s)")
    ref = grads["forward"]
    for mode in ("forward_K", "reverse"):
        rel = np.max(np.abs(grads[mode] - ref)) / np.max(np.abs(ref))
        print(f"   max |g_{mode} - g_forward| / max |g_forward| = {rel:.2e} (float32 rollouts)")


def _memory_child(what: str, batch: int, steps: int) -> None:
    """Runs in a fresh process: one rollout (or gradient), then prints the peak RSS."""
    from tuning import build_problem

    t_final = steps * 0.001
    prob = build_problem(_spec(batch, t_final, 0.001, 0.002, "forward_K"))
    setup = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    if what == "rollout":
        prob.value(prob.theta0)
    else:
        prob.value_and_grad(prob.theta0, what)
    hwm = next((int(line.split()[1]) for line in open("/proc/self/status")
                if line.startswith("VmHWM")), -1) if os.path.exists("/proc/self/status") else -1
    print(json.dumps({"peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                      "setup_kb": setup, "hwm_kb": hwm, "seconds": time.perf_counter() - t}))


def peak_memory(batch: int, steps: int) -> None:
    print(f"\n[peak memory] B = {batch}, {steps} steps (dt = 1 ms, sample-and-hold 2 ms), "
          "each in a fresh process (ru_maxrss)")
    for what in ("rollout",) + MODES:
        out = subprocess.run([sys.executable, __file__, "--_memory", what, str(batch),
                              str(steps)], capture_output=True, text=True, cwd=ROOT,
                             env=dict(os.environ, PYTHONPATH=str(ROOT)), check=False)
        if out.returncode != 0:
            print(f"   {what:10s}: failed ({out.stderr.strip().splitlines()[-1:]})")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"   {what:10s}: peak {r['peak_kb'] / 1024 ** 2:6.2f} GB "
              f"(VmHWM {r['hwm_kb'] / 1024 ** 2:4.2f} GB; {r['setup_kb'] / 1024 ** 2:4.2f} GB "
              f"before the rollout; {r['seconds']:.1f} s incl. compilation)")


def main() -> None:
    import _side_by_side

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes for a quick check")
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the race (default 3)")
    ap.add_argument("--skip", nargs="*", default=(),
                    choices=("race", "robust", "cost", "memory"))
    ap.add_argument("--problems", nargs="*", default=None,
                    help="race only these problems ('20' and/or '7'; default both; robust "
                         "tuning needs '20')")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "tuning.json"))
    ap.add_argument("--_memory", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._memory:
        _memory_child(args._memory[0], int(args._memory[1]), int(args._memory[2]))
        return
    if args.quick:
        batch, t_final, repeats, mem_batch, mem_steps = 32, 2.0, 3, 32, 2000
    else:
        batch, t_final, repeats, mem_batch, mem_steps = 256, 10.0, 5, 256, 20000
    machine = f"{_side_by_side.machine()}, {os.cpu_count()} cores"
    print(f"tuning benchmark ({'quick' if args.quick else 'full'}), {machine}")
    rows: list[dict] = []
    # memory first: a child's ru_maxrss starts from the parent's RSS at fork, so the parent
    # must not have run JAX yet
    if "memory" not in args.skip:
        peak_memory(mem_batch, mem_steps)
    with tempfile.TemporaryDirectory() as tmp:
        work = pathlib.Path(tmp)
        results = {}
        if "race" not in args.skip:
            for label, overrides in PROBLEMS.items():
                if args.problems is not None and label.split()[0] not in args.problems:
                    continue
                results[label] = race_problem(label, overrides, args.seeds, args.quick, work)
                race_report(label, results[label], rows)
        if "robust" not in args.skip and "20 parameters" in results:
            robust_report(results["20 parameters"], work, rows)
    if "cost" not in args.skip:
        gradient_cost(batch, t_final, repeats)
    out = pathlib.Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "benchmark": "tuning", "quick": args.quick, "machine": machine,
        "command": "PYTHONPATH=. python benchmarks/tuning.py" + (" --quick" if args.quick
                                                                 else ""),
        "rows": rows,
        "race": _finite({label: {"medians": r["medians"], "kept": r["kept"],
                                 "per_seed": r["per_seed"]}
                         for label, r in results.items()})}, indent=1, default=float) + "\n")
    print(f"\nwritten: {out}")


if __name__ == "__main__":
    main()
