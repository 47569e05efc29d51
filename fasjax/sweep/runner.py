"""Running a sweep: chunks of bounded memory, identical compiled blocks on every device,
atomic chunk files, resume, progress, and a share of the chunks per process.

Bit-for-bit independence of the device and process count. Every rollout call here is one
block of exactly ``block`` trajectories on one device, so every trajectory is computed by
the same compiled program in the same lane whatever the number of devices or processes.
(One ``shard_map`` program over all devices is not enough: XLA's CPU backend contracts
``a * b + c`` into fused multiply-adds differently when the surrounding program differs, and
about one trajectory in thirty then moved by an ulp between 1 and 4 devices.) The blocks are
fed to one worker thread per local device, which keeps every device busy; the devices run
in parallel, and a chunk is assembled and written while the next one computes.
"""

from __future__ import annotations

import collections
import dataclasses
import pathlib
import queue
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import jax
import numpy as np

from .._config import Config
from .._io import _poles_from_json
from .._rollout import Options
from .._simulate import make_scenarios, make_shared, rollout, steps_for
from ..controllers import get_controller
from . import store
from .scenarios import ChunkDraw, draw_chunk
from .spec import SweepSpec

#: chunks in flight at once (one computing while the previous one is written)
PIPELINE_DEPTH = 2


def controller_config(spec: SweepSpec, cell: int, controller: dict[str, Any],
                      period: float | None = None) -> Config:
    """The configuration a controller runs with in a cell (tuned gains, sampled period)."""
    cfg = spec.config(cell)
    if controller["gains"] is not None:
        g = controller["gains"]
        cfg = cfg.replace(x_poles=_poles_from_json("x_poles", g["x_poles"]),
                          z_poles=_poles_from_json("z_poles", g["z_poles"]),
                          epsilon=g["epsilon"], mu=g["mu"])
    if period is not None:
        cfg = cfg.replace(control_period=float(period))
    return cfg


def rollout_options(spec: SweepSpec, cfg: Config) -> Options:
    """The static rollout options of a sweep (metrics only, the spec's block size)."""
    every = 0 if cfg.control_period is None else steps_for(cfg.control_period, spec.dt,
                                                           name="control_period")
    return Options(n_steps=spec.n_steps, save_every=0, control_every=every,
                   saturate=cfg.saturate, diagnostics=spec.diagnostics, block=spec.block,
                   diagnostics_every=spec.diagnostics_every)


class BlockRunner:
    """One worker thread per device; each rolls out blocks of ``spec.block`` trajectories."""

    def __init__(self, spec: SweepSpec, devices: tuple[Any, ...]):
        self.spec = spec
        self.devices = devices
        self.dtype = np.dtype(spec.precision)
        self._plans: dict[tuple, tuple[Config, Any, Options]] = {}
        self._placed: dict[tuple, Any] = {}
        self._local = threading.local()
        free: queue.Queue = queue.Queue()
        for d in devices:
            free.put(d)
        self.pool = ThreadPoolExecutor(len(devices), thread_name_prefix="fasjax-sweep",
                                       initializer=lambda: setattr(self._local, "device",
                                                                   free.get()))

    def plan(self, cell: int, ctrl: int, period: float | None) -> tuple:
        """(key, cfg, shared, options) of a controller in a cell (built once)."""
        setup_axes = tuple((k, v) for k, v in self.spec.cells[cell].items()
                           if k.startswith("setup."))
        key = (ctrl, setup_axes, period)
        if key not in self._plans:
            cfg = controller_config(self.spec, cell, self.spec.controllers[ctrl], period)
            controller = get_controller(self.spec.controllers[ctrl]["name"], cfg)
            shared = make_shared(cfg, self.spec.dt, controller=controller, dtype=self.dtype)
            self._plans[key] = (cfg, shared, rollout_options(self.spec, cfg))
        return (key, *self._plans[key])

    def _run(self, key: tuple, shared: Any, opts: Options, unit: Any) -> dict[str, np.ndarray]:
        dev = self._local.device
        placed = self._placed.get((key, dev.id))
        if placed is None:
            placed = self._placed[(key, dev.id)] = jax.device_put(shared, dev)
        metrics, _ = rollout(placed, jax.device_put(unit, dev), opts, devices=(dev,))
        return {k: np.asarray(v) for k, v in metrics.items()}

    def dispatch(self, draw: ChunkDraw) -> list[tuple[int, np.ndarray, Future]]:
        """Queue every block of a chunk, for every controller; returns (controller, rows,
        future) triples."""
        block = self.spec.block
        jobs = []
        n = draw.info.count
        if draw.control_period is None:
            groups = [(None, np.arange(n))]
        else:
            groups = [(float(v), np.flatnonzero(draw.control_period == v))
                      for v in np.unique(draw.control_period)]
        for ctrl in range(len(self.spec.controllers)):
            for period, rows in groups:
                key, cfg, shared, opts = self.plan(draw.info.cell, ctrl, period)
                part = draw.take(rows)
                scen = make_scenarios(cfg, part.x0s, part.disturbances, plants=part.plants,
                                      sensors=part.sensors, dtype=self.dtype)
                for u0 in range(0, len(rows), block):
                    u_rows = rows[u0:u0 + block]
                    unit = jax.tree_util.tree_map(lambda a, u0=u0: _padded(a[u0:u0 + block],
                                                                           block), scen)
                    fut = self.pool.submit(self._run, key, shared, opts, unit)
                    jobs.append((ctrl, u_rows, fut))
        return jobs

    def collect(self, draw: ChunkDraw,
                jobs: list[tuple[int, np.ndarray, Future]]) -> list[dict[str, np.ndarray]]:
        """Wait for a chunk's blocks and put each trajectory's metrics back in its row."""
        out: list[dict[str, np.ndarray]] = [{} for _ in self.spec.controllers]
        for ctrl, rows, fut in jobs:
            res = fut.result()
            for name, values in res.items():
                if name not in out[ctrl]:
                    out[ctrl][name] = np.empty(draw.info.count, values.dtype)
                out[ctrl][name][rows] = values[:len(rows)]
        return out

    def close(self, wait: bool = True) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=True)


