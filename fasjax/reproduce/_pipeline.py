"""The whole reproduction, end to end: settings -> cases -> figures -> sensitivity ->
summary.json -> report.md, every file written atomically into one output folder."""

from __future__ import annotations

import json
import os
import pathlib
import shlex
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .._folder import ResultsFolder
from .._io import (
    atomic_write_json,
    atomic_write_npz,
    atomic_write_text,
    gains_to_document,
    load_gains,
)
from .._progress import STEP_UNIT, Progress
from .._simulate import steps_for
from ..errors import ResultsFolderError
from ._cases import case_count, run_cases
from ._figures import figure_arrays, make_figures, save_figures
from ._report import build_summary, render_report
from ._schema import schema_text
from ._sensitivity import run_sensitivity
from ._settings import ReproduceSettings

#: everything ``fasjax reproduce`` writes into its folder (what ``fresh`` removes)
OUTPUTS: tuple[str, ...] = ("fig*.png", "fig*.pdf", "figure_data.npz", "sensitivity.json",
                            "summary.json", "summary.schema.json", "report.md")
#: what ``fasjax reproduce --audit`` writes
AUDIT_OUTPUTS: tuple[str, ...] = ("paper_audit.md", "paper_audit.json")


def folder_spec(settings: ReproduceSettings) -> dict[str, Any]:
    """What identifies a reproduction's results: its settings and the tuned gains' values
    (not only the gains file's name)."""
    spec = settings.as_dict()
    if settings.gains_file is not None:
        spec["gains_file"] = str(settings.gains_file)
        spec["gains"] = [spec["gains"], gains_to_document(load_gains(settings.gains_file))]
    return json.loads(json.dumps(spec, default=str))


def results_folder(out: str | os.PathLike, settings: ReproduceSettings) -> ResultsFolder:
    """The reproduction's results folder ``out`` (see :class:`fasjax._folder.ResultsFolder`)."""
    return ResultsFolder(pathlib.Path(out), "reproduce", folder_spec(settings), OUTPUTS)


