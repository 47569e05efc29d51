"""Regenerate the figure gallery: every figure each command writes, on small, fast runs.

    python docs/gallery.py            # all commands (several minutes on two cores)
    python docs/gallery.py sweep tune # some of them

Each command runs from the command line into a temporary folder, on the settings below (short
horizons, small batches: the figures show what each command draws, not research results);
every PNG it writes is copied into ``docs/gallery/<command>/`` and ``docs/gallery.md`` lists
them, one section per command, each figure with a sentence saying what it shows. The JSON
schemas of the summaries (``docs/schemas``) are written again too.
"""

from __future__ import annotations

import fnmatch
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

DOCS = pathlib.Path(__file__).resolve().parent
ROOT = DOCS.parent
GALLERY = DOCS / "gallery"

SWEEP_SPEC = """
name = "gallery-grid"
samples = 24
horizon = 6.0
dt = 0.002
seed = 1
chunk_size = 24
block = 24
worst = 2
controllers = ["fas", "fas_nominal"]
[families.sinusoid]
phase = [0.0, 6.283185307179586]
[families.initial_state]
scale = [0.05, 0.05, 0.05, 0.0, 0.0, 0.0]
[grid]
"sinusoid.amplitude" = [0.0, 0.02, 0.1, 0.5]
"sinusoid.frequency" = [1.0, 4.0]
"""

TUNE_SPEC = """
[params]
per_channel_epsilon = false
[simulation]
t_final = 1.0
[train]
batch = 4
[test]
batch = 8
section5_t_final = 1.0
[optimizer]
iterations = 16
patience = 0
[baseline]
methods = ["random_search", "cma"]
budget_factor = 0.5
"""

FALSIFY_SPEC = """
name = "gallery"
horizon = 2.0
dt = 0.005
budget = 48
batch = 8
gradient_cost = 2.0
methods = ["gradient", "monte_carlo", "cma_es", "one_plus_one"]
[space]
frequencies = 4
omega_min = 0.5
omega_max = 8.0
amplitude = [0.02, 0.02, 0.02]
mass = [0.95, 1.05]
inertia = [0.0095, 0.0105]
x0_half_width = [0.02, 0.02, 0.01, 0.0, 0.0, 0.0]
[[properties]]
name = "max_abs_ex"
threshold = 0.005
t_start = 1.0
[[properties]]
name = "input_bound"
threshold = 1.0
"""

#: command -> (what the run is, arguments after "fasjax <command>" with {out}, {spec})
RUNS: dict[str, tuple[str, str | None, list[str]]] = {
    "reproduce": ("`fasjax reproduce --t-final 10 --no-sensitivity --dpi 150`: the paper's "
                  "two cases over 10 s", None,
                  ["--out", "{out}", "--t-final", "10", "--no-sensitivity", "--dpi", "150"]),
    "sweep": ("`fasjax sweep` of a 4 x 2 grid (sinusoid amplitude x frequency), 24 draws per "
              "cell over 6 s, the two worst trajectories per controller", SWEEP_SPEC,
              ["{spec}", "--out", "{out}", "--workers", "1"]),
    "compare": ("`fasjax compare --t-final 10 --batch 16 --batch-t-final 5`: the four default "
                "controllers", None,
                ["--out", "{out}", "--t-final", "10", "--batch", "16", "--batch-t-final",
                 "5"]),
    "tune": ("`fasjax tune` of a tiny problem (16 iterations, 1 s rollouts, batch 4) against "
             "random search and CMA-ES", TUNE_SPEC, ["{spec}", "--out", "{out}"]),
    "falsify": ("`fasjax falsify` of two properties of the paper's controller (2 s, 48 "
                "rollouts per search, the four methods)", FALSIFY_SPEC,
                ["{spec}", "--out", "{out}"]),
}

