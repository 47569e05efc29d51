"""The cost of a sweep spec (work, memory, files), estimated from its normal form before
anything runs (see :mod:`fasjax._budget`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from .. import _budget

#: floats one trajectory's draws hold, per family (a band-limited disturbance: per
#: component, 3 channels x amplitude, frequency, phase)
DRAW_FLOATS: dict[str, int] = {"initial_state": 0, "sinusoid": 12, "step": 6, "gust": 9,
                               "band_limited": 0, "bias": 3, "mismatch": 3,
                               "sensor_noise": 14, "control_period": 1}
BAND_LIMITED_FLOATS_PER_COMPONENT = 9
#: sinusoid evaluations (per channel and RK4 stage) that cost about one plain closed-loop
#: step: a band-limited disturbance of K components costs 1 + 3 K / this per step
SINUSOIDS_PER_STEP = 64
#: copies of a chunk's draws alive at once (float64 draws, the cast scenarios, a padded
#: block), for each of the chunks in flight
DRAW_COPIES = 3
#: chunks in flight at once in a sweep process (:data:`fasjax.sweep.runner.PIPELINE_DEPTH`)
CHUNKS_IN_FLIGHT = 2


def _components(data: Mapping[str, Any]) -> int:
    """The largest number of band-limited components per channel of any grid cell."""
    fam = data["families"].get("band_limited")
    if fam is None:
        return 0
    k = int(fam["components"])
    for axis in data["grid"]:
        if axis["axis"] == "band_limited.components":
            k = max(int(v) for v in axis["values"])
    return k


def worker_bytes(data: Mapping[str, Any]) -> float:
    """The peak memory of one sweep process while it computes chunks, bytes: its runtime,
    the draws of the chunks in flight, a block of trajectories."""
    k = _components(data)
    floats = 6 + sum(DRAW_FLOATS[f] for f in data["families"]) + \
        BAND_LIMITED_FLOATS_PER_COMPONENT * k
    return (_budget.RUNTIME_BYTES + CHUNKS_IN_FLIGHT * DRAW_COPIES * data["chunk_size"] * 8.0
            * floats + data["block"] * _budget.TRAJECTORY_BYTES)


def estimate(data: Mapping[str, Any]) -> _budget.Estimate:
    """The estimate of a normalised sweep spec: every cell's samples for every controller,
    the draws of the chunks in flight and the summary's per-trajectory metrics in memory,
    and one results file per chunk."""
    from .statistics import SUMMARY_METRICS

    n_cells = math.prod(len(a["values"]) for a in data["grid"])
    samples, chunk = data["samples"], data["chunk_size"]
    n_ctrl = len(data["controllers"])
    n_steps = _budget.steps(data["horizon"], data["dt"])
    n_chunks = n_cells * -(-samples // chunk)
    n_traj = n_cells * samples
    k = _components(data)
    worker = worker_bytes(data)
    summary = 2 * 8.0 * _budget.as_float(n_traj) * n_ctrl * len(SUMMARY_METRICS)
    cells = _budget.as_float(n_cells) * (240 + 80 * len(data["grid"]))  # the cells' list
    cost = 1.0 + 3.0 * k / SINUSOIDS_PER_STEP
    c = _budget.count_text
    detail = (f"{c(n_cells)} cell(s) x {c(samples)} samples x {n_ctrl} controller(s) x "
              f"{c(n_steps)} steps" + (f" at {c(cost)} steps' cost each" if k else ""))
    return _budget.estimate(
        "sweep", [(_budget.as_float(n_traj) * n_ctrl, n_steps, cost)],
        peak_bytes=max(worker, summary) + cells, detail=detail, files=n_chunks,
        counts=[("steps per trajectory", n_steps), ("trajectories", n_traj),
                ("chunks", n_chunks)])
