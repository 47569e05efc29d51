"""Benchmark of ``fasjax sweep``, in two sections printed by one run.

    python benchmarks/sweep.py            # both sections, full sizes (a quiet machine)
    python benchmarks/sweep.py --quick    # small sizes, to check that it works
    python benchmarks/sweep.py --section families   # (or overhead) one section only

"overhead": throughput with chunking and I/O against the bare batched rollout on the same
batch, the overhead ratio, peak memory at two sizes, and the extrapolated time of 10^6
paper-length trajectories. ``fasjax sweep`` runs as its default does (one pinned
single-device worker process per core on a CPU host) and with ``--workers 1`` (one process,
one JAX CPU device per core); the bare rollout runs both ways too, so that the overhead of
chunking and I/O is measured like for like beside the overhead against the core benchmark's
single-process rollout.

"families": ``examples/sweep_paper.toml`` with each of its families alone, without
``[families.sensor_noise]``, and whole (one controller, 16384 samples), side by side with the
bare per-core rollout of the core benchmark's spec (measured first and last, the faster
counting): the steady throughput of each; the compile time of its first chunk (JAX's
tracing, lowering and XLA compilation in the worker, from its run record); the full spec's
rate against the same spec without sensor noise (target >= 80 %; these two run three times
each, in turn, and the faster run of each counts); the compile time of the first chunk of
each example spec ``sweep_*.toml`` as it is, all its controllers, its samples cut to two
chunks (the fastest of three fresh compilations; target <= 10 s); that of a second run from
the persistent compilation cache; and the extrapolated time of 10^6 rollouts of the example
spec.

Every measurement runs in its own subprocess (peak memory from ``resource.getrusage``), with
the persistent compilation cache off unless stated, so that every compile time is a first
compilation.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import resource
import subprocess
import sys
import tempfile
import time
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import _side_by_side  # noqa: E402

from fasjax.sweep import parse_spec  # noqa: E402
from fasjax.sweep.workers import schedulable_cpus  # noqa: E402

TARGET_OVERHEAD = 0.10
TARGET_MEMORY_MB = 2048
TARGET_MILLION_MIN = 20.0
TARGET_NOISE_RATIO = 0.80
TARGET_COMPILE_S = 10.0
EXAMPLES = ROOT / "examples"

SPEC = """
name = "benchmark"
samples = {samples}
horizon = {horizon}
dt = {dt}
precision = "float32"
seed = 0
chunk_size = {chunk}
block = {block}
diagnostics = "{diagnostics}"
diagnostics_every = {diagnostics_every}
worst = 0
controllers = ["fas"]
[setup]
disturbance = "paper"
[families.sinusoid]
amplitude = [0.0, 0.05]
frequency = [0.5, 6.0]
[families.initial_state]
scale = [0.05, 0.05, 0.02, 0.05, 0.05, 0.0]
"""


def _rss_mb(who: int) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def child_sweep(spec: str, out: str, workers: str, cache: str | None = None) -> None:
    """Run ``fasjax sweep`` in this process (``--workers``), with the persistent compilation
    cache in the folder ``cache`` or off (its workers inherit the choice); print wall time,
    the run records and peak memory (this process, and its largest worker process)."""
    from fasjax._compile_cache import enable_compilation_cache
    from fasjax.cli import main

    enable_compilation_cache(cache, enabled=bool(cache))

    t0 = time.perf_counter()
    rc = main(["sweep", spec, "--out", out, "--quiet", "--workers", workers])
    wall = time.perf_counter() - t0
    records = [json.loads(p.read_text())
               for p in sorted((pathlib.Path(out) / "runs").glob("process-*.json"))]
    print(json.dumps({"rc": rc, "wall_s": wall, "records": records,
                      "maxrss_mb": _rss_mb(resource.RUSAGE_SELF),
                      "worker_maxrss_mb": _rss_mb(resource.RUSAGE_CHILDREN)}))


def child_bare(spec_path: str, part: str, barrier: str) -> None:
    """The bare batched rollout (fj.rollout, shard_map over this process's devices) of the
    same batch, or of its part ``I/N``; each timed call starts once all N parts are ready
    for it (file barriers in the folder ``barrier``); the better of two timed calls."""
    index, count = (int(v) for v in part.split("/"))
    if count > 1:
        _side_by_side.pin(index)
    import jax
    import numpy as np

    import fasjax as fj
    from fasjax.controllers import get_controller
    from fasjax.sweep import draw_chunk, load_spec
    from fasjax.sweep.runner import rollout_options

    spec = load_spec(spec_path)
    mine = [c for c in range(spec.n_chunks) if c % count == index]
    draws = [draw_chunk(spec, c) for c in mine]
    cat = lambda *a: np.concatenate(a)  # noqa: E731
    x0s = cat(*(d.x0s for d in draws))
    dist = jax.tree_util.tree_map(cat, *(d.disturbances for d in draws))
    cfg = spec.config(0)
    shared = fj.make_shared(cfg, spec.dt, controller=get_controller("fas", cfg),
                            dtype=np.float32)
    scen = fj.make_scenarios(cfg, x0s, dist, dtype=np.float32)
    opts = rollout_options(spec, cfg)
    times, cpu = [], []
    for i in range(3):  # the first call compiles; then the better of two
        if i >= 1 and count > 1:
            _side_by_side.barrier(barrier, f"ready{i}", index, count)
        t0, c0 = time.perf_counter(), time.process_time()
        metrics, _ = fj.rollout(shared, scen, opts)
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    best = 1 + int(times[2] < times[1])
    print(json.dumps({"first_s": times[0], "wall_s": times[best], "cpu_s": cpu[best],
                      "compile_s": times[0] - times[best],
                      "n": int(x0s.shape[0]),
                      "devices": len(jax.local_devices()),
                      "maxrss_mb": _rss_mb(resource.RUSAGE_SELF)}))


def _no_cache_env() -> dict[str, str]:
    """This process's environment with the persistent compilation cache off."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    return dict(env, FASJAX_COMPILATION_CACHE="0", PYTHONPATH=str(ROOT))


def _child(args: list[str]) -> dict:
    env = _no_cache_env()
    env.setdefault("JAX_NUM_CPU_DEVICES", str(os.cpu_count() or 1))
    proc = subprocess.run([sys.executable, __file__, *args], env=env,
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        sys.exit(f"benchmark child {args[0]} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _bare_per_core(spec: pathlib.Path, n: int, barrier: pathlib.Path) -> dict:
    """The bare rollout in n pinned single-device processes side by side (as the sweep's
    workers run), each on its share of the chunks; their trajectories per second add up."""
    barrier.mkdir()
    outs = _side_by_side.run_children(
        [[__file__, "--child-bare", str(spec), f"{i}/{n}", str(barrier)] for i in range(n)],
        dict(_side_by_side.per_core_env(), **_no_cache_env()), "--child-bare (per core)")
    # side by side their rates add up, as the sweep's workers' do (with a few chunks the
    # shares differ: 3 chunks against 2 for 10^4 in chunks of 2048)
    n = sum(o["n"] for o in outs)
    rate = sum(o["n"] / o["wall_s"] for o in outs)
    return {"wall_s": n / rate, "cpu_s": sum(o["cpu_s"] for o in outs), "n": n,
            "maxrss_mb": max(o["maxrss_mb"] for o in outs),
            "compile_s": max(o["compile_s"] for o in outs)}


def _steady(full: dict, chunk: int) -> tuple[float, float | None, float]:
    """Steady-state trajectories/s (after each process's first chunk; processes side by side
    add up), trajectories per CPU-second, and the wall time before the steady state."""
    rate, later_all, cpu_all, fixed = 0.0, 0, 0.0, 0.0
    for rec in full["records"]:
        n = rec["rollouts"]
        later = n - min(chunk, n)
        if rec.get("first_chunk_s") is None:  # a share of blocks: no steady state apart
            rate += n / rec["wall_s"]
            continue
        steady_s = rec["wall_s"] - rec["first_chunk_s"]
        rate += later / steady_s if later and steady_s > 0 else n / rec["wall_s"]
        later_all += later
        cpu_all += rec["cpu_s"] - rec["first_chunk_cpu_s"]
    total = sum(r["rollouts"] for r in full["records"])
    fixed = full["wall_s"] - total / rate  # start-up, compile, summary
    return rate, (later_all / cpu_all if cpu_all > 0 else None), fixed


def _example_sections(path: pathlib.Path) -> tuple[str, dict[str, str]]:
    """An example spec's text cut into its head (top-level keys and ``[setup]``) and its
    ``[families.NAME]`` sections, by name (comments kept)."""
    text = path.read_text()
    head, *rest = re.split(r"(?m)^(?=\[families\.)", text)
    families = {}
    for block in rest:
        name = re.match(r"\[families\.(\w+)\]", block).group(1)
        families[name] = block
    return head, families


def _spec_with(head: str, blocks: list[str], **top: Any) -> str:
    """A spec from an example's head with some top-level values replaced, and the family
    sections ``blocks``."""
    for key, value in top.items():
        line = f"{key} = {json.dumps(value)}"
        head, n = re.subn(rf"(?m)^{key}\s*=.*?(?=\s*(#|$))", line, head, count=1)
        if not n:
            head = line + "\n" + head
    return head + "".join(blocks)


def _steady_rate(full: dict, chunk: int) -> tuple[float, float]:
    """Steady trajectories/s of a sweep child (its workers add up) and its fixed time."""
    rate, _, fixed = _steady(full, chunk)
    return rate, fixed


def _compile_s(full: dict) -> float:
    """The longest time a worker of a sweep child spent tracing, lowering and compiling
    (or loading from the persistent cache); the workers compile side by side."""
    return max(r.get("compile_s", float("nan")) for r in full["records"])


def families_section(a: argparse.Namespace) -> list[dict[str, str]]:
    """Each family of ``examples/sweep_paper.toml`` alone, the spec without sensor noise and
    whole, against the bare per-core rollout; compile times; the 10^6 extrapolation. Returns
    the headline rows (what, value, target) for the JSON record."""
    head, fams = _example_sections(EXAMPLES / "sweep_paper.toml")
    samples = a.samples or (1024 if a.quick else 16_384)
    top: dict[str, Any] = dict(samples=samples, controllers=["fas"], worst=0)
    if a.quick:
        top.update(horizon=a.horizon or 2.0, chunk_size=256, block=128)
    elif a.horizon:
        top["horizon"] = a.horizon
    head_spec = parse_spec(_spec_with(head, [], **top))
    chunk, steps = head_spec.chunk_size, head_spec.n_steps
    no_noise = [f for f in fams if f != "sensor_noise"]
    variants = [(f"[families.{f}] alone", [f]) for f in fams]
    variants += [("the example without [families.sensor_noise]", no_noise),
                 ("the whole example spec", list(fams))]
    cores = len(schedulable_cpus())
    rows = []
    with tempfile.TemporaryDirectory(prefix="fasjax-bench-") as tmp:
        tmp = pathlib.Path(tmp)
        base = tmp / "bare.toml"  # the core benchmark's spec at the example's options
        base.write_text(SPEC.format(
            samples=samples, horizon=head_spec.horizon, dt=head_spec.dt, chunk=chunk,
            block=head_spec.block, diagnostics=head_spec.diagnostics,
            diagnostics_every=head_spec.diagnostics_every))
        def bare_run(tag: str) -> dict:
            return (_bare_per_core(base, cores, tmp / f"barrier-{tag}") if cores > 1
                    else _child(["--child-bare", str(base), "0/1", str(tmp)]))

        bare = bare_run("first")
        specs = []
        for i, (name, chosen) in enumerate(variants):
            specs.append(tmp / f"variant{i}.toml")
            specs[-1].write_text(_spec_with(head, [fams[f] for f in chosen], **top))
            rows.append((name, _child(["--child-sweep", str(specs[-1]), str(tmp / f"out{i}"),
                                       "auto"])))
        # the target's ratio: the spec without sensor noise and whole, run again in turn, the
        # faster run of each kept, so that a change of load between two runs cannot decide it
        for r in range(2):
            for i in (len(variants) - 2, len(variants) - 1):
                again = _child(["--child-sweep", str(specs[i]), str(tmp / f"again{r}-{i}"),
                                "auto"])
                if _steady_rate(again, chunk)[0] > _steady_rate(rows[i][1], chunk)[0]:
                    rows[i] = (rows[i][0], again)
        last = bare_run("last")  # the column's reference, measured again at the end
        if last["n"] / last["wall_s"] > bare["n"] / bare["wall_s"]:
            bare = last
        whole = tmp / f"variant{len(variants) - 1}.toml"
        cache = tmp / "jax-cache"
        warm = [_child(["--child-sweep", str(whole), str(tmp / f"cached{j}"), "auto",
                        "--child-cache", str(cache)]) for j in range(2)][1]
        # each example spec as it is, its samples cut to two chunks and its horizon to 2 s
        # (the length of a scan does not change its program); compiled afresh in turn
        # several times, the fastest counting: a compile is one thread's work, and another
        # load on the host stretches it
        compiled: dict[str, list[dict]] = {}
        for path in sorted(EXAMPLES.glob("sweep_*.toml")) * (1 if a.quick else 3):
            text = re.sub(r'gains = "(?!printed|stated)([^"]+)"',
                          lambda m: f'gains = "{(EXAMPLES / m.group(1)).as_posix()}"',
                          path.read_text())
            ex = parse_spec(text, EXAMPLES)
            cut = dict(samples=min(ex.samples, 2 * ex.chunk_size), worst=0, horizon=2.0)
            spec = tmp / path.name
            spec.write_text(_spec_with(text, [], **cut))
            runs = compiled.setdefault(path.name, [])
            runs.append(_child(["--child-sweep", str(spec),
                                str(tmp / f"{path.stem}-{len(runs)}"), "auto"]))
    bare_rate = bare["n"] / bare["wall_s"]
    print(f"examples/sweep_paper.toml by family: {samples} samples x {steps} steps "
          f"({head_spec.horizon:g} s, dt {head_spec.dt:g} s), one controller (fas), "
          f"{head_spec.diagnostics} diagnostics every {head_spec.diagnostics_every} steps, "
          f"chunk {chunk}, block {head_spec.block}, {cores} CPU cores, the default worker "
          "processes; steady state after each worker's first chunk")
    print(f"  {'':<46s} {'traj/s':>9s} {'traj-steps/s':>13s} {'vs bare':>8s} "
          f"{'compile (s)':>12s}")
    print(f"  {'bare rollout (core spec), pinned per core':<46s} {bare_rate:9.1f} "
          f"{bare_rate * steps:13.3g} {1.0:8.2f} {bare['compile_s']:12.1f}")
    rates = {}
    for name, out in rows:
        rate, fixed = _steady_rate(out, chunk)
        rates[name] = (rate, fixed)
        print(f"  {name:<46s} {rate:9.1f} {rate * steps:13.3g} {rate / bare_rate:8.2f} "
              f"{_compile_s(out):12.1f}")
    full_rate, full_fixed = rates[variants[-1][0]]
    ratio = full_rate / rates[variants[-2][0]][0]
    print(f"  the whole spec at {ratio:.2f} of the rate without sensor noise (target >= "
          f"{TARGET_NOISE_RATIO:.2f})")
    fastest = {name: min(_compile_s(out) for out in runs) for name, runs in compiled.items()}
    each = ", ".join(
        f"{name} {fastest[name]:.1f} s (of {' / '.join(f'{_compile_s(o):.1f}' for o in runs)})"
        for name, runs in compiled.items())
    print(f"  first chunk's compile time (tracing, lowering, XLA; the slowest worker; target "
          f"<= {TARGET_COMPILE_S:.0f} s), each example spec as it is (all its controllers): "
          f"{each}; a second run of the whole spec (one controller) "
          f"with the persistent cache {_compile_s(warm):.1f} s "
          f"({min(r.get('compile_cache_hits', 0) for r in warm['records'])} cache hits per "
          "worker)")
    million = (full_fixed + 1e6 / full_rate) / 60
    print(f"  extrapolated 10^6 rollouts of the example spec: "
          f"{million:.1f} min (start-up, compile and summary "
          f"{full_fixed:.1f} s; target <= {TARGET_MILLION_MIN:.0f} min)")
    _load_warning()
    return [
        {"what": "examples/sweep_paper.toml against the same spec without sensor noise",
         "value": f"{ratio:.2f}", "target": f">= {TARGET_NOISE_RATIO:.2f}"},
        {"what": "examples/sweep_paper.toml, steady rate",
         "value": f"{full_rate:.1f} traj/s ({full_rate / bare_rate:.2f} of the bare rollout)",
         "target": ""},
        {"what": "first chunk's compile time, " + " / ".join(compiled) + " (fastest of "
                 f"{len(next(iter(compiled.values())))})",
         "value": " / ".join(f"{v:.1f} s" for v in fastest.values()),
         "target": f"<= {TARGET_COMPILE_S:.0f} s"},
        {"what": "first chunk's compile time, sweep_paper.toml from the persistent cache",
         "value": f"{_compile_s(warm):.1f} s", "target": f"<= {TARGET_COMPILE_S:.0f} s"},
        {"what": f"10^6 rollouts of sweep_paper.toml ({head_spec.horizon:g} s), "
                 "extrapolated",
         "value": f"{million:.1f} min", "target": f"<= {TARGET_MILLION_MIN:.0f} min"}]


def _load_warning() -> None:
    if os.getloadavg()[0] > (os.cpu_count() or 1) + 0.5:
        print(f"  warning: load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: "
              "other work shared the machine; compare the CPU-time figures")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a small size (checks that it works)")
    p.add_argument("--section", choices=("all", "overhead", "families"), default="all",
                   help="which section to run (default both)")
    p.add_argument("--samples", type=int, help="trajectories (default 10^4 for the overhead "
                   "section, 16384 for the families; quick 512, 1024)")
    p.add_argument("--horizon", type=float, help="s (default 20; quick 2)")
    p.add_argument("--dt", type=float, default=1e-3, help="s (default 1e-3)")
    p.add_argument("--chunk-size", type=int, help="trajectories per chunk (default 2048)")
    p.add_argument("--block", type=int, help="trajectories per block (default 1024)")
    p.add_argument("--diagnostics-every", type=int, default=10,
                   help="x-channel diagnostics every n-th step (default 10, as the example spec)")
    p.add_argument("--diagnostics", default="lyapunov", choices=("basic", "lyapunov", "full"),
                   help="metrics computed (default lyapunov: the Theorem 1 check in x too)")
    p.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "sweep.json"),
                   help="where the headline figures are written (default "
                        "benchmarks/results/sweep.json)")
    p.add_argument("--child-sweep", nargs=3, help=argparse.SUPPRESS)
    p.add_argument("--child-cache", help=argparse.SUPPRESS)
    p.add_argument("--child-bare", nargs=3, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child_sweep:
        return child_sweep(*a.child_sweep, cache=a.child_cache)
    if a.child_bare:
        return child_bare(*a.child_bare)
    rows: list[dict[str, str]] = []
    if a.section in ("all", "overhead"):
        rows += overhead_section(a)
    if a.section in ("all", "families"):
        rows += families_section(a)
    out = pathlib.Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "benchmark": "sweep", "quick": a.quick, "section": a.section,
        "machine": _side_by_side.machine(), "cores": len(schedulable_cpus()),
        "load_average": round(os.getloadavg()[0], 1),
        "command": " ".join(["python", "benchmarks/sweep.py", *sys.argv[1:]]),
        "rows": rows}, indent=1) + "\n")
    print(f"written: {out}")


