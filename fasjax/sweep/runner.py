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
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, cast

import jax
import numpy as np

from .._config import Config
from .._folder import read_npz, write_npz
from .._io import atomic_write_json
from .._progress import STEP_UNIT, Progress
from .._rollout import Options
from .._simulate import make_scenarios, make_shared, rollout, steps_for
from .._spec import check_precision_enabled
from ..controllers import get_controller
from ..errors import ConfigError
from . import store
from .scenarios import ChunkDraw, controller_config, draw_chunk
from .spec import SweepSpec

#: chunks in flight at once (one computing while the previous one is written)
PIPELINE_DEPTH = 2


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

    def _run(self, key: tuple, shared: Any, opts: Options, scen: Any, unit: Unit,
             on_done: Callable[[Unit, dict[str, np.ndarray]], None] | None
             ) -> dict[str, np.ndarray]:
        dev = self._local.device
        placed = self._placed.get((key, dev.id))
        if placed is None:
            placed = self._placed[(key, dev.id)] = jax.device_put(shared, dev)
        metrics, _ = rollout(placed, jax.device_put(scen, dev), opts, devices=(dev,))
        out = {k: np.asarray(v) for k, v in metrics.items()}
        if on_done is not None:  # in this thread, before the block counts as done
            on_done(unit, out)
        return out

    def dispatch(self, draw: ChunkDraw, units: list[Unit] | None = None,
                 on_done: Callable[[Unit, dict[str, np.ndarray]], None] | None = None
                 ) -> list[tuple[Unit, Future]]:
        """Queue the blocks ``units`` of a chunk (default: all of them, every controller);
        ``on_done(unit, metrics)`` runs in the worker thread as each block finishes, before
        its future is done. Returns (unit, future) pairs."""
        units = chunk_units(self.spec, draw) if units is None else units
        block = self.spec.block
        scenarios: dict[tuple[int, int], Any] = {}
        jobs = []
        for unit in units:
            key, cfg, shared, opts = self.plan(draw.info.cell, unit.ctrl, unit.period)
            if (unit.ctrl, unit.group) not in scenarios:
                part = draw.take(unit.group_rows)
                scenarios[(unit.ctrl, unit.group)] = make_scenarios(
                    cfg, part.x0s, part.disturbances, plants=part.plants, sensors=part.sensors,
                    dtype=self.dtype)
            scen = scenarios[(unit.ctrl, unit.group)]
            u0 = unit.start
            block_scen = jax.tree_util.tree_map(lambda a, u0=u0: _padded(a[u0:u0 + block],
                                                                         block), scen)
            fut = self.pool.submit(self._run, key, shared, opts, block_scen, unit, on_done)
            jobs.append((unit, fut))
        return jobs

    def collect(self, draw: ChunkDraw, jobs: list[tuple[Unit, Future]],
                found: dict[Unit, dict[str, np.ndarray]] | None = None
                ) -> list[dict[str, np.ndarray]]:
        """Wait for a chunk's blocks and put each trajectory's metrics back in its row
        (``found``: blocks computed earlier, read from their files)."""
        results = dict(found or {})
        for unit, fut in jobs:
            results[unit] = fut.result()
        return assemble(self.spec, draw, results)

    def close(self, wait: bool = True) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=True)


def _padded(a: np.ndarray, size: int) -> np.ndarray:
    """Fill a short last block up to ``size`` rows with copies of its first row."""
    if a.shape[0] == size:
        return a
    return np.concatenate([a, np.repeat(a[:1], size - a.shape[0], axis=0)], axis=0)


@dataclasses.dataclass(frozen=True)
class Unit:
    """One block of a chunk for one controller: the ``start``-th to ``start + block - 1``-th
    trajectories of the chunk's rows ``group_rows`` that share a control period
    (``group``: its index, ``period``: s or None)."""

    chunk: int
    ctrl: int
    group: int
    period: float | None
    start: int
    group_rows: np.ndarray = dataclasses.field(compare=False, hash=False, repr=False)

    def rows_of(self, block: int) -> np.ndarray:
        """The chunk rows this block computes, for blocks of ``block`` trajectories (its
        padding left out)."""
        return self.group_rows[self.start:self.start + block]


def chunk_units(spec: SweepSpec, draw: ChunkDraw) -> list[Unit]:
    """Every block of a chunk, for every controller, in the order they are computed."""
    n = draw.info.count
    if draw.control_period is None:
        groups: list[tuple[float | None, np.ndarray]] = [(None, np.arange(n))]
    else:
        groups = [(float(v), np.flatnonzero(draw.control_period == v))
                  for v in np.unique(draw.control_period)]
    return [Unit(draw.info.index, ctrl, g, period, u0, rows)
            for ctrl in range(len(spec.controllers))
            for g, (period, rows) in enumerate(groups)
            for u0 in range(0, len(rows), spec.block)]