def _padded(a: np.ndarray, size: int) -> np.ndarray:
    """Fill a short last block up to ``size`` rows with copies of its first row."""
    if a.shape[0] == size:
        return a
    return np.concatenate([a, np.repeat(a[:1], size - a.shape[0], axis=0)], axis=0)


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """What one call of :func:`run_sweep` did.

    Attributes:
        out: the results folder. computed / skipped: chunks computed now / found finished.
        complete: whether every chunk of the sweep (all processes) is finished.
        record: the run record written to ``runs/`` (devices, timing, throughput).
        summary: the summary dictionary when it was written, else None.
    """

    out: pathlib.Path
    computed: tuple[int, ...]
    skipped: tuple[int, ...]
    complete: bool
    record: dict[str, Any]
    summary: dict[str, Any] | None


def _check_precision(spec: SweepSpec) -> None:
    if spec.precision == "float64" and not jax.config.jax_enable_x64:
        raise ValueError("precision = 'float64' needs jax_enable_x64: run `fasjax --x64 sweep "
                         "...` or call jax.config.update('jax_enable_x64', True) first")


def run_sweep(spec: SweepSpec, out: str | pathlib.Path, *, devices: Any = None,
              progress: bool = True, process_index: int | None = None,
              process_count: int | None = None, summarize: bool = True,
              figures: bool = True) -> SweepRun:
    """Run (or resume) a sweep into the folder ``out``.

    Chunk ``i`` belongs to process ``i % process_count`` (default: ``jax.process_index()``
    and ``jax.process_count()``, so each process of a ``jax.distributed`` job takes its
    share); finished chunks are skipped. Each process writes its own chunk files. Whichever
    process finds every chunk finished writes the summary, the report and the figures.

    Args:
        spec: from :func:`load_spec` / :func:`parse_spec`.
        out: the results folder (created; an existing one must hold this spec's results).
        devices: local devices to use (default: all of them).
        progress: show a progress bar (trajectories per second, ETA) on stderr.
        summarize: write summary.json and report.md once complete, and (``figures``) the
            figures.
    """
    _check_precision(spec)
    out = pathlib.Path(out)
    store.prepare(out, spec)
    n_proc = jax.process_count() if process_count is None else int(process_count)
    pid = jax.process_index() if process_index is None else int(process_index)
    if not 0 <= pid < n_proc:
        raise ValueError(f"process_index must lie in 0..{n_proc - 1}, got {pid}")
    devices = tuple(jax.local_devices() if devices is None else devices)
    own = [c for c in range(spec.n_chunks) if c % n_proc == pid]
    store.clean_temporaries(out, own)
    done = store.finished_chunks(out, spec, own)
    todo = [c for c in own if c not in done]
    n_ctrl = len(spec.controllers)
    per_chunk = {c: spec.chunk(c).count * n_ctrl for c in own}
    bar = _progress_bar(progress, sum(per_chunk.values()), sum(per_chunk[c] for c in done),
                        pid, n_proc)
    runner = BlockRunner(spec, devices)
    compile_clock = CompileClock()
    t0, cpu0 = time.perf_counter(), time.process_time()
    t_first = cpu_first = None
    pending: collections.deque = collections.deque()
    computed: list[int] = []
    try:
        for c in todo:
            draw = draw_chunk(spec, c)
            pending.append((c, draw, runner.dispatch(draw)))
            if len(pending) >= PIPELINE_DEPTH:
                _finish(out, spec, runner, pending.popleft(), bar, computed)
                t_first = t_first or time.perf_counter()
                cpu_first = cpu_first or time.process_time()
        while pending:
            _finish(out, spec, runner, pending.popleft(), bar, computed)
            t_first = t_first or time.perf_counter()
            cpu_first = cpu_first or time.process_time()
    except BaseException:
        runner.close(wait=False)
        raise
    finally:
        bar.close()
        compile_clock.stop()
    runner.close()
    wall = time.perf_counter() - t0
    record = _record(spec, devices, pid, n_proc, computed, todo, wall, t_first, t0)
    record.update(cpu_s=time.process_time() - cpu0,
                  first_chunk_cpu_s=None if cpu_first is None else cpu_first - cpu0,
                  compile_s=compile_clock.seconds, compile_cache_hits=compile_clock.hits)
    store.write_run_record(out, pid, n_proc, record)
    complete = len(store.finished_chunks(out, spec)) == spec.n_chunks
    summary = None
    if complete and summarize:
        from .summary import write_summary

        summary = write_summary(out, spec, figures=figures)
    return SweepRun(out=out, computed=tuple(computed), skipped=tuple(sorted(done)),
                    complete=complete, record=record, summary=summary)


