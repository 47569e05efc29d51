"""The draws of one chunk: initial states, disturbances, true plants, sensors, periods.

Each chunk's draws come from ``fold_in(fold_in(PRNGKey(seed), cell), part)`` and each family
from ``fold_in(that key, FAMILY_IDS[family])``, always for a full ``chunk_size`` batch (then
cut to the chunk's count). Chunk boundaries are fixed by the spec, so a trajectory's draws
depend on the seed and its place in the sweep only, never on the devices or processes.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import numpy as np

from .. import families as fam
from .._config import Config
from .._disturbance import SumOf, paper_disturbance
from .._plant import PlantParams
from ..controllers import entry_config
from .spec import DISTURBANCE_FAMILIES, FAMILY_IDS, ChunkInfo, SweepSpec


@dataclasses.dataclass(frozen=True)
class ChunkDraw:
    """The sampled scenarios of one chunk (leading axis: the chunk's trajectories).

    Attributes:
        x0s: (n, 6) initial states.
        disturbances: a batched disturbance pytree, or None for the cell's base disturbance.
        plants: true vehicle parameters (model mismatch) or None.
        sensors: a batched :class:`fasjax.SensorNoise` or None.
        control_period: (n,) sample-and-hold periods in s, or None for the cell's setting.
        params: every drawn parameter by name, for the results file.
    """

    info: ChunkInfo
    x0s: np.ndarray
    disturbances: Any
    plants: PlantParams | None
    sensors: Any
    control_period: np.ndarray | None
    params: dict[str, np.ndarray]

    def take(self, idx: Any) -> ChunkDraw:
        """The draws of the trajectories ``idx`` (an index array or slice)."""
        def cut(tree: Any) -> Any:
            return None if tree is None else jax.tree_util.tree_map(lambda a: a[idx], tree)

        return dataclasses.replace(
            self, x0s=self.x0s[idx], disturbances=cut(self.disturbances),
            plants=cut(self.plants), sensors=cut(self.sensors),
            control_period=cut(self.control_period),
            params={k: v[idx] for k, v in self.params.items()})


def chunk_key(seed: int, cell: int, part: int) -> jax.Array:
    """The PRNG key of a chunk: a function of the seed and the chunk's place only."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), cell), part)


def _fields(prefix: str, tree: Any) -> dict[str, np.ndarray]:
    return {f"{prefix}.{f.name}": np.asarray(getattr(tree, f.name))
            for f in dataclasses.fields(tree)}


def _pairs(ranges: list) -> tuple:
    return tuple(tuple(r) for r in ranges)


def draw_chunk(spec: SweepSpec, index: int) -> ChunkDraw:
    """Draw every scenario of chunk ``index`` with the samplers of :mod:`fasjax.families`."""
    info = spec.chunk(index)
    n = spec.chunk_size
    key = chunk_key(spec.seed, info.cell, info.part)
    fp = spec.family_params(info.cell)
    cfg = spec.config(info.cell)

    def k(name: str) -> jax.Array:
        return jax.random.fold_in(key, FAMILY_IDS[name])

    params: dict[str, np.ndarray] = {}
    if "initial_state" in fp:
        p = fp["initial_state"]
        x0s = fam.perturb_states(k("initial_state"), n, p["base"], p["scale"],
                                 theta_limit=cfg.theta_limit)
    else:
        x0s = np.tile(np.asarray(spec.setup["x0"], float), (n, 1))
    params["x0"] = x0s
    terms = []
    if "sinusoid" in fp:
        p = fp["sinusoid"]
        terms.append(fam.sample_sinusoids(k("sinusoid"), n, _pairs(p["amplitude"]),
                                          _pairs(p["frequency"]), _pairs(p["phase"]),
                                          _pairs(p["bias"])))
    if "step" in fp:
        p = fp["step"]
        terms.append(fam.sample_steps(k("step"), n, _pairs(p["onset"]), _pairs(p["size"])))
    if "gust" in fp:
        p = fp["gust"]
        terms.append(fam.sample_gusts(k("gust"), n, _pairs(p["onset"]), _pairs(p["duration"]),
                                      _pairs(p["size"])))
    if "band_limited" in fp:
        p = fp["band_limited"]
        terms.append(fam.sample_band_limited(k("band_limited"), n, p["rms"], p["cutoff"],
                                             p["components"]))
    if "bias" in fp:
        terms.append(fam.sample_biases(k("bias"), n, _pairs(fp["bias"]["size"])))
    for name, term in zip([f for f in DISTURBANCE_FAMILIES if f in fp], terms, strict=True):
        params.update(_fields(name, term))
    if terms and spec.setup["disturbance"] == "paper":
        base = jax.tree_util.tree_map(
            lambda a: np.broadcast_to(np.asarray(a, float), (n, 3)).copy(), paper_disturbance())
        terms.insert(0, base)
    disturbances = None if not terms else terms[0] if len(terms) == 1 else SumOf(tuple(terms))
    plants = None
    if "mismatch" in fp:
        p = fp["mismatch"]
        plants = fam.sample_plants(k("mismatch"), n, tuple(p["mass"]), tuple(p["inertia"]),
                                   tuple(p["gravity"]))
        params.update(_fields("plant", plants))
    sensors = None
    if "sensor_noise" in fp:
        p = fp["sensor_noise"]
        sensors = fam.sample_sensor_noise(k("sensor_noise"), n, p["sigma"], p["period"])
        params.update(_fields("sensor", sensors))
    period = None
    if "control_period" in fp:
        values = np.asarray(fp["control_period"]["values"], float)
        pick = np.asarray(jax.random.randint(k("control_period"), (n,), 0, len(values)))
        period = values[pick]
        params["control_period"] = period
    draw = ChunkDraw(info, x0s, disturbances, plants, sensors, period, params)
    return draw.take(slice(0, info.count))


def controller_config(spec: SweepSpec, cell: int, controller: dict[str, Any],
                      period: float | None = None) -> Config:
    """The configuration a controller runs with in a cell (tuned gains, sampled period)."""
    cfg = entry_config(spec.config(cell), controller)
    if period is not None:
        cfg = cfg.replace(control_period=float(period))
    return cfg