def assemble(spec: SweepSpec, draw: ChunkDraw,
             results: dict[Unit, dict[str, np.ndarray]]) -> list[dict[str, np.ndarray]]:
    """The per-controller metrics of a chunk from the metrics of its blocks (each block's
    padding dropped)."""
    out: list[dict[str, np.ndarray]] = [{} for _ in spec.controllers]
    for unit, res in results.items():
        rows = unit.rows_of(spec.block)
        for name, values in res.items():
            if name not in out[unit.ctrl]:
                out[unit.ctrl][name] = np.empty(draw.info.count, values.dtype)
            out[unit.ctrl][name][rows] = values[:len(rows)]
    return out


def block_path(out: str | pathlib.Path, unit: Unit) -> pathlib.Path:
    """Where a block computed apart from its chunk (by a worker sharing a small sweep) is
    kept until the chunk is assembled."""
    return (pathlib.Path(out) / "chunks" / "blocks" /
            f"chunk-{unit.chunk:06d}-c{unit.ctrl}-g{unit.group}-r{unit.start:06d}.npz")


def write_block(out: pathlib.Path, spec: SweepSpec, unit: Unit,
                metrics: dict[str, np.ndarray]) -> None:
    """Keep one block's metrics (its padding dropped), checksummed and atomically."""
    n = len(unit.rows_of(spec.block))
    write_npz(block_path(out, unit), {
        "spec_hash": np.asarray(spec.hash), "chunk": np.asarray(unit.chunk, np.int64),
        "ctrl": np.asarray(unit.ctrl, np.int64), "start": np.asarray(unit.start, np.int64),
        **{f"m__{k}": np.asarray(v)[:n] for k, v in metrics.items()}})


def read_block(out: pathlib.Path, spec: SweepSpec, unit: Unit) -> dict[str, np.ndarray] | None:
    """A block's metrics if its file is complete and belongs to ``spec`` and ``unit``."""
    arrays = read_npz(block_path(out, unit))
    if arrays is None:
        return None
    n = len(unit.rows_of(spec.block))
    try:
        ok = (str(arrays["spec_hash"]) == spec.hash and int(arrays["chunk"]) == unit.chunk
              and int(arrays["ctrl"]) == unit.ctrl and int(arrays["start"]) == unit.start)
        metrics = {k[3:]: v for k, v in arrays.items() if k.startswith("m__")}
        ok = ok and set(metrics) >= set(store.expected_metrics(spec)) and all(
            v.shape == (n,) for v in metrics.values())
    except (KeyError, TypeError, ValueError):
        ok = False
    return metrics if ok else None


def _found_blocks(out: pathlib.Path, spec: SweepSpec,
                  units: list[Unit]) -> dict[Unit, dict[str, np.ndarray]]:
    if not (pathlib.Path(out) / "chunks" / "blocks").is_dir():
        return {}
    found = {}
    for u in units:
        m = read_block(out, spec, u)
        if m is not None:
            found[u] = m
    return found


def _drop_blocks(out: pathlib.Path, units: list[Unit]) -> None:
    for u in units:
        block_path(out, u).unlink(missing_ok=True)


def assemble_blocks(out: str | pathlib.Path, spec: SweepSpec) -> list[int]:
    """Write the chunk file of every unfinished chunk whose blocks were all computed apart
    (by workers sharing a small sweep), then remove those blocks; returns the chunks
    written."""
    out = pathlib.Path(out)
    folder = out / "chunks" / "blocks"
    if not folder.is_dir() or not any(folder.glob("chunk-*.npz")):
        return []
    written = []
    for c in sorted(set(range(spec.n_chunks)) - store.finished_chunks(out, spec)):
        draw = draw_chunk(spec, c)
        units = chunk_units(spec, draw)
        found = _found_blocks(out, spec, units)
        if len(found) < len(units):
            continue
        _write_chunk(out, spec, draw, assemble(spec, draw, found))
        _drop_blocks(out, units)
        written.append(c)
    return written


def _write_chunk(out: pathlib.Path, spec: SweepSpec, draw: ChunkDraw,
                 metrics: list[dict[str, np.ndarray]]) -> None:
    dtype = np.dtype(spec.precision)
    params = {k: (v.astype(dtype) if np.issubdtype(v.dtype, np.floating) else v)
              for k, v in draw.params.items()}
    store.write_chunk(out, spec, draw.info.index, metrics, params)


