"""What a falsification produced: each search's record and the worst cases."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

import numpy as np


@dataclasses.dataclass
class MethodRun:
    """One search: its method and seed, the best admissible point and value, and the record
    (rollouts, seconds, best value after each call)."""

    method: str
    seed: int
    best_value: float
    best_z: np.ndarray | None
    rollouts: list[float]
    seconds: list[float]
    best: list[float]
    replayed: int
    gradient_cost: float
    compile_seconds: float = 0.0


@dataclasses.dataclass
class FalsifyResult:
    """What :func:`falsify` produced (the same data as its files).

    Attributes:
        spec: the normalised spec. out: the results folder.
        runs: ``{(controller label, property label): [MethodRun, ...]}``.
        worst: the ``worst.json`` document.
    """

    spec: dict[str, Any]
    out: pathlib.Path
    runs: dict[tuple[str, str], list[MethodRun]]
    worst: dict[str, Any]
