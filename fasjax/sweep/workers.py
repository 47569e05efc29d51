"""A sweep in local worker processes: one per CPU core, each with one JAX CPU device, pinned
to its core, and without XLA's intra-op task splitting.

Why processes and not one process with a device per core: XLA's CPU compiler splits large
loop fusions into as many parallel tasks as the client has intra-op threads, which is never
fewer than its CPU devices. For this closed loop every split costs more than it gains: a
single-device process without the split (``PJRT_NPROC=1``) runs faster on one core than the
same rollout split over two, and one such process per core together outrun one process with
a device per core. JAX offers no switch for the split in one process with several devices,
so the sweep runs one single-device process per core instead.

The parent process only coordinates: it prepares the results folder, starts the workers
(``fasjax sweep resume DIR`` with the worker's place in the environment), shows one progress
bar for all of them from the chunk files that appear, and writes the summary once every
chunk is there. Worker ``I`` of ``N`` computes the chunks ``i`` with ``i % N == I``, exactly
the share of process ``I`` of a ``jax.distributed`` job; the results do not depend on the
number of workers (every block is the same compiled program on one device). Workers die
with the parent (``PR_SET_PDEATHSIG`` on Linux, else a watchdog thread): a ``kill -9`` of
the parent leaves no orphan computing, and running the command again resumes.
"""

from __future__ import annotations

import ctypes
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time
from typing import Any

from .. import _budget
from .._folder import make_folder
from ..errors import FasjaxError, ResultsFolderError, SpecError
from . import store
from .spec import SweepSpec

#: the environment variable through which the parent tells a worker its place:
#: ``"INDEX/COUNT/CPU/PARENT_PID"`` (CPU is -1 where processes cannot be pinned)
WORKER_ENV = "FASJAX_SWEEP_WORKER"

#: memory set aside per automatic worker (a worker's JAX runtime and compiled rollout, with
#: the default chunk and block sizes, peaked at about 0.6 GB): ``auto`` never starts more
#: workers than the available memory holds
WORKER_MEMORY_BYTES = 1 << 30

#: seconds between two looks at the workers' progress files and state
POLL_S = 0.25
#: how a worker's share is cut, "chunks" or "blocks" (see :func:`fasjax.sweep.run_sweep`)
SHARE_ENV = "FASJAX_SWEEP_SHARE"


def schedulable_cpus() -> list[int]:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(os.cpu_count() or 1))


