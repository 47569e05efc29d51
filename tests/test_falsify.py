"""``fasjax falsify``: the space keeps its bounds, the gradient is the objective's, the search
reaches an analytic worst case, the worst case re-simulates outside fasjax, a killed run
resumes to the same worst.json."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _closed_loop import simulate as numpy_simulate
from hypothesis import given, settings
from hypothesis import strategies as st

import fasjax as fj
from fasjax import falsify as fz
from fasjax._reference import state_on_reference
from fasjax.errors import SpecError
from fasjax.falsify import DisturbanceSpace, Property, project_l1, spread_frequencies

ROOT = Path(__file__).resolve().parents[1]
ON_REF = tuple(state_on_reference(fj.PaperReference(), 9.8))


def _space(**kw):
    base = dict(frequencies=tuple(spread_frequencies(4, 0.5, 8.0)), amplitude=(0.02, 0.03, 0.05),
                x0_centre=ON_REF)
    return DisturbanceSpace(**(base | kw))


# ---- the space -------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=7, max_size=7), st.integers(0, 2**31 - 1))
def test_l1_projection_is_the_nearest_point_of_the_ball(v, seed):
    v = np.asarray(v)
    w = project_l1(v)
    assert np.sum(np.abs(w)) <= 1 + 1e-12
    if np.sum(np.abs(v)) <= 1:
        np.testing.assert_array_equal(w, v)
    else:
        assert np.sum(np.abs(w)) == pytest.approx(1.0, abs=1e-12)
    # no point of the ball is nearer (random points, and the corners)
    rng = np.random.default_rng(seed)
    u = rng.exponential(size=(500, 8))
    cand = (u[:, :7] / u.sum(axis=1, keepdims=True)) * rng.choice([-1, 1], size=(500, 7))
    cand = np.concatenate([cand, np.eye(7), -np.eye(7)])
    assert np.linalg.norm(v - w) <= np.min(np.linalg.norm(v - cand, axis=1)) + 1e-12


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.1, 3.0))
def test_every_projected_point_keeps_the_peak_and_rate_bounds(seed, scale):
    space = _space(rate=(0.05, 0.5, 0.2), bias=True, mass=(0.9, 1.1), inertia=(0.008, 0.012),
                   x0_half_width=(0.1, 0.0, 0.05, 0.0, 0.0, 0.0))
    rng = np.random.default_rng(seed)
    z = space.project(scale * rng.standard_normal((5, space.size)))
    assert np.all(space.contains(z))
    t = np.linspace(0.0, 20.0, 20001)
    w = np.asarray(space.frequencies)
    for p in z:
        case = space.describe(p)
        d = case["disturbance"]
        s, c, b = np.asarray(d["sin"]), np.asarray(d["cos"]), np.asarray(d["bias"])
        val = b + np.sin(np.outer(t, w)) @ s.T + np.cos(np.outer(t, w)) @ c.T
        rate = np.cos(np.outer(t, w)) @ (s * w).T - np.sin(np.outer(t, w)) @ (c * w).T
        assert np.all(np.max(np.abs(val), axis=0) <= np.asarray(space.amplitude) + 1e-12)
        assert np.all(np.max(np.abs(rate), axis=0) <= np.asarray(space.rate) + 1e-12)
        assert 0.9 - 1e-12 <= case["mass"] <= 1.1 + 1e-12
        assert abs(case["x0"][0] - ON_REF[0]) <= 0.1 + 1e-12 and case["x0"][1] == ON_REF[1]


# ---- the objective's gradient ------------------------------------------------------------
@pytest.mark.parametrize("name,mode", [("max_abs_ez", "reverse"), ("input_bound", "forward")])
def test_gradient_matches_central_differences(name, mode):
    cfg = fj.paper_setup(disturbance=None)
    space = _space(mass=(0.9, 1.1), x0_half_width=(0.05, 0.05, 0.02, 0.0, 0.0, 0.0))
    prop = Property(name, threshold=0.01 if name != "input_bound" else 1.0, t_start=0.4)
    obj = fz.Objective(cfg, fj.make_controller(cfg), space, prop, horizon=1.0, dt=0.005,
                       precision="float64", smooth_p=8.0, gradient=mode)
    z = space.project(space.sample(np.random.default_rng(3), 3, "uniform"))
    g = obj.values_and_grads(z)["grad"]
    h = 1e-6
    per_channel = space.n_coefficients
    for j in (0, per_channel + 2, 2 * per_channel + 5, space.size - 2, space.size - 1):
        e = np.zeros(space.size)
        e[j] = h
        fd = (obj.values(z + e)["smooth"] - obj.values(z - e)["smooth"]) / (2 * h)
        np.testing.assert_allclose(g[:, j], fd, rtol=2e-5, atol=1e-7 * np.max(np.abs(g)))


# ---- an analytic worst case --------------------------------------------------------------
def test_search_reaches_the_analytic_worst_case_of_the_z_channel():
    """With the nominal model the z error obeys e'' + k1 e' + k0 e = d2 exactly (the law
    computes R1 from the model, eqs. 6-7). With d2's coefficients in an l1 ball of radius A,
    |e_z(t)| <= A max_k |H(i w_k)|, H(s) = 1/(s^2 + k1 s + k0), attained by the coefficient of
    the frequency with the largest gain once the transient has decayed."""
    cfg = fj.paper_setup(z_poles=(-0.6 + 2.0j, -0.6 - 2.0j), robust=False, disturbance=None)
    k0, k1 = fj.design(cfg).z.K
    A = 0.02
    space = DisturbanceSpace(frequencies=tuple(np.linspace(0.5, 4.0, 6)), amplitude=(0.0, A, 0.0),
                             x0_centre=ON_REF)
    w = np.concatenate([[0.0], space.frequencies])
    expected = A * np.max(np.abs(1.0 / ((1j * w) ** 2 + k1 * 1j * w + k0)))
    prop = Property("max_abs_ez", threshold=1.0, t_start=12.0)
    obj = fz.Objective(cfg, fj.make_controller(cfg), space, prop, horizon=18.0, dt=0.005,
                       smooth_p=32.0)
    ev = fz.Evaluator(obj, None, gradient_cost=1.0, budget=16 * 30)
    fz.run_method("gradient", ev, space, 0, 16)
    assert ev.best_value == pytest.approx(expected, rel=0.01)
    assert ev.best_value <= expected * (1 + 2e-3)  # the bound holds (float32, the transient)


# ---- the command: worst.json re-simulated outside fasjax, resume after SIGKILL -----------
TINY = """
name = "tiny"
horizon = 1.0
dt = 0.005
budget = 24
batch = 4
gradient_cost = 2.0
methods = {methods}
[space]
frequencies = 3
omega_min = 1.0
omega_max = 6.0
amplitude = [0.02, 0.02, 0.02]
mass = [0.95, 1.05]
inertia = [0.0095, 0.0105]
x0_half_width = [0.02, 0.02, 0.01, 0.0, 0.0, 0.0]
[[properties]]
name = "max_abs_ex"
threshold = 0.005
t_start = 0.5
[options.gradient]
starts = 4
"""


def test_worst_case_re_simulates_outside_fasjax(tmp_path):
    spec = fz.parse_spec(TINY.format(methods='["monte_carlo", "one_plus_one"]'))
    result = fz.falsify(spec, tmp_path / "out", quiet=True)
    worst = json.loads((tmp_path / "out" / "worst.json").read_text())
    assert worst["format"] == "fasjax-worst/1"
    prop = worst["properties"][0]
    case = prop["cases"]["fas"]
    g = case["gains"]
    gains = fj.design(fj.paper_setup(x_poles=tuple(g["x_poles"]), z_poles=tuple(g["z_poles"]),
                                     epsilon=g["epsilon"], mu=g["mu"], rho=tuple(g["rho"])))
    d = case["disturbance"]
    w = np.asarray(d["frequencies"])

    def dist(t):
        return (np.asarray(d["bias"]) + np.asarray(d["sin"]) @ np.sin(w * t)
                + np.asarray(d["cos"]) @ np.cos(w * t))

    sim = numpy_simulate(np.asarray(case["x0"]), worst["horizon"], worst["dt"], gains.x.K,
                         gains.z.K, dist, mass=case["mass"], inertia=case["inertia"],
                         mass_nominal=worst["mass_nominal"],
                         inertia_nominal=worst["inertia_nominal"], g=worst["gravity"])
    window = sim["time"] >= prop["t_start"] - 1e-12
    e_x = sim["states"][window, 0] - sim["reference"][window, 0]
    assert case["objective_f64"] == pytest.approx(np.max(np.abs(e_x)) / prop["threshold"],
                                                  rel=1e-9)
    assert case["falsified"] == (case["objective_f64"] > 1)
    best = max(r.best_value for r in result.runs[("fas", "max_abs_ex")])
    assert case["objective"] == best and abs(case["objective"] / case["objective_f64"] - 1) < 1e-4
    assert set(case["by_method"]) == {"monte_carlo", "one_plus_one"}


def _without_seconds(doc):
    if isinstance(doc, dict):
        return {k: _without_seconds(v) for k, v in doc.items() if k != "seconds"}
    if isinstance(doc, list):
        return [_without_seconds(v) for v in doc]
    return doc


def _cli(spec: Path, out: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fasjax", "falsify", str(spec), "--out",
                             str(out), "--quiet"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _calls(path: Path) -> int:
    from fasjax._folder import read_npz

    arrays = read_npz(path, set_aside=False) if path.exists() else None
    return -1 if arrays is None else int(arrays["n_calls"])


@pytest.mark.slow
def test_sigkill_then_the_same_command_gives_the_same_worst_json(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(TINY.format(methods='["gradient", "monte_carlo"]').replace(
        "budget = 24", "budget = 40"))
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_NUM_CPU_DEVICES="1",
               JAX_COMPILATION_CACHE_DIR=str(tmp_path / "cache"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", FASJAX_COMPILATION_CACHE="1")
    ref = _cli(spec, tmp_path / "ref", env)
    assert ref.wait(timeout=900) == 0, ref.stderr.read()
    proc = _cli(spec, tmp_path / "run", env)
    cache = tmp_path / "run" / "parts" / "fas__max_abs_ex__gradient__s0.npz"
    deadline = time.time() + 600
    while _calls(cache) < 2 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "run" / "worst.json").exists()
    again = _cli(spec, tmp_path / "run", env)
    assert again.wait(timeout=900) == 0, again.stderr.read()
    a = json.loads((tmp_path / "ref" / "worst.json").read_text())
    b = json.loads((tmp_path / "run" / "worst.json").read_text())
    assert _without_seconds(a) == _without_seconds(b)
    assert math.isfinite(a["properties"][0]["cases"]["fas"]["objective_f64"])


class _QuadraticEvaluator:
    """The Evaluator's interface on an analytic objective, -|z - peak|^2 (no rollout)."""

    def __init__(self, peak, budget, gradient_cost=2.0):
        self.peak, self.budget, self.gradient_cost = peak, float(budget), gradient_cost
        self.rollouts, self.calls = 0.0, []

    def cost(self, n, grad):
        return n * (self.gradient_cost if grad else 1.0)

    def affordable(self, n, grad):
        return self.rollouts + self.cost(n, grad) <= self.budget

    def __call__(self, z, grad=False):
        self.rollouts += self.cost(len(z), grad)
        self.calls.append((np.array(z), grad))
        value = -np.sum((z - self.peak) ** 2, axis=1)
        out = {"exact": value, "smooth": value, "admissible": np.ones(len(z), bool)}
        if grad:
            out["grad"] = -2 * (z - self.peak)
        return out


