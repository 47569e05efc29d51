"""Benchmark of the tuner: gradient cost, peak memory, and a default ``fasjax tune``.

    PYTHONPATH=. python benchmarks/tuning.py            # full (a quiet machine, ~15 min)
    PYTHONPATH=. python benchmarks/tuning.py --quick    # small sizes, a minute or two

Prints, in one run:
1. the cost of one gradient relative to one forward rollout of the same batch, for each
   gradient mode ("forward": jacfwd over theta; "forward_K": jacfwd over the 6 gains K chained
   through the design; "reverse": value_and_grad with jax.checkpoint per chunk), with the
   largest relative difference between the modes' gradients (target: <= 5x);
2. the peak resident memory (resource.getrusage in a fresh subprocess per mode) of a forward
   rollout and of each gradient for B = 256 and 2*10^4 steps (target: <= 1 GB);
3. the wall time of ``fasjax tune examples/tune_default.toml`` to convergence (target: <= 10
   minutes).
The CPU backend gets one device per core (as ``fasjax`` does).
"""

from __future__ import annotations

import argparse
import json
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


def tune_wall_time(quick: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "fasjax", "tune"]
        if quick:
            spec = pathlib.Path(tmp) / "quick.toml"
            spec.write_text("[train]\nbatch = 16\n[test]\nbatch = 32\nsection5_t_final = 4.0\n"
                            "[simulation]\nt_final = 4.0\n[optimizer]\niterations = 20\n")
            label = "a reduced spec (B = 16, 4 s, 20 iterations: --quick)"
        else:
            spec = ROOT / "examples" / "tune_default.toml"
            label = "examples/tune_default.toml (the defaults)"
        cmd += [str(spec), "--out", str(pathlib.Path(tmp) / "out"), "--no-progress"]
        t = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT,
                             env=dict(os.environ, PYTHONPATH=str(ROOT)), check=False)
        wall = time.perf_counter() - t
        print(f"\n[fasjax tune] with {label}: {wall:.0f} s wall (exit status "
              f"{out.returncode})")
        if out.returncode == 0:
            comp = json.loads((pathlib.Path(tmp) / "out" / "comparison.json").read_text())
            tr = comp["train"]
            print(f"   stopped: {tr['stop_reason']} after {tr['iterations']} iterations; best "
                  f"training loss {tr['best_loss']:.5g}; phases (s): "
                  + ", ".join(f"{k} {v:.0f}" for k, v in comp["seconds"].items()))
            print("   " + comp["verdict"].replace("\n", "\n   "))
        else:
            print(out.stderr[-2000:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes for a quick check")
    ap.add_argument("--skip", nargs="*", default=(), choices=("cost", "memory", "tune"))
    ap.add_argument("--_memory", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._memory:
        _memory_child(args._memory[0], int(args._memory[1]), int(args._memory[2]))
        return
    if args.quick:
        batch, t_final, repeats, mem_batch, mem_steps = 32, 2.0, 3, 32, 2000
    else:
        batch, t_final, repeats, mem_batch, mem_steps = 256, 10.0, 5, 256, 20000
    print(f"tuning benchmark ({'quick' if args.quick else 'full'}), {os.cpu_count()} cores")
    # memory first: a child's ru_maxrss starts from the parent's RSS at fork, so the parent
    # must not have run JAX yet
    if "memory" not in args.skip:
        peak_memory(mem_batch, mem_steps)
    if "cost" not in args.skip:
        gradient_cost(batch, t_final, repeats)
    if "tune" not in args.skip:
        tune_wall_time(args.quick)


if __name__ == "__main__":
    main()