def _finish(out: pathlib.Path, spec: SweepSpec, runner: BlockRunner, item: tuple, bar: Any,
            computed: list[int]) -> None:
    c, draw, jobs = item
    metrics = runner.collect(draw, jobs)
    params = {k: (v.astype(runner.dtype) if np.issubdtype(v.dtype, np.floating) else v)
              for k, v in draw.params.items()}
    store.write_chunk(out, spec, c, metrics, params)
    computed.append(c)
    bar.update(draw.info.count * len(spec.controllers))


class CompileClock:
    """Seconds this process spends turning programs into executables while it runs: JAX's
    tracing, lowering and XLA compilation (or loading from the persistent compilation
    cache), from JAX's monitoring events, and the cache hits among them."""

    #: the duration events summed (s)
    EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
              "/jax/core/compile/jaxpr_to_mlir_module_duration",
              "/jax/core/compile/backend_compile_duration")

    def __init__(self) -> None:
        self.seconds = 0.0
        self.hits = 0
        self._lock = threading.Lock()
        jax.monitoring.register_event_duration_secs_listener(self._on_duration)
        jax.monitoring.register_event_listener(self._on_event)

    def _on_duration(self, event: str, duration: float, **kwargs: Any) -> None:
        if event in self.EVENTS:
            with self._lock:
                self.seconds += duration

    def _on_event(self, event: str, **kwargs: Any) -> None:
        if event == "/jax/compilation_cache/cache_hits":
            with self._lock:
                self.hits += 1

    def stop(self) -> None:
        """Stop listening (the totals stay)."""
        jax.monitoring.unregister_event_duration_listener(self._on_duration)
        jax.monitoring.unregister_event_listener(self._on_event)


def _record(spec: SweepSpec, devices: tuple, pid: int, n_proc: int, computed: list[int],
            todo: list[int], wall: float, t_first: float | None, t0: float) -> dict[str, Any]:
    """A run record (timing is kept out of the results: summary.json stays reproducible)."""
    n_traj = sum(spec.chunk(c).count for c in computed) * len(spec.controllers)
    steady = None
    if t_first is not None and len(computed) > PIPELINE_DEPTH:
        later = sum(spec.chunk(c).count for c in computed[1:]) * len(spec.controllers)
        steady = later / max(time.perf_counter() - t_first, 1e-9)
    return {"process": pid, "processes": n_proc, "devices": [str(d) for d in devices],
            "chunks_computed": computed, "chunks_planned": todo, "rollouts": n_traj,
            "wall_s": wall, "first_chunk_s": None if t_first is None else t_first - t0,
            "rollouts_per_s": n_traj / wall if wall > 0 else None,
            "steady_rollouts_per_s": steady, "steps_per_rollout": spec.n_steps}


def _progress_bar(enabled: bool, total: int, initial: int, pid: int, n_proc: int) -> Any:
    from tqdm import tqdm

    desc = "sweep" if n_proc == 1 else f"sweep [process {pid}/{n_proc}]"
    return tqdm(total=total, initial=initial, unit="traj", unit_scale=True, desc=desc,
                disable=not enabled, file=sys.stderr, dynamic_ncols=True, smoothing=0.05)