#: file name pattern -> the sentence that says what the figure shows
CAPTIONS: dict[str, str] = {
    "fig2_states.png": "Paper Fig. 2: x, z and θ against the reference (dashed, on top), "
                       "with beside each state its deviation from the reference at the error "
                       "scale, where the cases with and without the compensator part.",
    "fig3_errors.png": "Paper Fig. 3: the tracking errors e_x, e_z against time, each panel "
                       "titled with the measured reduction of its maximum beside the paper's.",
    "fig4_trajectory.png": "Paper Fig. 4: the x–z path against the reference circle, the "
                           "same paths with their deviation magnified by a stated factor, "
                           "and the distance to the reference point against time.",
    "fig5_thrusts.png": "Paper Fig. 5: rotor thrusts f1, f2 on one scale and their "
                        "difference Δf in mN, checked against the paper's claim that it "
                        "settles to zero.",
    "fig_lyapunov.png": "Theorem 1 and Assumption 2 along the trajectories: V_z, V_x against "
                        "the envelope of eq. (34) and the bounds ε/μ, ε/(2μ); the lumped "
                        "disturbances against ρ1, ρ2.",
    "ecdf_errors.png": "Empirical distribution functions of the four error metrics per "
                       "controller over the trajectories that did not fail.",
    "hist_errors.png": "Histograms (logarithmic bins) of the same error metrics.",
    "grid_max_abs_ex_p95.png": "95th percentile of max |x − x*| over the grid, one panel per "
                               "controller on one shared colour scale.",
    "grid_max_abs_ez_p95.png": "95th percentile of max |z − z*| over the grid, on one shared "
                               "colour scale.",
    "grid_failure_rate.png": "Failure rate over the grid, on a 0 to 1 colour scale.",
    "grid_theorem1_inside.png": "Fraction of the trajectories inside Theorem 1's bound among "
                                "those that satisfied Assumption 2 (0 to 1); hatched cells "
                                "had none to check.",
    "worst_*.png": "The worst trajectories of one controller (failures first, then the "
                   "largest error): errors, attitude and inputs, a spike clipped to a stated "
                   "range and marked.",
    "paper_errors.png": "The paper scenario from rest at the origin: |x − x*|, |z − z*| per "
                        "controller on a log scale.",
    "paper_inputs.png": "The paper scenario: the commanded inputs u1, u2 per controller "
                        "against the bounds of Assumption 2.",
    "batch_metrics.png": "The Monte-Carlo batch: box plots of the error and input metrics "
                         "per controller (failed trajectories left out) and the failure and "
                         "bound-violation counts.",
    "loss.png": "The training loss and its weighted terms against the iteration.",
    "eigenvalues.png": "Paths of the designed eigenvalues of the x and z subsystems in the "
                       "complex plane during the tuning, against Condition 1's line "
                       "Re λ = −μ/2.",
    "baseline.png": "Best training merit so far against rollouts and wall time: gradient "
                    "descent against the derivative-free searches at the same budget.",
    "search_*.png": "Best objective found so far (value / threshold; above 1 falsifies) "
                    "against rollouts and wall time, per search method.",
    "worst_*_*.png": "The worst case found for a property: tracking errors, inputs against "
                     "their bounds and the searched disturbance against time.",
}


def caption(command: str, name: str) -> str:
    """The sentence of a figure: its exact name first, then the patterns (falsify's worst
    cases before the sweep's)."""
    if name in CAPTIONS:
        return CAPTIONS[name]
    patterns = [p for p in CAPTIONS if "*" in p]
    if command == "falsify":
        patterns.sort(key=lambda p: -p.count("*"))
    for p in patterns:
        if fnmatch.fnmatch(name, p):
            return CAPTIONS[p]
    raise KeyError(f"no caption for {name} of {command}: add one to CAPTIONS")


def run(command: str, work: pathlib.Path) -> tuple[list[pathlib.Path], float]:
    """Run one command on its gallery settings; returns its PNGs and the seconds it took."""
    what, spec_text, args = RUNS[command]
    out = work / command
    spec = work / f"{command}.toml"
    if spec_text is not None:
        spec.write_text(spec_text)
    argv = [a.format(out=out, spec=spec) for a in args]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "fasjax", command, *argv, "--quiet"], cwd=ROOT,
                   env=env, check=True)
    return sorted(out.rglob("*.png")), time.perf_counter() - t0


def main(commands: list[str]) -> None:
    sys.path.insert(0, str(ROOT))
    from fasjax._schemas import write_schemas

    write_schemas(DOCS / "schemas")
    with tempfile.TemporaryDirectory(prefix="fasjax-gallery-") as tmp:
        for command in commands:
            pngs, seconds = run(command, pathlib.Path(tmp))
            folder = GALLERY / command
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            for png in pngs:
                shutil.copyfile(png, folder / png.name)
            print(f"{command}: {len(pngs)} figures in {seconds:.0f} s", file=sys.stderr)
    write_index()


def write_index() -> None:
    """docs/gallery.md from the PNGs under docs/gallery/."""
    lines = ["# Figure gallery", "",
             "Every figure each command writes, from small, fast runs (short horizons, small "
             "batches: they show what each command draws, not research results). "
             "Regenerate with `python docs/gallery.py`.", ""]
    for command, (what, _, _) in RUNS.items():
        folder = GALLERY / command
        if not folder.is_dir():
            continue
        lines += [f"## `fasjax {command}`", "", f"Run: {what}.", ""]
        for png in sorted(folder.glob("*.png")):
            lines += [f"### {png.name}", "", caption(command, png.name), "",
                      f"![{png.name}](gallery/{command}/{png.name})", ""]
    (DOCS / "gallery.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:] or list(RUNS))
