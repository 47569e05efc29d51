"""Reproduction of the paper's Section 5 and a measured audit of the paper.

Data flow: :class:`ReproduceSettings` (every unstated choice) -> :func:`run_cases`
(:func:`fasjax.simulate`, with and without the compensator) -> :func:`make_figures` ->
:func:`run_sensitivity` (:func:`fasjax.simulate_batch`) -> :func:`build_summary` ->
:func:`render_report`; :func:`reproduce` runs it all and writes the files. The audit of
``docs/paper-notes.md`` is :func:`run_audit` / :func:`render_audit`.
"""

from ._audit import AuditSettings, run_audit
from ._audit_report import render_audit
from ._cases import CASE_METRICS, PAPER_CASES, Case, baseline_names, run_cases
from ._figures import FIGURES, figure_arrays, make_figures, save_figures
from ._pipeline import check_writable, reproduce
from ._report import build_summary, render_report, sensitivity_markdown, verdict
from ._schema import SUMMARY_FORMAT, SUMMARY_SCHEMA, schema_text
from ._sensitivity import mu_limit, run_sensitivity
from ._settings import (
    INITIAL_STATE_DOCS,
    INITIAL_STATES,
    JUSTIFICATIONS,
    PAPER_REDUCTIONS,
    ReproduceSettings,
    base_config,
    chosen_x0,
    initial_state,
    reference_state,
)

__all__ = [
    "AuditSettings", "run_audit", "render_audit", "CASE_METRICS", "PAPER_CASES", "Case",
    "baseline_names", "run_cases", "FIGURES", "figure_arrays", "make_figures", "save_figures",
    "check_writable", "reproduce", "build_summary", "render_report", "sensitivity_markdown",
    "verdict", "SUMMARY_FORMAT", "SUMMARY_SCHEMA", "schema_text", "mu_limit", "run_sensitivity",
    "INITIAL_STATE_DOCS", "INITIAL_STATES", "JUSTIFICATIONS", "PAPER_REDUCTIONS",
    "ReproduceSettings", "base_config", "chosen_x0", "initial_state", "reference_state",
]