def _small_space():
    """Two disturbed channels of three coefficients (bias, one sine, one cosine), a mass box
    and one initial-state entry: 6 x 6 x 2 x 2 = 144 vertices, few enough to enumerate."""
    return DisturbanceSpace(frequencies=(2.0,), amplitude=(0.02, 0.0, 0.05), x0_centre=ON_REF,
                            bias=True, mass=(0.9, 1.1),
                            x0_half_width=(0.1, 0.0, 0.0, 0.0, 0.0, 0.0))


def _vertices(space):
    """Every vertex of the space, enumerated: each l1 block at +-1 on one coefficient, each
    box entry at +-1."""
    import itertools

    k = space.n_coefficients
    corners = [s * np.eye(k)[j] for j in range(k) for s in (1.0, -1.0)]
    boxes = space.size - len(space.active) * k
    out = [np.concatenate(list(blocks) + [np.asarray(signs)])
           for blocks in itertools.product(corners, repeat=len(space.active))
           for signs in itertools.product((1.0, -1.0), repeat=boxes)]
    return np.asarray(out)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_vertex_maximises_a_linear_function_over_the_space(seed):
    space = _small_space()
    verts = _vertices(space)
    assert verts.shape == (144, space.size)
    g = np.random.default_rng(seed).standard_normal((3, space.size))
    v = space.vertex(g)
    assert np.all(space.contains(v))
    np.testing.assert_allclose(np.sum(g * v, axis=1), np.max(g @ verts.T, axis=1), rtol=1e-12)
    # no point of the space does better (random points inside it)
    z = space.project(3 * np.random.default_rng(seed + 1).standard_normal((400, space.size)))
    assert np.all(np.max(g @ z.T, axis=1) <= np.sum(g * v, axis=1) + 1e-12)