class _StepCounter:
    """The trajectory-steps a process has computed, shown on its bar and (in a worker)
    written to its progress file, which the parent's bar reads."""

    def __init__(self, bar: Progress, path: pathlib.Path | None, n_steps: int) -> None:
        self.bar, self.path, self.n_steps = bar, path, n_steps
        self.steps = 0
        self.rows = 0  # rollouts: trajectories x controllers
        self._lock = threading.Lock()
        self._written = 0.0
        self._save(force=True)

    def done(self, rows: int) -> None:
        with self._lock:
            self.rows += rows
            self.steps += rows * self.n_steps
        self.bar.update(rows * self.n_steps)
        self._save()

    def _save(self, force: bool = False) -> None:
        if self.path is None:
            return
        now = time.monotonic()
        with self._lock:
            if not force and now - self._written < PROGRESS_EVERY_S:
                return
            self._written = now
            steps = self.steps
        atomic_write_json(self.path, {"steps": steps})

    def close(self) -> None:
        self._save(force=True)


#: seconds between two writes of a worker's progress file
PROGRESS_EVERY_S = 0.25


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


def run_sweep(spec: SweepSpec, out: str | pathlib.Path, *, devices: Any = None,
              progress: bool = True, process_index: int | None = None,
              process_count: int | None = None, summarize: bool = True,
              figures: bool = True, share: str = "chunks",
              progress_file: str | pathlib.Path | None = None) -> SweepRun:
    """Run (or resume) a sweep into the folder ``out``.

    Chunk ``i`` belongs to process ``i % process_count`` (default: ``jax.process_index()``
    and ``jax.process_count()``, so each process of a ``jax.distributed`` job takes its
    share); finished chunks are skipped. Each process writes its own chunk files. Whichever
    process finds every chunk finished writes the summary, the report and the figures.

    With ``share = "blocks"`` (local workers sharing a sweep of fewer chunks than workers)
    the share is finer: the blocks of the unfinished chunks (each one controller's ``block``
    trajectories, in the order of :func:`chunk_units`) are cut into ``process_count``
    contiguous slices, process ``p`` computes the ``p``-th, and keeps each block in its own
    file under ``chunks/blocks``;
    :func:`assemble_blocks` then writes the chunk files. Every block is the same compiled
    program in either share, so the results do not depend on it.

    Args:
        spec: from :func:`load_spec` / :func:`parse_spec`.
        out: the results folder (created; an existing one must hold this spec's results).
        devices: local devices to use (default: all of them).
        progress: show a progress bar (trajectory-steps, compilation apart) on stderr.
        summarize: write summary.json and report.md once complete, and (``figures``) the
            figures.
        share: "chunks" or "blocks" (above).
        progress_file: where to keep the count of trajectory-steps computed (a worker's,
            read by its parent).
    """
    if share not in ("chunks", "blocks"):
        raise ConfigError(f"share must be 'chunks' or 'blocks', got {share!r}")
    check_precision_enabled(spec.precision)
    if devices is not None and not tuple(devices):
        raise ConfigError("devices must name at least one device (None: all local devices), "
                          "got none")
    out = pathlib.Path(out)
    store.prepare(out, spec)
    n_proc = jax.process_count() if process_count is None else int(process_count)
    pid = jax.process_index() if process_index is None else int(process_index)
    if not 0 <= pid < n_proc:
        raise ConfigError(f"process_index must lie in 0..{n_proc - 1}, got {pid}")
    devices = tuple(jax.local_devices() if devices is None else devices)
    if share == "chunks" and n_proc == 1:
        assemble_blocks(out, spec)  # blocks left by workers that were stopped
    own = [c for c in range(spec.n_chunks) if share == "blocks" or c % n_proc == pid]
    store.clean_temporaries(out, own)
    done = store.finished_chunks(out, spec, own)
    todo = [c for c in own if c not in done]
    n_ctrl = len(spec.controllers)
    steps = spec.n_steps
    runner = BlockRunner(spec, devices)
    compile_clock = CompileClock()
    t0, cpu0 = time.perf_counter(), time.process_time()
    if share == "blocks":
        draws = {c: draw_chunk(spec, c) for c in todo}
        every = [u for c in todo for u in chunk_units(spec, draws[c])]
        # a contiguous slice: a controller's blocks stay together, compiled once
        mine = every[pid * len(every) // n_proc:(pid + 1) * len(every) // n_proc]
        found = _found_blocks(out, spec, mine)
        total = sum(len(u.rows_of(spec.block)) for u in mine) * steps
        initial = sum(len(u.rows_of(spec.block)) for u in found) * steps
    else:
        total = sum(spec.chunk(c).count for c in own) * n_ctrl * steps
        initial = sum(spec.chunk(c).count for c in done) * n_ctrl * steps
    bar = _progress_bar(progress, total, initial, pid, n_proc)
    counter = _StepCounter(bar, None if progress_file is None else pathlib.Path(progress_file),
                           steps)
    first: dict[str, float] = {}
    computed: list[int] = []

    def finished(unit: Unit, metrics: dict[str, np.ndarray]) -> None:
        first.setdefault("block", time.perf_counter())
        if share == "blocks":
            write_block(out, spec, unit, metrics)
        counter.done(len(unit.rows_of(spec.block)))

    blocks = 0
    try:
        if share == "blocks":
            jobs = []
            for c in todo:
                units = [u for u in mine if u.chunk == c and u not in found]
                jobs += runner.dispatch(draws[c], units, finished) if units else []
            for _, fut in jobs:
                fut.result()
            blocks = len(jobs)
        else:
            pending: collections.deque = collections.deque()
            for c in todo:
                draw = draw_chunk(spec, c)
                units = chunk_units(spec, draw)
                found_c = _found_blocks(out, spec, units)
                left = [u for u in units if u not in found_c]
                pending.append((draw, units, found_c, runner.dispatch(draw, left, finished)))
                if len(pending) >= PIPELINE_DEPTH:
                    _finish(out, spec, runner, pending.popleft(), computed, first)
            while pending:
                _finish(out, spec, runner, pending.popleft(), computed, first)
    except BaseException:
        runner.close(wait=False)
        raise
    finally:
        counter.close()
        bar.close()
        compile_clock.stop()
    runner.close()
    wall = time.perf_counter() - t0
    record = _record(spec, devices, pid, n_proc, computed, todo, wall, first.get("chunk"),
                     t0, counter.rows)
    record.update(cpu_s=time.process_time() - cpu0,
                  first_chunk_cpu_s=first["chunk_cpu"] - cpu0 if "chunk_cpu" in first else None,
                  first_block_s=first["block"] - t0 if "block" in first else None,
                  share=share, blocks_computed=blocks,
                  compile_s=compile_clock.seconds, compile_cache_hits=compile_clock.hits)
    store.write_run_record(out, pid, n_proc, record)
    complete = len(store.finished_chunks(out, spec)) == spec.n_chunks
    summary = None
    if complete and summarize:
        from .summary import write_summary

        summary = write_summary(out, spec, figures=figures)
    return SweepRun(out=out, computed=tuple(computed), skipped=tuple(sorted(done)),
                    complete=complete, record=record, summary=summary)


def _finish(out: pathlib.Path, spec: SweepSpec, runner: BlockRunner, item: tuple,
            computed: list[int], first: dict[str, float]) -> None:
    draw, units, found, jobs = item
    _write_chunk(out, spec, draw, runner.collect(draw, jobs, found))
    if found:
        _drop_blocks(out, units)
    computed.append(draw.info.index)
    first.setdefault("chunk", time.perf_counter())
    first.setdefault("chunk_cpu", time.process_time())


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
        jax.monitoring.register_event_duration_secs_listener(cast(Any, self._on_duration))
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
        jax.monitoring.unregister_event_duration_listener(cast(Any, self._on_duration))
        jax.monitoring.unregister_event_listener(self._on_event)


def _record(spec: SweepSpec, devices: tuple, pid: int, n_proc: int, computed: list[int],
            todo: list[int], wall: float, t_first: float | None, t0: float,
            n_traj: int) -> dict[str, Any]:
    """A run record (timing is kept out of the results: summary.json stays reproducible):
    ``n_traj`` rollouts (trajectory x controller) computed by this process."""
    steady = None
    if t_first is not None and len(computed) > PIPELINE_DEPTH:
        later = sum(spec.chunk(c).count for c in computed[1:]) * len(spec.controllers)
        steady = later / max(time.perf_counter() - t_first, 1e-9)
    return {"process": pid, "processes": n_proc, "devices": [str(d) for d in devices],
            "chunks_computed": computed, "chunks_planned": todo, "rollouts": n_traj,
            "wall_s": wall, "first_chunk_s": None if t_first is None else t_first - t0,
            "rollouts_per_s": n_traj / wall if wall > 0 else None,
            "steady_rollouts_per_s": steady, "steps_per_rollout": spec.n_steps}


def _progress_bar(enabled: bool, total: int, initial: int, pid: int, n_proc: int) -> Progress:
    desc = "sweep" if n_proc == 1 else f"sweep [process {pid}/{n_proc}]"
    return Progress(total, initial=initial, desc=desc, unit=STEP_UNIT, enabled=enabled)
