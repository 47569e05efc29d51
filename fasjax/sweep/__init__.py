"""Monte-Carlo robustness sweeps: a TOML spec, chunked runs that resume after any kill and
give the same bits on any number of devices and processes, and their summary.

    spec = load_spec("examples/sweep_paper.toml")
    run = run_sweep(spec, "results/sweep")      # or: fasjax sweep SPEC.toml --out DIR
    results = load_results("results/sweep")     # per-trajectory metrics, in sweep order
"""

from .runner import SweepRun, run_sweep
from .scenarios import ChunkDraw, chunk_key, controller_config, draw_chunk
from .spec import FAMILIES, ChunkInfo, SpecError, SweepSpec, load_spec, parse_spec
from .statistics import statistics
from .store import load_results, merge_folders, stored_spec
from .summary import summarize, write_summary

__all__ = ["FAMILIES", "ChunkDraw", "ChunkInfo", "SpecError", "SweepRun", "SweepSpec",
           "chunk_key", "controller_config", "draw_chunk", "load_results", "load_spec",
           "merge_folders", "parse_spec", "run_sweep", "statistics", "stored_spec",
           "summarize", "write_summary"]