def overhead_section(a: argparse.Namespace) -> list[dict[str, str]]:
    """The sweep against the bare rollout of the same batch (chunking and I/O). Returns the
    headline rows (what, value, target) for the JSON record."""
    samples = a.samples or (512 if a.quick else 10_000)
    horizon = a.horizon or (2.0 if a.quick else 20.0)
    chunk = a.chunk_size or (128 if a.quick else 2048)
    block = a.block or (64 if a.quick else 1024)
    steps = round(horizon / a.dt)
    cores = len(schedulable_cpus())
    with tempfile.TemporaryDirectory(prefix="fasjax-bench-") as tmp:
        tmp = pathlib.Path(tmp)
        specs = {}
        for n in (max(samples // 4, chunk), samples):
            specs[n] = tmp / f"spec_{n}.toml"
            specs[n].write_text(SPEC.format(samples=n, horizon=horizon, dt=a.dt, chunk=chunk,
                                            block=block, diagnostics=a.diagnostics,
                                            diagnostics_every=a.diagnostics_every))
        bare = _child(["--child-bare", str(specs[samples]), "0/1", str(tmp)])
        bare_pc = _bare_per_core(specs[samples], cores, tmp / "barrier") if cores > 1 else bare
        small = _child(["--child-sweep", str(specs[min(specs)]), str(tmp / "small"), "auto"])
        full = _child(["--child-sweep", str(specs[samples]), str(tmp / "full"), "auto"])
        one = _child(["--child-sweep", str(specs[samples]), str(tmp / "one"), "1"]) \
            if cores > 1 else full
    n_workers = len(full["records"])
    rate, cpu_rate, fixed_s = _steady(full, chunk)
    rate1, cpu_rate1, _ = _steady(one, chunk)
    million_min = (fixed_s + 1e6 / rate) / 60.0
    print(f"fasjax sweep benchmark: {samples} trajectories x {steps} steps ({horizon:g} s, "
          f"dt {a.dt:g} s, float32, {a.diagnostics} diagnostics every {a.diagnostics_every} "
          f"steps), {cores} CPU cores, chunk {chunk}, block {block}")

    def line(name: str, r: float, cpu_r: float | None) -> None:
        print(f"  {name:<58s} {r:8.1f} traj/s ({r * steps:.3g} traj-steps/s; "
              f"{cpu_r or float('nan'):.1f} traj per CPU-second)")

    def overhead(name: str, r: float, cpu_r: float | None, base: dict) -> None:
        wall = base["n"] / base["wall_s"] / r - 1.0
        cpu = base["n"] / base["cpu_s"] / cpu_r - 1.0 if cpu_r else float("nan")
        print(f"    {name}: {100 * wall:+.1f} % in wall time, {100 * cpu:+.1f} % in CPU time")

    line(f"bare rollout, one process, {bare['devices']} devices (fj.rollout):",
         bare["n"] / bare["wall_s"], bare["n"] / bare["cpu_s"])
    line(f"bare rollout, {cores} pinned one-device processes:",
         bare_pc["n"] / bare_pc["wall_s"], bare_pc["n"] / bare_pc["cpu_s"])
    line(f"fasjax sweep (default: {n_workers} worker processes), steady state:", rate, cpu_rate)
    line("fasjax sweep --workers 1 (one process, all devices), steady state:", rate1, cpu_rate1)
    print(f"  overhead of fasjax sweep against the bare rollout (target <= "
          f"{100 * TARGET_OVERHEAD:.0f} %):")
    overhead("default sweep vs the bare rollout of the core benchmark (one process)", rate,
             cpu_rate, bare)
    overhead("default sweep vs the bare rollout in the same per-core processes "
             "(chunking and I/O alone)", rate, cpu_rate, bare_pc)
    overhead("--workers 1 vs the bare rollout in one process (chunking and I/O alone)",
             rate1, cpu_rate1, bare)
    print(f"  fasjax sweep end to end: {full['wall_s']:.1f} s = {samples / full['wall_s']:.1f} "
          f"traj/s (start-up, compile and summary {fixed_s:.1f} s)")
    print(f"  peak memory, default sweep: {min(specs)} traj {small['maxrss_mb']:.0f} MB + "
          f"{len(small['records'])} x {small['worker_maxrss_mb']:.0f} MB, {samples} traj "
          f"{full['maxrss_mb']:.0f} MB + {n_workers} x {full['worker_maxrss_mb']:.0f} MB "
          f"(coordinator + each worker at most; target: flat, <= {TARGET_MEMORY_MB} MB in all)")
    print(f"  peak memory, --workers 1: {one['maxrss_mb']:.0f} MB; bare rollout "
          f"{bare['maxrss_mb']:.0f} MB")
    print(f"  extrapolated 10^6 trajectories of this length: {million_min:.1f} min "
          f"(target <= {TARGET_MILLION_MIN:.0f} min for 20 s at 1 ms)")
    _load_warning()
    wall_overhead = bare_pc["n"] / bare_pc["wall_s"] / rate - 1.0
    return [
        {"what": f"fasjax sweep, {samples} x {horizon:g} s, steady rate",
         "value": f"{rate:.1f} traj/s ({rate * steps:.3g} traj-steps/s)", "target": ""},
        {"what": "overhead of chunking and I/O against the bare rollout in the same "
                 "per-core processes",
         "value": f"{100 * wall_overhead:+.1f} %", "target": f"<= {100 * TARGET_OVERHEAD:.0f} %"},
        {"what": "peak memory, default sweep (coordinator + workers)",
         "value": f"{full['maxrss_mb'] + n_workers * full['worker_maxrss_mb']:.0f} MB",
         "target": f"<= {TARGET_MEMORY_MB} MB"},
        {"what": f"10^6 trajectories of {horizon:g} s at dt {a.dt:g} s, extrapolated",
         "value": f"{million_min:.1f} min", "target": f"<= {TARGET_MILLION_MIN:.0f} min"}]


if __name__ == "__main__":
    main()