def automatic_workers(worker_bytes: float = 0.0) -> int:
    """Workers for ``--workers auto``: one per schedulable core when JAX's default backend
    is the CPU (capped by the available memory, ``WORKER_MEMORY_BYTES`` or the estimated
    peak of one worker, ``worker_bytes``, whichever is larger, each), else 1 (an accelerator
    runs the sweep in this process)."""
    import jax

    if jax.default_backend() != "cpu":
        return 1
    n = len(schedulable_cpus())
    memory = _budget.available_memory()
    if memory is not None:
        n = min(n, max(1, int(memory // max(WORKER_MEMORY_BYTES, worker_bytes))))
    return max(1, n)


def parse_workers(value: str | int) -> int | None:
    """``"auto"`` -> None (decided later), else a positive integer; ValueError otherwise."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return None
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise SpecError(f"--workers must be 'auto' or a positive integer, got {value!r}") \
            from None
    if n < 1:
        raise SpecError(f"--workers must be 'auto' or a positive integer (>= 1), got {n}")
    return n


def worker_place() -> tuple[int, int] | None:
    """In a worker started by :func:`run_in_workers`: pin this process to its core, tie its
    life to the parent's, and return ``(index, count)``; elsewhere None. Call it before JAX
    starts its backend (the pinning then holds for every thread JAX creates)."""
    value = os.environ.get(WORKER_ENV)
    if not value:
        return None
    try:
        index, count, cpu, parent = (int(v) for v in value.split("/"))
    except ValueError:
        raise SpecError(f"{WORKER_ENV} must be INDEX/COUNT/CPU/PARENT_PID, got {value!r}") \
            from None
    if not 0 <= index < count:
        raise SpecError(f"{WORKER_ENV}: the index must lie in 0..{count - 1}, got {index}")
    _die_with_parent(parent)
    if cpu >= 0:
        pin_process(cpu)
    return index, count


def _die_with_parent(parent: int) -> None:
    """End this process when ``parent`` ends, however it ends (SIGKILL included)."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:  # the parent ended before the signal was armed
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="fasjax-parent-watch", daemon=True).start()


def pin_process(cpu: int) -> None:
    """Pin every thread of this process (and so every thread created later) to ``cpu``."""
    try:
        tasks = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tasks = [0]
    for tid in tasks:
        try:
            os.sched_setaffinity(tid, {cpu})
        except (OSError, AttributeError):
            pass


def _worker_command(out: pathlib.Path, x64: bool) -> list[str]:
    return [sys.executable, "-m", "fasjax", "sweep", "resume", str(out), "--quiet",
            "--no-summary", "--workers", "1", "--precision", "float64" if x64 else "float32"]


def worker_share() -> str:
    """In a worker: how its share is cut ("chunks" unless the parent said "blocks")."""
    share = os.environ.get(SHARE_ENV, "chunks")
    if share not in ("chunks", "blocks"):
        raise SpecError(f"{SHARE_ENV} must be 'chunks' or 'blocks', got {share!r}")
    return share


def progress_path(out: str | os.PathLike, index: int) -> pathlib.Path:
    """Where worker ``index`` keeps the count of trajectory-steps it has computed."""
    return pathlib.Path(out) / "runs" / f"progress-worker-{index:04d}.json"


def _worker_steps(out: pathlib.Path, n_workers: int) -> int:
    """The trajectory-steps the workers have computed so far (from their progress files)."""
    import json

    total = 0
    for i in range(n_workers):
        try:
            total += int(json.loads(progress_path(out, i).read_text(encoding="utf-8"))["steps"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return total


def _worker_env(index: int, count: int, cpu: int, share: str = "chunks") -> dict[str, str]:
    env = dict(os.environ)
    # the parent's persistent compilation cache, also where set through jax.config only
    # (fasjax._compile_cache exports its choice to the environment itself): the workers
    # compile the same program, and the later ones, or a resume, load it from there
    jax = sys.modules.get("jax")
    folder = jax.config.jax_compilation_cache_dir if jax is not None else None
    if folder and not env.get("JAX_COMPILATION_CACHE_DIR"):
        env["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    env[WORKER_ENV] = f"{index}/{count}/{cpu}/{os.getpid()}"
    env[SHARE_ENV] = share
    env["JAX_NUM_CPU_DEVICES"] = "1"
    env["PJRT_NPROC"] = "1"  # one intra-op thread: XLA compiles without task splitting
    package_root = str(pathlib.Path(__file__).resolve().parents[2])
    paths = [package_root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    return env


def log_path(out: str | os.PathLike, index: int) -> pathlib.Path:
    """Where worker ``index`` writes its output (warnings, errors)."""
    return pathlib.Path(out) / "runs" / f"worker-{index:04d}.log"


def _tail(path: pathlib.Path, lines: int = 15) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return "(no log)"
    return "\n".join(text.strip().splitlines()[-lines:])


def _finished_names(out: pathlib.Path) -> set[str]:
    try:
        return {e.name for e in os.scandir(out / "chunks") if e.name.endswith(".npz")
                and not e.name.startswith(".")}
    except OSError:  # no folder yet (or a file in its way: claiming the folder says so)
        return set()


def unfinished_count(out: str | os.PathLike, spec: SweepSpec) -> int:
    """Chunks without a file under their final name yet (a file there is checked later, by
    the worker that owns it)."""
    have = _finished_names(pathlib.Path(out))
    return sum(store.chunk_path(out, c).name not in have for c in range(spec.n_chunks))


def _mistake(path: pathlib.Path) -> str | None:
    """The one-line error a worker that exited with status 2 (a user's mistake: a full disk,
    a spec refused) printed last, without its ``fasjax sweep: error:`` prefix."""
    prefix = "fasjax sweep: error: "
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return None
    found = [line[len(prefix):] for line in lines if line.startswith(prefix)]
    return found[-1] if found else None


def unfinished_blocks(out: str | os.PathLike, spec: SweepSpec) -> int:
    """Blocks (one controller's ``block`` trajectories) of the chunks without a file yet; a
    lower bound where a control-period family splits a chunk into more blocks."""
    have = _finished_names(pathlib.Path(out))
    return sum(len(spec.controllers) * -(-spec.chunk(c).count // spec.block)
               for c in range(spec.n_chunks) if store.chunk_path(out, c).name not in have)


class WorkerError(RuntimeError):
    """A worker process failed; the message names it and quotes the end of its log."""


def run_in_workers(spec: SweepSpec, out: str | os.PathLike, n_workers: int, *,
                   progress: bool = True, x64: bool = False,
                   share: str = "chunks") -> dict[str, Any]:
    """Run (or resume) a sweep in ``n_workers`` local worker processes and wait for them.

    The folder is prepared here first (so that the workers find the spec), the workers
    compute their shares, and the return value gathers their run records: ``{"workers": n,
    "records": [...], "wall_s": ..., "computed": [...], "rollouts": ...,
    "rollouts_per_s": ..., "steady_rollouts_per_s": ...}``. Raises :class:`WorkerError` if
    a worker fails (the others are stopped; finished chunks are kept). The summary is not
    written here.
    """
    out = pathlib.Path(out)
    store.prepare(out, spec)
    n_workers = max(1, int(n_workers))
    make_folder(out / "runs", "run-record folder")
    cpus = schedulable_cpus() if hasattr(os, "sched_setaffinity") else []
    from .._progress import STEP_UNIT, Progress

    steps = spec.n_steps * len(spec.controllers)
    names = {store.chunk_path(out, c).name: spec.chunk(c).count * steps
             for c in range(spec.n_chunks)}
    done_at_start = sum(names.get(n, 0) for n in _finished_names(out))
    for i in range(n_workers):
        progress_path(out, i).unlink(missing_ok=True)
    bar = Progress(sum(names.values()), initial=done_at_start, unit=STEP_UNIT,
                   desc=f"sweep [{n_workers} workers]", enabled=progress)
    procs: list[subprocess.Popen] = []
    logs = []
    t0 = time.perf_counter()
    try:
        for i in range(n_workers):
            cpu = cpus[i % len(cpus)] if cpus else -1
            try:
                log = open(log_path(out, i), "w", encoding="utf-8")  # noqa: SIM115
            except OSError as exc:
                raise ResultsFolderError(f"cannot write {str(log_path(out, i))!r}: "
                                         f"{exc.strerror or exc}") from None
            logs.append(log)
            procs.append(subprocess.Popen(_worker_command(out, x64), env=_worker_env(
                i, n_workers, cpu, share), stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT))
        while True:
            codes = [p.poll() for p in procs]
            bar.set_to(done_at_start + _worker_steps(out, n_workers))
            failed = [i for i, c in enumerate(codes) if c not in (None, 0)]
            if failed:
                i = failed[0]
                mistake = _mistake(log_path(out, i)) if codes[i] == 2 else None
                if mistake is not None:  # the worker's one-line refusal is the sweep's
                    raise FasjaxError(mistake)
                raise WorkerError(f"sweep worker {i} of {n_workers} failed with exit status "
                                  f"{codes[i]}; the end of {log_path(out, i)}:\n"
                                  f"{_tail(log_path(out, i))}")
            if all(c == 0 for c in codes):
                break
            time.sleep(POLL_S)
    except BaseException:
        _stop(procs)
        raise
    finally:
        bar.close()
        for log in logs:
            log.close()
    wall = time.perf_counter() - t0
    return _gather(out, n_workers, wall)


def _stop(procs: list[subprocess.Popen]) -> None:
    """Stop the workers still running (SIGTERM, then SIGKILL after 5 s)."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    deadline = time.monotonic() + 5.0
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _gather(out: pathlib.Path, n_workers: int, wall: float) -> dict[str, Any]:
    """The workers' run records, and their totals."""
    import json

    records = []
    for i in range(n_workers):
        path = store.run_record_path(out, i, n_workers)
        records.append(json.loads(path.read_text(encoding="utf-8")))
    rollouts = sum(r["rollouts"] for r in records)
    steady = [r.get("steady_rollouts_per_s") for r in records]
    return {"workers": n_workers, "records": records, "wall_s": wall,
            "computed": sorted(c for r in records for c in r["chunks_computed"]),
            "rollouts": rollouts, "rollouts_per_s": rollouts / wall if wall > 0 else None,
            # the workers run side by side: their steady rates add up
            "steady_rollouts_per_s": sum(steady) if all(s is not None for s in steady)
            else None}
