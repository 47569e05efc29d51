"""The sweep specification: a TOML file read with :mod:`tomllib` (no eval, no pickle),
validated before anything runs (see :mod:`.schema` and :mod:`.sections`), and the chunk plan
that follows from it. The SHA-256 of the normalised spec identifies a sweep's results.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import pathlib
from collections.abc import Mapping
from typing import Any

from .._config import Config
from .._setup import config_from_setup
from .._simulate import steps_for
from .._spec import in_file, parse_toml, read_text, settings_hash
from .schema import (  # noqa: F401  (re-exported)
    DISTURBANCE_FAMILIES,
    FAMILIES,
    FAMILY_IDS,
    SpecError,
    grid_value,
)
from .sections import normalise


def parse_spec(text: str, base_dir: str | pathlib.Path = ".", source: str = "spec", *,
               overrides: Mapping[str, Any] | None = None) -> SweepSpec:
    """Parse and validate the TOML text of a sweep spec (relative paths from ``base_dir``);
    ``overrides`` replace top-level keys (e.g. ``{"precision": "float64"}`` from the command
    line; None values are ignored)."""
    raw = parse_toml(text, source)
    raw.update({k: v for k, v in (overrides or {}).items() if v is not None})
    with in_file(source):
        return SweepSpec(normalise(raw, base_dir), text=text)


def load_spec(path: str | pathlib.Path, *,
              overrides: Mapping[str, Any] | None = None) -> SweepSpec:
    """Read a sweep spec file (``.toml``); gains files are found relative to it."""
    p = pathlib.Path(path)
    text = read_text(p, "sweep spec")
    return parse_spec(text, p.parent, source=str(p), overrides=overrides)


def spec_hash(data: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a normalised spec."""
    return settings_hash(data)


@dataclasses.dataclass(frozen=True)
class ChunkInfo:
    """Chunk ``index`` holds trajectories ``start .. start + count - 1`` of grid cell
    ``cell`` (its ``part``-th piece of ``chunk_size``)."""

    index: int
    cell: int
    part: int
    start: int
    count: int


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated, normalised sweep spec (``data``) and the TOML it came from (``text``)."""

    data: dict[str, Any]
    text: str | None = None

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["data"][name]
        except KeyError:
            raise AttributeError(name) from None

    @classmethod
    def from_data(cls, data: Mapping[str, Any], text: str | None = None) -> SweepSpec:
        """Re-validate a normalised spec (e.g. the ``spec.json`` of a results folder)."""
        return cls(normalise(data), text=text)

    @property
    def hash(self) -> str:
        return spec_hash(self.data)

    @property
    def n_steps(self) -> int:
        return steps_for(self.horizon, self.dt, name="horizon")

    @functools.cached_property
    def cells(self) -> list[dict[str, float]]:
        """Grid cells (one empty cell without a grid), last axis varying fastest (built once:
        the chunk bookkeeping below never needs the list)."""
        axes = [a["axis"] for a in self.grid]
        return [dict(zip(axes, vals, strict=True))
                for vals in itertools.product(*(a["values"] for a in self.grid))]

    @property
    def n_cells(self) -> int:
        """Grid cells: the product of the axes' lengths (1 without a grid)."""
        return math.prod(len(a["values"]) for a in self.grid)

    @property
    def parts_per_cell(self) -> int:
        return -(-self.samples // self.chunk_size)

    @property
    def n_chunks(self) -> int:
        return self.n_cells * self.parts_per_cell

    @property
    def n_trajectories(self) -> int:
        """Scenarios in the sweep (each simulated once per controller)."""
        return self.n_cells * self.samples

    def chunk(self, index: int) -> ChunkInfo:
        """Where chunk ``index`` lies: fixed by the spec, never by the devices or processes."""
        if not 0 <= index < self.n_chunks:
            raise IndexError(f"chunk {index} outside 0..{self.n_chunks - 1}")
        cell, part = divmod(index, self.parts_per_cell)
        start = part * self.chunk_size
        return ChunkInfo(index, cell, part, start, min(self.chunk_size, self.samples - start))

    def config(self, cell: int = 0) -> Config:
        """The base configuration of grid cell ``cell`` (``setup.*`` axes applied)."""
        overrides = {k.partition(".")[2]: v for k, v in self.cells[cell].items()
                     if k.startswith("setup.")}
        return config_from_setup(self.setup, **overrides)

    def family_params(self, cell: int = 0) -> dict[str, dict[str, Any]]:
        """The families' parameters in grid cell ``cell`` (family axes applied)."""
        out = {f: dict(p) for f, p in self.families.items()}
        for key, v in self.cells[cell].items():
            head, _, tail = key.partition(".")
            if head != "setup":
                out[head][tail] = grid_value(FAMILIES[head][tail], v)
        return out