class _PeakEvaluator(_QuadraticEvaluator):
    """The Evaluator's interface on the peak of a linear response, max_r |M z|_r (convex,
    no rollout): its maximum over the space lies at a vertex."""

    def __init__(self, M, budget, gradient_cost=2.0):
        super().__init__(None, budget, gradient_cost)
        self.M, self.best_value = M, -np.inf

    def __call__(self, z, grad=False):
        self.rollouts += self.cost(len(z), grad)
        y = z @ self.M.T
        r = np.argmax(np.abs(y), axis=1)
        value = np.abs(y[np.arange(len(z)), r])
        self.best_value = max(self.best_value, float(np.max(value)))
        out = {"exact": value, "smooth": value, "admissible": np.ones(len(z), bool)}
        if grad:
            out["grad"] = np.sign(y[np.arange(len(z)), r])[:, None] * self.M[r]
        self.calls.append((np.array(z), value, out.get("grad")))
        return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vertex_ascent_climbs_a_convex_peak_to_its_maximum(seed):
    from fasjax.falsify._search import gradient_ascent

    space = _small_space()
    verts = _vertices(space)
    M = np.random.default_rng(seed).standard_normal((5, space.size))
    best = np.max(np.abs(verts @ M.T))  # the maximum, at a vertex
    ev = _PeakEvaluator(M, budget=(2.0 + 1.0) * 4 * 12)
    gradient_ascent(ev, space, np.random.default_rng(seed), 32, starts=4)
    assert ev.best_value == pytest.approx(best, rel=1e-12)
    assert ev.rollouts <= ev.budget
    # calls alternate: gradients at the points, then the vertices they pick
    grads, vertices = ev.calls[0::2], ev.calls[1::2]
    assert all(g is not None for _, _, g in grads) and all(g is None for _, _, g in vertices)
    restarts = 0
    for (z, f, g), (v, fv, _), nxt in zip(grads, vertices, grads[1:] + [None], strict=True):
        assert z.shape == (4, space.size)
        # each vertex maximises the linearisation over every vertex of the space ...
        np.testing.assert_allclose(np.sum(g * v, axis=1), np.max(g @ verts.T, axis=1),
                                   rtol=1e-12)
        # ... and, the peak being convex, does not lower the value (f(v) >= f + <g, v - z>)
        assert np.all(fv >= f - 1e-12)
        if nxt is not None:  # a point moves to its vertex unless it was already there
            stay = np.all(np.abs(v - z) <= 1e-12, axis=1)
            np.testing.assert_array_equal(nxt[0][~stay], v[~stay])
            assert not np.any(np.all(np.abs(nxt[0][stay] - v[stay]) <= 1e-12, axis=1))
            restarts += int(stay.sum())
    assert restarts > 0


