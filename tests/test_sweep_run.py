"""Sweeps run from the command line: the same bits on 1 and 4 devices, in two processes
under jax.distributed, in two local worker processes, and after SIGKILL of the command (its
workers with it) and resume; the summary's statistics by hand; the metrics against direct
rollouts of the same draws."""

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import fasjax as fj
from fasjax.controllers import get_controller
from fasjax.sweep import controller_config, draw_chunk, load_results, parse_spec, run_sweep, store
from fasjax.sweep.summary import controller_summary

ROOT = pathlib.Path(__file__).resolve().parents[1]
# 2 cells x 20 draws, chunks of 8 (the last one short: a padded block), two controllers;
# "lyapunov" diagnostics (theorem1_ratio_x is the metric that moved by an ulp between
# device counts when all devices ran one shard_map program)
SPEC = """
name = "test"
samples = 20
horizon = 0.5
dt = 0.001
seed = 7
chunk_size = 8
block = 4
worst = 0
controllers = ["fas", "fas_nominal"]
[setup]
disturbance = "paper"
[families.sinusoid]
amplitude = [0.0, 0.05]
[families.initial_state]
scale = [0.05, 0.05, 0.02, 0.05, 0.05, 0.0]
[families.mismatch]
mass = [0.9, 1.1]
inertia = [0.009, 0.011]
[families.sensor_noise]
sigma = 1e-4
[grid]
"sinusoid.frequency" = [1.0, 4.0]
"""


def _env(devices: int, cache: pathlib.Path | None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("XLA_", "JAX_"))}
    env.update(PYTHONPATH=str(ROOT), JAX_NUM_CPU_DEVICES=str(devices))
    if cache is not None:
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
        env["FASJAX_COMPILATION_CACHE"] = "1"  # its own folder, not the session's
    return env


