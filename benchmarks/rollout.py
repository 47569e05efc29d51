"""Benchmark of the batched rollout against NumPy and scipy, in one run.

    python benchmarks/rollout.py            # full size (B = 10^4, 20 s, dt = 1 ms)
    python benchmarks/rollout.py --quick    # a small check

Prints trajectory-steps per second for (a) fasjax's batched rollout (float32, RK4,
metrics only, all CPU devices; "basic" diagnostics, and beside it ``fj.simulate_batch`` and
``fj.simulate`` with their default diagnostics, target >= 0.85 of "basic"), (b) the same
closed loop as a NumPy-vectorised RK4 over the batch, (c) scipy's solve_ivp (RK45,
rtol 1e-8) one trajectory at a time; the ratios a/b and
a/c; (a') the same batch in one pinned single-device process per core, as ``fasjax sweep``
runs on a CPU host, and its ratios; the compile time; the cost of one gradient (forward and
reverse mode: JAX's through checkpointed chunks, and the structured adjoint
``adjoint="stages"``) relative to one forward rollout of the same batch, both compiled with the
rollout's CPU options (as ``simulate_batch`` and the tuner compile) and both with XLA's
defaults, at B = 256 (where each step's fixed costs dominate) and at 2048 trajectories per
device (where the forward rollout runs near (a)'s speed); and the peak memory.
Targets: a/b >= 10, a/c >= 2000, compile <= 10 s, gradient <= 5x forward,
a >= 1.5e7 trajectory-steps/s.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
os.environ.setdefault("JAX_NUM_CPU_DEVICES", str(os.cpu_count() or 1))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _numpy_loop  # noqa: E402
import _side_by_side  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import fasjax as fj  # noqa: E402
from fasjax._rollout import CPU_COMPILER_OPTIONS  # noqa: E402
from fasjax._simulate import DEFAULT_DIAGNOSTICS_EVERY  # noqa: E402
from fasjax.sweep.workers import schedulable_cpus  # noqa: E402


def peak_rss_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def initial_states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x0 = np.zeros((n, 6))
    x0[:, 1] = 1.0
    x0[:, 3] = 1.0  # on the reference at t = 0, then perturbed
    x0 += rng.normal(0.0, 0.05, (n, 6)) * np.array([1, 1, 0.2, 1, 1, 0.2])
    return x0


def bench_jax(cfg: fj.Config, B: int, t_final: float, dt: float, block: int) -> dict:
    x0 = initial_states(B)
    kw = dict(t_final=t_final, dt=dt, diagnostics="basic", block=block)
    t0 = time.perf_counter()
    fj.simulate_batch(cfg, x0, **kw)
    first = time.perf_counter() - t0
    run = np.inf
    for _ in range(3):  # best of three, as for (b)
        t0 = time.perf_counter()
        out = fj.simulate_batch(cfg, x0, **kw)
        run = min(run, time.perf_counter() - t0)
    n_steps = round(t_final / dt)
    return {"tps": B * n_steps / run, "compile": first - run, "run": run,
            "failed": int(out.failed.sum())}


#: the share of the "basic" throughput that the default diagnostics must keep (issue 25)
TARGET_DEFAULT_RATIO = 0.85


def bench_defaults(cfg: fj.Config, B: int, t_final: float, dt: float, block: int,
                   rounds: int = 3) -> dict:
    """``fj.simulate_batch`` with its default diagnostics beside ``diagnostics="basic"``, and
    ``fj.simulate`` (one trajectory, saved every step) likewise: each compiled first, then
    timed in ``rounds`` interleaved rounds (so that a slow spell of the machine hits both);
    the best run of each, as for (a)."""
    x0 = initial_states(B)
    n_steps = round(t_final / dt)
    calls = {
        "batch_basic": lambda: fj.simulate_batch(cfg, x0, t_final=t_final, dt=dt,
                                                 diagnostics="basic", block=block),
        "batch_default": lambda: fj.simulate_batch(cfg, x0, t_final=t_final, dt=dt,
                                                   block=block),
        "single_basic": lambda: fj.simulate(cfg, x0[0], t_final=t_final, dt=dt,
                                            diagnostics="basic"),
        "single_default": lambda: fj.simulate(cfg, x0[0], t_final=t_final, dt=dt),
    }
    for f in calls.values():
        f()
    best = dict.fromkeys(calls, np.inf)
    for _ in range(rounds):
        for name, f in calls.items():
            t0 = time.perf_counter()
            f()
            best[name] = min(best[name], time.perf_counter() - t0)
    out = {name: (B if name.startswith("batch") else 1) * n_steps / t
           for name, t in best.items()}
    out["batch_ratio"] = out["batch_default"] / out["batch_basic"]
    out["single_ratio"] = out["single_default"] / out["single_basic"]
    return out


def child_part(part: str, folder: str, B: int, t_final: float, dt: float, block: int) -> None:
    """(a') one share of the batch in this single-device process, pinned to its core; the
    timed runs start together with the other shares' (file barriers)."""
    index, count = (int(v) for v in part.split("/"))
    _side_by_side.pin(index)
    cfg = fj.paper_setup()
    x0 = initial_states(B)[index::count]
    kw = dict(t_final=t_final, dt=dt, diagnostics="basic", block=block)
    fj.simulate_batch(cfg, x0, **kw)
    walls = []
    for r in range(3):
        _side_by_side.barrier(folder, f"run{r}", index, count)
        t0 = time.perf_counter()
        fj.simulate_batch(cfg, x0, **kw)
        walls.append(time.perf_counter() - t0)
    print(json.dumps({"n": int(x0.shape[0]), "walls": walls, "devices": len(jax.devices())}))


def bench_per_core(B: int, t_final: float, dt: float, block: int) -> dict:
    """(a') the same batch split over one pinned single-device process per core (as
    ``fasjax sweep`` runs by default on a CPU host): each run's wall time is the slowest
    share's; best of three."""
    n = len(schedulable_cpus())
    with tempfile.TemporaryDirectory(prefix="fasjax-bench-") as folder:
        outs = _side_by_side.run_children(
            [[os.path.abspath(__file__), "--child-part", f"{i}/{n}", folder, "--batch", str(B),
              "--t-final", str(t_final), "--block", str(block)] for i in range(n)],
            _side_by_side.per_core_env(), "(a')")
    run = min(max(o["walls"][r] for o in outs) for r in range(3))
    return {"tps": B * round(t_final / dt) / run, "run": run, "processes": n}


def bench_numpy(cfg: fj.Config, B: int, dt: float, n_steps: int, metrics: bool,
                repeats: int = 3) -> float:
    """The NumPy-vectorised RK4 (float32), best of ``repeats`` runs like (a)'s timing; with
    ``metrics`` it keeps the per-trajectory metrics that (a) keeps."""
    g = fj.design(cfg)
    s0 = initial_states(B).T.astype(np.float32)
    Kx, Kz = g.x.K.astype(np.float32), g.z.K.astype(np.float32)
    kw = dict(metrics=metrics, mass=cfg.mass, inertia=cfg.inertia)
    _numpy_loop.rollout(s0, 2, dt, Kx, Kz, np.float32(cfg.gravity), **kw)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        _numpy_loop.rollout(s0, n_steps, dt, Kx, Kz, np.float32(cfg.gravity), **kw)
        best = min(best, time.perf_counter() - t0)
    return B * n_steps / best


def bench_scipy(cfg: fj.Config, n_traj: int, t_final: float, dt: float) -> dict:
    """solve_ivp (RK45, rtol 1e-8) one trajectory at a time, two right-hand sides: the
    library's controller called on NumPy input (``fj.make_controller``, as a user of scipy
    would write it) and a hand-fused pure-NumPy closed loop (the fastest scipy can be)."""
    g = fj.design(cfg)
    ctrl = fj.make_controller(cfg)
    x0 = initial_states(n_traj)
    grav = cfg.gravity
    ctrl(x0[0], 0.0)  # compile outside the timing

    def library_rhs(t: float, s: np.ndarray) -> np.ndarray:
        u1, u2 = ctrl(s, t)
        d = 0.02 * np.sin(np.pi * t)
        return np.array([s[3], s[4], s[5], u1 * np.sin(s[2]) + d,
                         u1 * np.cos(s[2]) - grav + d, u2 + d])

    def fused_rhs(t: float, s: np.ndarray) -> np.ndarray:
        return _numpy_loop.rhs(s, t, g.x.K, g.z.K, grav)

    out = {}
    for name, fun, n in (("library", library_rhs, 1), ("fused", fused_rhs, n_traj)):
        steps = 0
        t0 = time.perf_counter()
        for i in range(n):
            sol = solve_ivp(fun, (0.0, t_final), x0[i], method="RK45", rtol=1e-8)
            steps += len(sol.t) - 1
        wall = time.perf_counter() - t0
        # per-trajectory cost expressed on the fixed 1 ms grid (the work (a) does), and
        # scipy's own accepted adaptive steps per second
        out[name] = {"tps": n * round(t_final / dt) / wall, "own": steps / wall,
                     "per_traj": wall / n, "steps_per_traj": steps / n}
    return out


#: the gradient variants: (what, compiler options: "fast" = the rollout's, "older" = the
#: rollout's with XLA's older loop emitters, None = XLA's defaults)
GRADIENT_VARIANTS = {"forward": ("loss", "fast"), "jacfwd": ("jacfwd", "fast"),
                     "jacfwd_older": ("jacfwd", "older"), "grad": ("grad", "fast"),
                     "stages": ("stages", "fast"),
                     "forward_default": ("loss", None), "jacfwd_default": ("jacfwd", None),
                     "grad_default": ("grad", None)}


def gradient_block(B: int, block: int) -> int:
    """The block of the gradient benchmarks: (a)'s, or the batch per device if smaller (one
    block per device, no padding)."""
    return min(block, max(B // len(jax.devices()), 1))


#: the block of ``adjoint="stages"``'s gradient: its rollouts run one after the other on each
#: device (unrolled, see ``fasjax._rollout.MAX_UNROLLED_BLOCKS``), and at 1024 trajectories a
#: block its gradient costs less per trajectory than at (a)'s 2048 in one process with two
#: devices (fewer of its fused loops are split across the cores), where the forward rollout
#: is fastest at 2048
STAGES_BLOCK = 1024


def bench_gradient(cfg: fj.Config, B: int, t_final: float, dt: float, block: int,
                   variants: tuple[str, ...] = tuple(GRADIENT_VARIANTS),
                   rounds: int = 3) -> dict:
    """Wall time of one forward rollout of a loss and of its gradient (jacfwd over the 7
    design parameters; reverse mode, JAX's through checkpointed chunks and the structured
    adjoint ``adjoint="stages"``), compiled with the rollout's CPU options (as
    ``simulate_batch`` and the tuner compile; jacfwd also with XLA's older loop emitters,
    ``xla_cpu_use_fusion_emitters=False``, for comparison with the newer ones) and with
    XLA's default options.

    All variants are compiled first, then timed in ``rounds`` interleaved rounds (each round
    runs every variant once), so that a slow spell of this shared machine hits all of them;
    the median per variant is returned, and the single runs under ``"runs"``."""
    n_steps = round(t_final / dt)
    scen = fj.make_scenarios(cfg, initial_states(B), dtype=np.float32)
    blk = gradient_block(B, block)

    def loss(p: jax.Array, adjoint: str = "checkpoint") -> jax.Array:
        opts = fj.Options(n_steps=n_steps, diagnostics="basic",
                          block=min(blk, STAGES_BLOCK) if adjoint == "stages" else blk,
                          adjoint=adjoint)
        g = fj.design_gains(p[:4], p[4:6], mu=cfg.mu, epsilon=jnp.exp(p[6]),
                            rho=jnp.asarray(cfg.rho, jnp.float32))
        shared = fj.make_shared(cfg, dt, gains=g, dtype=np.float32)
        m, _ = fj.rollout(shared, scen, opts)
        return jnp.mean(m["rms_ex"] ** 2 + m["rms_ez"] ** 2)

    p0 = jnp.asarray(list(cfg.x_poles) + list(cfg.z_poles) + [np.log(cfg.epsilon)], jnp.float32)
    options = {"fast": dict(CPU_COMPILER_OPTIONS), None: None,
               "older": dict(CPU_COMPILER_OPTIONS, xla_cpu_use_fusion_emitters=False)}
    what = {"loss": loss, "jacfwd": jax.jacfwd(loss), "grad": jax.grad(loss),
            "stages": jax.grad(lambda p: loss(p, "stages"))}
    fns = {}
    for name in variants:
        f, opt = what[GRADIENT_VARIANTS[name][0]], options[GRADIENT_VARIANTS[name][1]]
        fns[name] = jax.jit(f) if opt is None else jax.jit(f, compiler_options=opt)
        jax.block_until_ready(fns[name](p0))
    runs: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(p0))
            runs[name].append(time.perf_counter() - t0)
    out: dict = {name: float(np.median(r)) for name, r in runs.items()}
    out["runs"] = runs
    out["block"] = blk
    out["stages_block"] = min(blk, STAGES_BLOCK)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes, to check it runs")
    ap.add_argument("--batch", type=int, default=None)
    ap.add_argument("--block", type=int, default=2048)
    ap.add_argument("--t-final", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-part", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "rollout.json"))
    args = ap.parse_args()
    B = args.batch or (512 if args.quick else 10_000)
    t_final = args.t_final or (2.0 if args.quick else 20.0)
    dt = 1e-3
    if args.child_part:
        return child_part(*args.child_part, B, t_final, dt, args.block)
    cfg = fj.paper_setup()
    print(f"devices: {jax.devices()}  (B = {B}, {t_final:g} s, dt = {dt:g}, float32, RK4)")
    a = bench_jax(cfg, B, t_final, dt, args.block)
    print(f"(a) fasjax batched rollout : {a['tps']:.3g} traj-steps/s  (run {a['run']:.2f} s, "
          f"compile {a['compile']:.2f} s, failed {a['failed']}; one process, "
          f"{len(jax.devices())} devices)")
    dflt = bench_defaults(cfg, B, t_final, dt, args.block, rounds=1 if args.quick else 3)
    print(f"(a) with fj.simulate_batch's default diagnostics (\"lyapunov\", the x-channel ones "
          f"every {DEFAULT_DIAGNOSTICS_EVERY} steps): {dflt['batch_default']:.3g} "
          f"traj-steps/s against {dflt['batch_basic']:.3g} with \"basic\": "
          f"{dflt['batch_ratio']:.2f} of it (target >= {TARGET_DEFAULT_RATIO:.2f}; "
          "interleaved runs, the best of each)")
    print(f"    fj.simulate (one trajectory saved every step), its default (\"full\", every "
          f"step) against \"basic\": {dflt['single_default']:.3g} against "
          f"{dflt['single_basic']:.3g} steps/s, {dflt['single_ratio']:.2f} of it (target >= "
          f"{TARGET_DEFAULT_RATIO:.2f})")
    ap_ = bench_per_core(B, t_final, dt, args.block) if len(schedulable_cpus()) > 1 else None
    if ap_ is not None:
        print(f"(a') the same, one pinned single-device process per core: {ap_['tps']:.3g} "
              f"traj-steps/s ({ap_['processes']} processes, run {ap_['run']:.2f} s; how "
              "`fasjax sweep` runs on a CPU host)")
    nb = 200 if not args.quick else 50
    b = bench_numpy(cfg, B, dt, nb, metrics=False)
    bm = bench_numpy(cfg, B, dt, nb, metrics=True)
    print(f"(b) NumPy vectorised RK4   : {b:.3g} traj-steps/s bare closed loop, {bm:.3g} "
          "keeping the same per-trajectory metrics as (a)")
    c = bench_scipy(cfg, 2 if args.quick else 3, t_final, dt)
    for name, label in (("library", "fj.make_controller on NumPy"),
                        ("fused", "hand-fused NumPy closed loop")):
        r = c[name]
        print(f"(c) scipy solve_ivp RK45, {label}: {r['tps']:.3g} traj-steps/s on the 1 ms "
              f"grid ({r['per_traj']:.2f} s per trajectory, {r['steps_per_traj']:.0f} "
              f"adaptive steps, {r['own']:.3g} of its own steps/s)")
    rollout_rss = peak_rss_gb()
    # the gradient's cost relative to the forward rollout depends on the batch: at B = 256
    # each step's fixed costs (some 40 kernel launches forward, several hundred backward)
    # dominate; at 2048 trajectories per device the forward rollout runs near (a)'s speed
    gB = 64 if args.quick else 256
    rounds = 1 if args.quick else 3
    gr = bench_gradient(cfg, gB, t_final, dt, args.block, rounds=rounds)
    f, fd = gr["forward"], gr["forward_default"]
    print(f"gradient timings: medians of {rounds} interleaved rounds; the gradient's rollout "
          f"uses (a)'s block ({args.block}) or the batch per device if smaller")
    print(f"gradient, B = {gB} (blocks of {gr['block']}), with the rollout's CPU options: "
          f"forward {f:.2f} s, jacfwd "
          f"{gr['jacfwd']:.2f} s ({gr['jacfwd'] / f:.1f}x; {gr['jacfwd_older']:.2f} s = "
          f"{gr['jacfwd_older'] / f:.1f}x with XLA's older loop emitters), grad "
          f"{gr['grad']:.2f} s ({gr['grad'] / f:.1f}x), grad with adjoint=\"stages\" "
          f"{gr['stages']:.2f} s ({gr['stages'] / f:.1f}x)")
    print(f"gradient, B = {gB}, with XLA's default options: forward {fd:.2f} s, jacfwd "
          f"{gr['jacfwd_default']:.2f} s ({gr['jacfwd_default'] / fd:.1f}x), grad "
          f"{gr['grad_default']:.2f} s ({gr['grad_default'] / fd:.1f}x)")
    lB = (256 if args.quick else 2048) * len(jax.devices())
    lg = bench_gradient(cfg, lB, t_final, dt, args.block,
                        ("forward", "jacfwd", "grad", "stages"), rounds=rounds)
    lf = lg["forward"]
    print(f"gradient, B = {lB} ({lB // len(jax.devices())} per device, blocks of "
          f"{lg['block']}), with the "
          f"rollout's CPU options: forward {lf:.2f} s ({lB * round(t_final / dt) / lf:.3g} "
          f"traj-steps/s), jacfwd {lg['jacfwd']:.2f} s "
          f"({lg['jacfwd'] / lf:.1f}x), grad {lg['grad']:.2f} s ({lg['grad'] / lf:.1f}x), "
          f"grad with adjoint=\"stages\" (blocks of {lg['stages_block']}) {lg['stages']:.2f} s "
          f"({lg['stages'] / lf:.2f}x)")
    print("  single runs (s): " + "; ".join(
        f"{k} " + ", ".join(f"{v:.2f}" for v in r) for k, r in lg["runs"].items()))
    best_small = min(gr["jacfwd"], gr["jacfwd_older"], gr["grad"], gr["stages"]) / f
    best = min(lg["jacfwd"], lg["grad"], lg["stages"]) / lf
    if ap_ is not None:
        print(f"ratios of (a'): a'/b = {ap_['tps'] / b:.1f} against the bare loop, "
              f"{ap_['tps'] / bm:.1f} against the loop with metrics; a'/c = "
              f"{ap_['tps'] / c['library']['tps']:.0f} (library controller), "
              f"{ap_['tps'] / c['fused']['tps']:.0f} (hand-fused loop)")
    print(f"ratios: a/b = {a['tps'] / b:.1f} against the bare loop, {a['tps'] / bm:.1f} "
          f"against the loop with metrics (target >= 10), with the default diagnostics "
          f"{dflt['batch_default'] / b:.1f} and {dflt['batch_default'] / bm:.1f}; a/c = "
          f"{a['tps'] / c['library']['tps']:.0f} against the library controller, "
          f"{a['tps'] / c['fused']['tps']:.0f} against the hand-fused loop (target >= 2000; "
          f"per trajectory of the same horizon); compile {a['compile']:.1f} s (target <= 10); "
          f"best gradient {best:.1f}x the forward rollout compiled the same way at B = {lB}, "
          f"{best_small:.1f}x at B = {gB} (target <= 5); "
          f"a = {a['tps']:.3g} (target >= 1.5e7)")
    print(f"peak memory (max RSS of this process): {rollout_rss:.2f} GB through (a), (b) and "
          f"(c); {peak_rss_gb():.2f} GB with the gradients")
    steps = f"{B} trajectories of {t_final:g} s"
    rows = [
        {"what": f"batched rollout, {steps}, metrics only", "value":
         f"{a['tps']:.3g} traj-steps/s", "target": ">= 1.5e7"},
        {"what": "against the same loop as NumPy-vectorised RK4 (with metrics)",
         "value": f"{a['tps'] / bm:.1f}x", "target": ">= 10x"},
        {"what": "against scipy's solve_ivp (RK45, rtol 1e-8), library controller",
         "value": f"{a['tps'] / c['library']['tps']:.0f}x", "target": ">= 2000x"},
        {"what": "compile time of the batched rollout", "value": f"{a['compile']:.1f} s",
         "target": "<= 10 s"},
        {"what": "fj.simulate_batch's default diagnostics against \"basic\"",
         "value": f"{dflt['batch_ratio']:.2f}", "target": f">= {TARGET_DEFAULT_RATIO:.2f}"},
        {"what": "fj.simulate's default diagnostics against \"basic\"",
         "value": f"{dflt['single_ratio']:.2f}", "target": f">= {TARGET_DEFAULT_RATIO:.2f}"},
        {"what": f"best gradient against the forward rollout, B = {lB}",
         "value": f"{best:.1f}x", "target": "<= 5x"},
        {"what": "peak memory with the gradients", "value": f"{peak_rss_gb():.2f} GB",
         "target": ""}]
    if ap_ is not None:
        rows.insert(1, {"what": "the same, one pinned single-device process per core",
                        "value": f"{ap_['tps']:.3g} traj-steps/s", "target": ""})
    out = pathlib.Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "benchmark": "rollout", "quick": args.quick, "machine": _side_by_side.machine(),
        "cores": os.cpu_count(), "command": "python benchmarks/rollout.py"
        + (" --quick" if args.quick else ""), "rows": rows}, indent=1) + "\n")
    print(f"written: {out}")


if __name__ == "__main__":
    main()