def test_screened_ascent_starts_from_the_best_monte_carlo_points():
    from fasjax.falsify._search import gradient_ascent

    space = _space()
    peak = space.project(space.sample(np.random.default_rng(5), 1))[0]
    ev = _QuadraticEvaluator(peak, budget=400)
    gradient_ascent(ev, space, np.random.default_rng(0), 4, screen=0.25)
    first = next(i for i, (_, g) in enumerate(ev.calls) if g)
    screened = [z for z, _ in ev.calls[:first]]
    assert sum(len(z) for z in screened) == 100  # a quarter of the budget, 4 points a call
    pool = np.concatenate(screened)
    best = pool[np.argsort(np.sum((pool - peak) ** 2, axis=1), kind="stable")[:4]]
    first_ascent = next(z for z, g in ev.calls if g)
    np.testing.assert_array_equal(first_ascent, best)
    assert ev.rollouts <= ev.budget


def test_falsify_figures_and_summary_pass_the_checks(tmp_path):
    from _figures import check_figures
    from _outputs import check_summary

    from fasjax.falsify._report import make_figures

    # the spec of test_worst_case_re_simulates_outside_fasjax: its compiled programs reused
    text = TINY.format(methods='["monte_carlo", "one_plus_one"]')
    result = fz.falsify(fz.parse_spec(text), tmp_path / "out", quiet=True)
    figs = make_figures(result)
    assert set(figs) == {"search_fas_max_abs_ex.png", "worst_fas_max_abs_ex.png"}
    assert all((tmp_path / "out" / "figures" / name).exists() for name in figs)
    check_figures(figs)
    summary = check_summary(tmp_path / "out" / "summary.json", "falsify_summary")
    assert [r["property"] for r in summary["results"]] == ["max_abs_ex"]
    report = (tmp_path / "out" / "report.md").read_text()
    assert report.index("## Findings") < report.index("## `fas`")


@pytest.mark.parametrize("table, value, words", [
    ("gradient", "starts = 0", ("options.gradient.starts", "integer >= 1")),
    ("gradient", "optimizer = 'vertx'", ("options.gradient.optimizer", "vertex")),
    ("cma_es", "popsize = 2.5", ("options.cma_es.popsize", "integer")),
])
def test_method_options_are_checked_before_anything_runs(table, value, words):
    text = TINY.replace("[options.gradient]\nstarts = 4\n", "").format(
        methods='["gradient", "cma_es"]') + f"[options.{table}]\n{value}\n"
    with pytest.raises(SpecError) as err:
        fz.parse_spec(text)
    assert all(w in str(err.value) for w in words), str(err.value)
    default = TINY.replace("[options.gradient]\nstarts = 4\n", "")
    assert fz.parse_spec(default.format(methods='["gradient"]'))["options"]["gradient"][
        "starts"] == 8