def _start(spec: pathlib.Path, out: pathlib.Path, cache: pathlib.Path | None, devices: int = 1,
           extra: tuple = (), env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fasjax", "sweep", str(spec), "--out",
                             str(out), "--quiet", *extra], env={**_env(devices, cache),
                                                                **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _run(*args, **kwargs) -> None:
    proc = _start(*args, **kwargs)
    stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """Five runs of the same spec, started together: in this process on 1 device (the
    reference; it fills the compilation cache the kill test uses) and on 4 devices, 2
    processes under jax.distributed on 127.0.0.1 with 1 device each, and 2 local worker
    processes (``--workers 2``)."""
    base = tmp_path_factory.mktemp("sweep")
    spec = base / "spec.toml"
    spec.write_text(SPEC)
    port = _free_port()
    coordinator = f"127.0.0.1:{port}"
    procs = [_start(spec, base / "ref", base / "cache", devices=1, extra=("--workers", "1")),
             _start(spec, base / "dev4", None, devices=4,
                    extra=("--no-figures", "--workers", "1")),
             _start(spec, base / "workers", None, extra=("--no-figures", "--workers", "2")),
             # process 0 from flags, process 1 from the environment variables
             _start(spec, base / "dist", None, extra=("--coordinator", coordinator,
                                                      "--num-processes", "2", "--process-id",
                                                      "0", "--no-figures")),
             _start(spec, base / "dist", None, extra=("--no-figures",),
                    env={"FASJAX_COORDINATOR": coordinator, "FASJAX_NUM_PROCESSES": "2",
                         "FASJAX_PROCESS_ID": "1"})]
    for p in procs:
        _, err = p.communicate(timeout=900)
        assert p.returncode == 0, err
    return base


def _assert_same_results(a: pathlib.Path, b: pathlib.Path) -> None:
    spec = parse_spec(SPEC)
    for c in range(spec.n_chunks):
        with np.load(store.chunk_path(a, c), allow_pickle=False) as za, \
                np.load(store.chunk_path(b, c), allow_pickle=False) as zb:
            assert za.files == zb.files
            for k in za.files:
                assert za[k].dtype == zb[k].dtype
                assert za[k].tobytes() == zb[k].tobytes(), (c, k)
    assert (a / "summary.json").read_bytes() == (b / "summary.json").read_bytes()


def test_reference_run_is_complete(work):
    spec = parse_spec(SPEC)
    res = load_results(work / "ref")
    assert res["metrics"]["fas"]["max_abs_ex"].shape == (40,)
    assert (work / "report.md").exists() is False and (work / "ref" / "report.md").exists()
    summary = json.loads((work / "ref" / "summary.json").read_text())
    assert summary["spec_hash"] == spec.hash and summary["scenarios"] == 40
    assert {"ecdf_errors.png", "grid_failure_rate.png"} <= {
        p.name for p in (work / "ref" / "figures").iterdir()}


def test_four_devices_give_the_same_bits(work):
    record = json.loads((work / "dev4" / "runs" / "process-0000-of-0001.json").read_text())
    assert len(record["devices"]) == 4
    _assert_same_results(work / "ref", work / "dev4")


def test_two_processes_under_jax_distributed_give_the_same_bits(work):
    for i in range(2):
        rec = json.loads((work / "dist" / "runs" / f"process-{i:04d}-of-0002.json").read_text())
        assert rec["chunks_computed"] == [c for c in range(6) if c % 2 == i]
    _assert_same_results(work / "ref", work / "dist")  # summary written by the last one


def test_two_local_worker_processes_give_the_same_bits(work):
    records = [json.loads((work / "workers" / "runs" / f"process-{i:04d}-of-0002.json")
                          .read_text()) for i in range(2)]
    for i, rec in enumerate(records):
        assert rec["chunks_computed"] == [c for c in range(6) if c % 2 == i]
        assert len(rec["devices"]) == 1
    _assert_same_results(work / "ref", work / "workers")  # summary written by the command


def _processes_with(text: str) -> list[int]:
    """Pids of this machine's processes whose command line contains ``text``."""
    found = []
    for entry in pathlib.Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmd:
                found.append(int(entry.name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_then_resume_gives_the_same_bits(work):
    """SIGKILL of the command (which runs two worker processes) as soon as a first chunk is
    finished: the workers die with it, and running it again finishes the same bits."""
    out = work / "killed"
    spec = parse_spec(SPEC)
    proc = _start(work / "spec.toml", out, work / "cache", extra=("--workers", "2"))
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < 120:
        if out.exists() and any((out / "chunks").glob("chunk-*.npz")):
            break
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    t0 = time.monotonic()  # no orphan worker goes on computing
    while _processes_with(f"resume {out}") and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    assert _processes_with(f"resume {out}") == []
    finished = store.finished_chunks(out, spec)
    assert proc.returncode == -signal.SIGKILL and 1 <= len(finished) < spec.n_chunks
    # every file under a final name is complete (atomic writes)
    assert {int(p.stem[6:]) for p in (out / "chunks").glob("chunk-*.npz")} == finished
    # a left-over temporary and a file damaged after the fact are both recomputed
    (out / "chunks" / ".chunk-000003.npz.zz.tmp").write_bytes(b"partial")
    if store.chunk_path(out, 0).exists():
        data = store.chunk_path(out, 0).read_bytes()
        store.chunk_path(out, 0).write_bytes(data[:-100])
    _run(work / "spec.toml", out, work / "cache", extra=("--no-figures",))
    assert not list((out / "chunks").glob(".*.tmp"))
    _assert_same_results(work / "ref", out)


def test_summary_statistics_by_hand():
    rng = np.random.default_rng(0)
    n = 200
    ex = rng.permutation(np.arange(1, n + 1, dtype=np.float64)) / 1000.0
    failed = np.zeros(n, bool)
    failed[:20] = True
    ex_nan = ex.copy()
    ex_nan[:20] = np.nan  # failed trajectories carry whatever their rollouts left
    kept = np.sort(ex[20:])
    m = {"max_abs_ex": ex_nan, "max_abs_ez": ex_nan, "rms_ex": ex_nan, "rms_ez": ex_nan,
         "failed": failed, "bound_violation": np.arange(n) % 4 == 0,
         "psi_x_max": np.where(np.arange(n) % 2 == 0, 0.1, 0.3),
         "psi_z_max": np.full(n, 0.01), "theorem1_ratio_x": np.where(np.arange(n) % 3 == 0,
                                                                     1.0005, 2.0),
         "theorem1_ratio_z": np.ones(n)}
    s = controller_summary(m, (0.2, 0.02), 1e-3)
    assert s["failure_rate"] == 0.1 and s["failed"] == 20 and s["included"] == 180
    st = s["metrics"]["max_abs_ex"]
    assert st["mean"] == pytest.approx(kept.sum() / 180, rel=1e-14)
    assert st["median"] == pytest.approx((kept[89] + kept[90]) / 2, rel=1e-14)
    h = 0.95 * 179  # linear interpolation between order statistics
    assert st["p95"] == pytest.approx(kept[int(h)] + (h - int(h)) * (kept[int(h) + 1]
                                                                      - kept[int(h)]))
    assert st["max"] == kept[-1] == 0.2
    i = np.arange(20, n)
    assert s["input_bound_violation_rate"] == pytest.approx(np.mean(i % 4 == 0))
    a2 = i[i % 2 == 0]  # psi_x_max = 0.1 <= rho1: Assumption 2 held
    assert s["theorem1"]["assumption2_satisfied"] == a2.size
    assert s["theorem1"]["inside_bound_fraction"] == pytest.approx(np.mean(a2 % 3 == 0))
    empty = controller_summary({k: v[:20] for k, v in m.items()}, (0.2, 0.02), 1e-3)
    assert empty["failure_rate"] == 1.0 and empty["metrics"]["max_abs_ex"]["mean"] is None


def test_metrics_match_direct_rollouts_of_the_same_draws(tmp_path, tmp_path_factory):
    """In-process API run with a sampled control period (grouped per period) and a tuned
    controller, against fj.simulate_batch on the same draws."""
    fj.save_gains(tmp_path / "g.json", x_poles=[-2, -3, -4, -5], z_poles=[-2, -3],
                  epsilon=1e-4, mu=1.0)
    text = f"""
samples = 12
horizon = 0.06
chunk_size = 8
block = 4
diagnostics = "basic"
worst = 0
controllers = ["fas_nominal", {{name = "fas", label = "tuned", gains = "{tmp_path / 'g.json'}"}}]
[families.control_period]
values = [0.001, 0.003]
[families.initial_state]
scale = [0.05, 0.05, 0.02, 0.0, 0.0, 0.0]
[families.step]
onset = [0.0, 0.03]
[families.gust]
onset = [0.0, 0.03]
duration = [0.01, 0.03]
[families.band_limited]
components = 3
"""
    spec = parse_spec(text)
    run = run_sweep(spec, tmp_path / "out", progress=False)
    assert run.complete and run.computed == (0, 1)
    res = load_results(tmp_path / "out")
    for c in range(2):
        draw = draw_chunk(spec, c)
        start = spec.chunk(c).start
        rows = np.flatnonzero(draw.control_period == 0.003)  # sample-and-hold at 3 steps
        part = draw.take(rows)
        for ctrl in spec.controllers:
            cfg = controller_config(spec, 0, ctrl, 0.003)
            direct = fj.simulate_batch(cfg, part.x0s, part.disturbances, t_final=spec.horizon,
                                       dt=spec.dt, controller=get_controller(ctrl["name"], cfg),
                                       diagnostics="basic", dtype=np.float32)
            for name in ("max_abs_ex", "max_abs_ez", "rms_ex", "peak_u2"):
                np.testing.assert_allclose(res["metrics"][ctrl["label"]][name][start + rows],
                                           direct.metrics[name], rtol=2e-5, atol=1e-9)
        assert 0 < rows.size < spec.chunk(c).count  # both periods were drawn
    tuned = res["metrics"]["tuned"]
    assert not np.any(tuned["failed"]) and np.all(np.isfinite(tuned["max_abs_ex"]))
    assert not np.array_equal(tuned["max_abs_ex"], res["metrics"]["fas_nominal"]["max_abs_ex"])
    assert run_sweep(spec, tmp_path / "out", progress=False).computed == ()  # all finished


def test_merge_joins_other_hosts_folders_and_refuses_another_spec(work, tmp_path, capsys):
    from fasjax import cli

    spec = parse_spec(SPEC)
    hosts = [tmp_path / "host0", tmp_path / "host1"]
    for i, host in enumerate(hosts):  # as if each host had computed its share locally
        (host / "chunks").mkdir(parents=True)
        (host / "spec.json").write_bytes((work / "ref" / "spec.json").read_bytes())
        for c in range(i, spec.n_chunks, 2):
            store.chunk_path(host, c).write_bytes(store.chunk_path(work / "ref", c).read_bytes())
    with pytest.raises(ValueError, match="4 of 6 chunks are not finished|3 of 6 chunks"):
        load_results(hosts[0])
    assert cli.main(["sweep", "merge", str(hosts[0]), str(hosts[1]), "--no-figures"]) == 0
    assert (hosts[0] / "summary.json").read_bytes() == (work / "ref" / "summary.json").read_bytes()
    assert cli.main(["sweep", "resume", str(hosts[0]), "--quiet", "--no-figures"]) == 0
    assert "0 chunk(s) computed, 6 already finished" in capsys.readouterr().err
    other = tmp_path / "other"
    store.prepare(other, parse_spec(SPEC.replace("seed = 7", "seed = 8")))
    assert cli.main(["sweep", "merge", str(hosts[0]), str(other)]) == 2
    assert "holds another sweep spec" in capsys.readouterr().err


# a 2 x 2 grid with a cell whose disturbance breaks Assumption 2 (no Theorem 1 check there)
GRID = """
name = "grid"
samples = 4
horizon = 0.2
dt = 0.002
seed = 2
chunk_size = 4
block = 2
worst = 1
controllers = ["fas", "fas_nominal"]
[families.initial_state]
scale = [0.05, 0.05, 0.05, 0.0, 0.0, 0.0]
[families.sinusoid]
phase = [0.0, 6.283185307179586]
[grid]
"sinusoid.amplitude" = [0.0, 0.5]
"sinusoid.frequency" = [1.0, 4.0]
"""


def test_blocks_shared_out_give_the_same_bits_and_the_figures_pass_the_checks(tmp_path):
    """Two processes sharing every chunk's blocks (what local workers do when a sweep has
    fewer chunks than workers) write the same chunks as one process; the progress files
    count every trajectory-step once; the figures and summary.json pass the checks."""
    from _figures import check_figures
    from _outputs import check_summary

    from fasjax.sweep.figures import make_figures
    from fasjax.sweep.runner import assemble_blocks
    from fasjax.sweep.statistics import SUMMARY_METRICS

    spec = parse_spec(GRID)
    run_sweep(spec, tmp_path / "one", progress=False, figures=False)
    for p in range(2):
        res = run_sweep(spec, tmp_path / "two", progress=False, process_index=p,
                        process_count=2, share="blocks", summarize=False,
                        progress_file=tmp_path / f"progress{p}.json")
        assert res.record["blocks_computed"] > 0 and not res.computed  # each had a share
    assert assemble_blocks(tmp_path / "two", spec) == list(range(spec.n_chunks))
    for c in range(spec.n_chunks):
        with np.load(store.chunk_path(tmp_path / "one", c), allow_pickle=False) as za, \
                np.load(store.chunk_path(tmp_path / "two", c), allow_pickle=False) as zb:
            assert za.files == zb.files
            for k in za.files:
                assert za[k].tobytes() == zb[k].tobytes(), (c, k)
    steps = sum(json.loads((tmp_path / f"progress{p}.json").read_text())["steps"]
                for p in range(2))
    assert steps == spec.n_trajectories * len(spec.controllers) * spec.n_steps
    assert not list((tmp_path / "two" / "chunks" / "blocks").glob("*.npz"))
    check_summary(tmp_path / "one" / "summary.json", "sweep_summary")
    results = load_results(tmp_path / "one", spec, params=False, metrics=SUMMARY_METRICS)
    figs = make_figures(spec, results)
    assert {"grid_failure_rate.png", "grid_theorem1_inside.png", "worst_fas.png"} <= set(figs)
    check_figures(figs)
    for name in ("grid_failure_rate.png", "grid_theorem1_inside.png"):
        norms = {(im.norm.vmin, im.norm.vmax) for ax in figs[name].axes for im in ax.images}
        assert norms == {(0.0, 1.0)}, name  # rates on 0 .. 1
    # the large amplitude breaks Assumption 2 everywhere: those cells are hatched, and said so
    t1 = figs["grid_theorem1_inside.png"]
    assert any("Assumption 2" in t.get_text() for leg in t1.legends for t in leg.get_texts())
    ax = t1.axes[0]
    assert "(m/s²" in ax.get_xlabel() and "(rad/s)" in ax.get_ylabel()
