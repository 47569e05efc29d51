"""The tables of the performance page, from the benchmarks' JSON files.

Each benchmark (``benchmarks/rollout.py``, ``sweep.py``, ``tuning.py``, ``falsify.py``) writes
its figures as ``benchmarks/results/<name>.json`` beside its printout. This module turns those
files into the Markdown tables of ``docs/performance.md``: the docs build calls
:func:`render` through ``docs/hooks.py``, and ``python docs/performance.py`` prints the same
tables.

What a results file holds (keys the page reads; anything else is shown as a flat table):

* ``benchmark``: its name; ``command``: the command line that produced it; ``machine``: the
  machine, in words (else ``machine`` and ``cores`` as the falsify benchmark writes them);
  ``quick``: true for a quick check of the script, whose figures are not measurements;
* ``rows``: a list of ``{"what", "value", "target"}`` (strings or numbers), one per figure.

A benchmark without a results file is listed with the command that produces one.
"""

from __future__ import annotations

import json
import math
import pathlib
import sys
from collections.abc import Iterable, Mapping
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
#: the benchmarks, in the page's order, with what each measures
BENCHMARKS: dict[str, str] = {
    "rollout": "the batched rollout against NumPy and scipy, gradients, memory",
    "sweep": "`fasjax sweep` against the bare rollout, memory, the time for 10⁶ trajectories",
    "tuning": "the tuner's gradient against one rollout, memory, a default `fasjax tune`",
    "falsify": "the gradient search against Monte Carlo, CMA-ES and a (1+1)-ES",
}


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "–" if not math.isfinite(value) else f"{value:.4g}"
    if value is None:
        return "–"
    return str(value).replace("|", "\\|")


def _table(header: Iterable[str], rows: Iterable[Iterable[Any]]) -> list[str]:
    header = list(header)
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return out


def _flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, scalar) pairs of a JSON document."""
    if isinstance(data, Mapping):
        out: list[tuple[str, Any]] = []
        for k, v in data.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(data, list) and all(not isinstance(v, Mapping | list) for v in data):
        return [(prefix, ", ".join(_fmt(v) for v in data))]
    if isinstance(data, list):
        out = []
        for i, v in enumerate(data):
            out += _flatten(v, f"{prefix}[{i}]")
        return out
    return [(prefix, data)]


def _falsify_rows(data: Mapping[str, Any]) -> list[list[Any]]:
    """The falsify benchmark's figures as (what, value, target) rows."""
    rows: list[list[Any]] = []
    cost = data.get("gradient_cost", {})
    for mode in ("reverse", "forward"):
        if mode in cost:
            rows.append([f"a gradient of one point in {mode} mode, in rollouts of the "
                         "derivative-free methods' batch", cost[mode], ""])
    rows.append(["best objective any search found (max|e_x| / threshold)",
                 data.get("best_value"), ""])
    if data.get("superposition_peak") is not None:
        rows.append(["largest objective of any vertex of the space if the closed loop "
                     "superposes (one rollout per coordinate and vehicle corner)",
                     data["superposition_peak"], ""])
    for name, m in data.get("methods", {}).items():
        best = m.get("best_at", {})
        if best:
            last = max(best, key=lambda b: float(b))
            rows.append([f"`{name}`: best objective within {last} rollouts", best[last], ""])
        rows.append([f"`{name}`: rollouts / seconds to 95 % of the best",
                     f"{_fmt(m.get('rollouts_to_reach'))} / {_fmt(m.get('seconds_to_reach'))}",
                     ""])
    verdicts = data.get("verdicts", {})
    for other, label in (("monte_carlo", "Monte Carlo"), ("cma_es", "CMA-ES")):
        if other in verdicts:
            v = verdicts[other]
            if v.get("method", other) != other:
                label = f"{label} (`{v['method']}`)"
            rows.append([f"rollouts {label} needs, against the gradient search",
                         f"{_fmt(v.get('rollout_ratio'))}×", f"≥ {_fmt(v.get('target'))}×"])
    if "value_vs_mc" in verdicts:
        v = verdicts["value_vs_mc"]
        rows.append(["worst case found at the full budget, against Monte Carlo's",
                     f"{_fmt(v.get('ratio'))}×", f"≥ {_fmt(v.get('target'))}×"])
    return rows


def _command(name: str, data: Mapping[str, Any]) -> str:
    if data.get("command"):
        return str(data["command"])
    return f"python benchmarks/{name}.py" + (" --quick" if data.get("quick") else "")


def _machine(data: Mapping[str, Any]) -> str:
    m = data.get("machine")
    if isinstance(m, str) and "cores" in data:
        return f"{m}, {data['cores']} cores"
    return _fmt(m) if m else "not recorded"


def load(results: pathlib.Path = RESULTS) -> dict[str, dict[str, Any]]:
    """Every results file, by benchmark name (the file's stem)."""
    if not results.is_dir():
        return {}
    return {p.stem: json.loads(p.read_text()) for p in sorted(results.glob("*.json"))}


def _rows(name: str, data: Mapping[str, Any]) -> list[list[Any]]:
    """A results file's figures as (what, value, target) rows."""
    if "rows" in data:
        return [[r.get("what"), r.get("value"), r.get("target", "")] for r in data["rows"]]
    if name == "falsify":
        return _falsify_rows(data)
    skip = {"benchmark", "command", "machine", "cores", "quick"}
    return [[k, v, ""] for k, v in _flatten(data) if k.split(".")[0] not in skip]


def render(results: pathlib.Path = RESULTS) -> str:
    """The Markdown of the performance table and of where its figures come from."""
    found = load(results)
    names = [n for n in BENCHMARKS if n in found] + [n for n in found if n not in BENCHMARKS]
    out: list[str] = []
    if names:
        rows = [[f"`{name}`", *row] for name in names for row in _rows(name, found[name])]
        out += _table(["benchmark", "figure", "value", "target"], rows) + [""]
        out += ["Where each benchmark's figures come from:", ""]
        for name in names:
            data = found[name]
            note = " **A quick run**: a check that the script runs, not a measurement." \
                if data.get("quick") else ""
            out += [f"- `{name}` ({BENCHMARKS.get(name, 'figures')}): "
                    f"`{_command(name, data)}` on {_machine(data)}.{note}"]
        out += [""]
    missing = [n for n in BENCHMARKS if n not in found]
    if missing:
        out += ["Not measured in this checkout yet (no results file): " + ", ".join(
            f"`python benchmarks/{n}.py` (writes `benchmarks/results/{n}.json`)"
            for n in missing) + ".", ""]
    return "\n".join(out)


if __name__ == "__main__":
    sys.stdout.write(render())