def check_writable(out: str | os.PathLike) -> pathlib.Path:
    """Create ``out`` if needed and prove that a file can be written there.

    Raises :class:`~fasjax.errors.ResultsFolderError` with a one-line reason.
    """
    path = pathlib.Path(out)
    if path.exists() and not path.is_dir():
        raise ResultsFolderError(f"--out {str(path)!r} exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", suffix=".tmp", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ResultsFolderError(f"cannot write to the output folder {str(path)!r}: "
                                 f"{exc.strerror or exc}") from None
    return path


class Stages:
    """Printed progress ("[i/n] ...") and per-stage wall times."""

    def __init__(self, n: int, quiet: bool = False, stream: Any = None) -> None:
        self.n, self.i, self.quiet = n, 0, quiet
        self.stream = stream or sys.stderr
        self.timing: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._current: str | None = None
        self._start = self._t0

    def __call__(self, name: str) -> None:
        self._close()
        self.i += 1
        self._current, self._start = name, time.perf_counter()
        self.say(f"[{self.i}/{self.n}] {name}")

    def say(self, msg: str) -> None:
        if not self.quiet:
            print(f"fasjax reproduce: {msg}", file=self.stream, flush=True)

    def _close(self) -> None:
        if self._current is not None:
            self.timing[self._current] = time.perf_counter() - self._start
            self._current = None

    def done(self) -> dict[str, float]:
        self._close()
        self.timing["total"] = time.perf_counter() - self._t0
        return self.timing


def _sensitivity_progress(settings: ReproduceSettings, cache: pathlib.Path,
                          quiet: bool) -> Callable[[Iterable], Iterable]:
    """A wrapper of the sensitivity runs that shows their trajectory-steps on a bar (runs
    found in the cache counted as done)."""
    from ._sensitivity import _fingerprint, _key, load_cache, start_states
    from ._settings import base_config

    def wrap(plan: Iterable) -> Iterator:
        runs = list(plan)
        per_run = len(start_states(settings, base_config(settings))[0]) * \
            steps_for(settings.sens_t_final, settings.dt)
        done = load_cache(cache, _fingerprint(settings)) if cache.exists() else {}
        cached = [_key(r) in done for r in runs]
        bar = Progress(len(runs) * per_run, initial=sum(cached) * per_run,
                       desc="sensitivity", unit=STEP_UNIT, enabled=not quiet)
        try:
            for run, was in zip(runs, cached, strict=True):
                yield run
                if not was:
                    bar.update(per_run)
        finally:
            bar.close()
    return wrap


def reproduce(settings: ReproduceSettings, out: str | os.PathLike, *,
              command: str = "fasjax reproduce", quiet: bool = False,
              fresh: bool = False) -> dict[str, Any]:
    """Run the reproduction and write every output file into ``out``; returns the summary.

    Files: fig2_states, fig3_errors, fig4_trajectory, fig5_thrusts, fig_lyapunov (.png and
    .pdf), figure_data.npz, summary.json, summary.schema.json, report.md and (if run)
    sensitivity.json, which also lets an interrupted run resume. The folder must be new, empty
    or hold a reproduction with these very settings (``fresh`` discards an earlier
    reproduction's files first; see :class:`fasjax._folder.ResultsFolder`).
    """
    results_folder(out, settings).claim(fresh)
    path = check_writable(out)
    stages = Stages(4 if settings.sensitivity else 3, quiet)
    stages("simulating Section 5 with and without the compensator")
    per_case = steps_for(settings.t_final, settings.dt)
    with Progress(case_count(settings) * per_case, desc="cases", unit=STEP_UNIT,
                  enabled=not quiet) as bar:
        cases = run_cases(settings, lambda m: bar.write(f"fasjax reproduce: {m}")
                          if not quiet else None, lambda case: bar.update(per_case))
    stages("drawing the figures")
    figures = make_figures(cases)
    files = save_figures(figures, path, settings.dpi)
    atomic_write_npz(path / "figure_data.npz", figure_arrays(cases))
    files.append("figure_data.npz")
    sens = None
    if settings.sensitivity:
        stages("sensitivity table")
        cache = path / "sensitivity.json"
        sens = run_sensitivity(settings, cache, _sensitivity_progress(settings, cache, quiet))
        files.append("sensitivity.json")
    stages("writing summary.json and report.md")
    files += ["summary.json", "summary.schema.json", "report.md"]
    timing = stages.done()
    summary = build_summary(settings, cases, sens, files, timing, command)
    atomic_write_text(path / "summary.schema.json", schema_text())
    atomic_write_json(path / "summary.json", summary)
    atomic_write_text(path / "report.md", render_report(summary))
    stages.say(f"done in {timing['total']:.1f} s; wrote {len(files)} files to {path}")
    return summary


def audit(out: str | os.PathLike, *, t_final: float = 10.0, dt: float = 1e-3,
          quiet: bool = False, fresh: bool = False) -> dict[str, Any]:
    """Measure every item of the notes on the paper's mathematics and write
    ``paper_audit.md`` and ``paper_audit.json`` into the folder ``out``; returns the audit."""
    from ._audit import AuditSettings, run_audit
    from ._audit_report import render_audit
    from ._report import jsonable

    s = AuditSettings(t_final=t_final, dt=dt)
    ResultsFolder(pathlib.Path(out), "reproduce-audit", {"t_final": float(t_final),
                                                         "dt": float(dt)},
                  AUDIT_OUTPUTS).claim(fresh)
    path = check_writable(out)
    stages = Stages(1, quiet)
    stages("paper audit")
    result = jsonable(run_audit(s, stages.say))
    command = "fasjax reproduce --audit --out " + shlex.quote(str(out)) + (
        "" if t_final == 10.0 else f" --audit-t-final {t_final:g}") + (
        "" if dt == 1e-3 else f" --dt {dt:g}")
    result["command"] = command
    result["timing_s"] = stages.done()
    atomic_write_json(path / "paper_audit.json", result)
    atomic_write_text(path / "paper_audit.md", render_audit(result, command))
    stages.say(f"wrote paper_audit.md and paper_audit.json to {path} in "
               f"{result['timing_s']['total']:.1f} s")
    return result
