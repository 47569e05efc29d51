"""The FAS controller against its baselines on the same plant, scenarios and metrics.

The paper argues that the FAS approach beats hierarchical loops and observer-based designs but
compares only with itself; this runs every controller (registered names, or tuned gains) on
the paper's Section 5 scenario and on a seeded Monte-Carlo batch, and writes a report::

    spec = load_spec("examples/compare.toml")     # or load_spec() for the defaults
    summary = run_compare(spec, "results/compare")  # or: fasjax compare --out DIR
"""

from ._report import batch_statistics, markdown_report, plot_batch, plot_paper, scalar_metrics
from ._run import batch_scenarios, run_compare
from ._spec import DEFAULT_CONTROLLERS, load_spec, spec_from_dict

__all__ = ["DEFAULT_CONTROLLERS", "batch_scenarios", "batch_statistics", "load_spec",
           "markdown_report", "plot_batch", "plot_paper", "run_compare", "scalar_metrics",
           "spec_from_dict"]
