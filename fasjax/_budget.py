"""What a command's spec will cost, estimated before anything runs, and the limits past which
it is refused.

Every command (``reproduce``, ``sweep``, ``tune``, ``compare``, ``falsify``) describes the work
of its spec as an :class:`Estimate`: the number of trajectory-steps (RK4 steps summed over
every trajectory it integrates, a gradient counted at :data:`GRADIENT_COST` forward
rollouts, a step of an expensive disturbance at its cost in plain steps), the peak memory of
one process, and the time that follows on this machine from :data:`STEPS_PER_SECOND_PER_CORE`.
:func:`check` refuses, with one :class:`~fasjax.errors.SpecError` that quotes the estimate, a
spec whose counts overflow, whose memory exceeds what this machine has available, or whose
time exceeds :data:`MAX_SECONDS`. ``--dry-run`` prints :meth:`Estimate.summary` and stops.

The constants are deliberately optimistic (a high throughput, small per-trajectory sizes):
the estimated time and memory are lower bounds, so that a spec is refused only when it
cannot fit, never because the estimate was pessimistic.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable
from typing import Any

from .errors import SpecError

#: forward-rollout throughput assumed per CPU core, trajectory-steps per second (an upper
#: bound of the closed loop's RK4 step with the basic metrics: times are lower bounds)
STEPS_PER_SECOND_PER_CORE = 5e7
#: forward rollouts one gradient of a trajectory costs, at least (forward or reverse mode)
GRADIENT_COST = 3.0
#: the longest estimated run accepted, in seconds (30 days)
MAX_SECONDS = 30 * 86400.0
#: the most RK4 steps of one trajectory (the rollout counts steps in 32-bit integers)
MAX_STEPS = 2**31 - 1
#: the largest count (trajectories, chunks, points) a spec may imply
MAX_COUNT = 2**63 - 1
#: memory of a process's JAX runtime and compiled rollouts, bytes (a sweep worker peaked at
#: about 0.6 GB; half of it is counted)
RUNTIME_BYTES = 3e8
#: bytes one trajectory in flight holds (state, RK4 stages, running metrics), at least
TRAJECTORY_BYTES = 512.0
#: bytes one recorded sample of a trajectory holds (states, inputs, errors, the signals
#: derived from them, float64), at least
SAMPLE_BYTES = 8.0 * 32
#: bytes per second a results file is written at, at most (a rewritten cache)
WRITE_BYTES_PER_SECOND = 2e9
#: the most files a run may write into its results folder
MAX_FILES = 1_000_000


def as_float(value: Any) -> float:
    """A count or size as a float; an integer too large for a float is infinite."""
    try:
        return float(value)
    except OverflowError:
        return math.inf


def cores() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def available_memory() -> float | None:
    """Bytes of memory available to a new process (Linux ``MemAvailable``, else
    ``os.sysconf``'s available pages), or None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def steps(horizon: float, dt: float) -> float:
    """RK4 steps of size ``dt`` in ``horizon`` (both in s), as a float (may be infinite)."""
    try:
        return horizon / dt
    except (OverflowError, ZeroDivisionError):
        return math.inf


def too_many_steps(horizon: float, dt: float) -> bool:
    """Whether ``horizon / dt`` exceeds :data:`MAX_STEPS` (the spec's check then leaves the
    refusal to :func:`check`, which quotes the whole estimate)."""
    return not steps(horizon, dt) <= MAX_STEPS


def size_text(n: float) -> str:
    """Bytes in decimal units (``1.5 GB``)."""
    if not math.isfinite(n):
        return "an unbounded amount"
    for unit, scale in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def time_text(s: float) -> str:
    """Seconds in the largest fitting unit (``3.2 h``)."""
    if not math.isfinite(s):
        return "forever"
    for unit, scale in (("years", 365.25 * 86400), ("days", 86400.0), ("h", 3600.0),
                        ("min", 60.0)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s:.2g} s"


def count_text(n: Any) -> str:
    """A count in three significant digits (any size of integer)."""
    f = as_float(n)
    return f"{f:.3g}" if math.isfinite(f) else "more than 1.8e+308"


@dataclasses.dataclass(frozen=True)
class Estimate:
    """What a spec will cost on this machine.

    Attributes:
        command: the command (``"sweep"``, ...).
        trajectory_steps: RK4 steps summed over every trajectory (gradients at their cost
            in forward rollouts, expensive disturbances at their cost per step).
        peak_bytes: the peak memory of one process, bytes.
        seconds: the time at :data:`STEPS_PER_SECOND_PER_CORE` on :attr:`cores` cores, plus
            what else is counted (files rewritten, sleeps), s.
        cores: the CPU cores the time assumes.
        detail: what was counted, in words.
        counts: named counts that must stay below :data:`MAX_COUNT` (and steps per
            trajectory below :data:`MAX_STEPS`).
        memory: the memory available to a new process, bytes (None: unknown).
        files: the files the run writes into its results folder.
    """

    command: str
    trajectory_steps: float
    peak_bytes: float
    seconds: float
    cores: int
    detail: str
    counts: tuple[tuple[str, float], ...] = ()
    memory: float | None = None
    files: float = 0.0

    def summary(self) -> str:
        """One line: the trajectory-steps, the memory and the time."""
        mem = "" if self.memory is None else f" of {size_text(self.memory)} available"
        return (f"estimate: {count_text(self.trajectory_steps)} trajectory-steps "
                f"({self.detail}); peak memory about {size_text(self.peak_bytes)}{mem}; at "
                f"least {time_text(self.seconds)} on {self.cores} CPU core"
                f"{'s' if self.cores != 1 else ''}")

    def problem(self) -> str | None:
        """Why the spec cannot run here, or None if it fits."""
        for name, n in self.counts:
            limit = MAX_STEPS if name.startswith("steps") else MAX_COUNT
            if not math.isfinite(n):
                return f"its {name} overflow (more than any number a float can hold)"
            if not n <= limit:
                if limit == MAX_STEPS:
                    return (f"{name} = {count_text(n)} exceeds {limit:.3g}, the most steps "
                            "of one trajectory (the rollout counts them in 32-bit integers)")
                return (f"{name} = {count_text(n)} exceeds {limit:.3g}, the largest count "
                        "this machine can hold (64-bit integers)")
        if not math.isfinite(self.trajectory_steps) or not math.isfinite(self.seconds):
            return "its work overflows"
        if not math.isfinite(self.peak_bytes):
            return "its memory overflows"
        if self.memory is not None and self.peak_bytes > self.memory:
            return (f"it needs about {size_text(self.peak_bytes)} of memory at once, more than "
                    f"the {size_text(self.memory)} available")
        if not self.files <= MAX_FILES:
            return (f"it would write {count_text(self.files)} files, more than the "
                    f"{MAX_FILES:.3g} a results folder may hold")
        if self.seconds > MAX_SECONDS:
            return (f"it would take at least {time_text(self.seconds)}, more than the "
                    f"{time_text(MAX_SECONDS)} a run may take")
        return None


def estimate(command: str, work: Iterable[tuple[float, float, float]], *, peak_bytes: float,
             detail: str, counts: Iterable[tuple[str, Any]] = (),
             extra_seconds: float = 0.0, files: Any = 0) -> Estimate:
    """The estimate of ``work``: ``(rollouts, steps, cost)`` terms, each ``rollouts``
    trajectories of ``steps`` RK4 steps at ``cost`` plain steps per step (a gradient:
    :data:`GRADIENT_COST`). ``extra_seconds``: time not spent integrating (s)."""
    total = 0.0
    for rollouts, n, cost in work:
        term = as_float(rollouts) * as_float(n) * as_float(cost)
        total += 0.0 if term == 0 else term  # 0 x inf: nothing runs
    n_cores = cores()
    seconds = total / (STEPS_PER_SECOND_PER_CORE * n_cores) + as_float(extra_seconds)
    return Estimate(command=command, trajectory_steps=total, peak_bytes=as_float(peak_bytes),
                    seconds=seconds, cores=n_cores, detail=detail,
                    counts=tuple((name, as_float(v)) for name, v in counts),
                    memory=available_memory(), files=as_float(files))


def check(est: Estimate) -> Estimate:
    """Return ``est``, or raise :class:`~fasjax.errors.SpecError` if the spec cannot run on
    this machine (the message quotes the estimate)."""
    why = est.problem()
    if why is not None:
        raise SpecError(f"this {est.command} spec cannot run on this machine: {why} "
                        f"({est.summary()}); make it smaller")
    return est


__all__ = ["Estimate", "as_float", "available_memory", "check", "cores", "count_text",
           "estimate", "size_text", "steps", "time_text"]
