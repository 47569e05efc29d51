"""Running the tuner: resume after SIGKILL, NaN stop, rejected steps, foreign checkpoints."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fasjax as fj
import tuning
from tuning import baseline, checkpoint, optimize

ROOT = Path(__file__).resolve().parents[1]
TINY = """
[params]
per_channel_epsilon = false
[simulation]
t_final = 0.2
[train]
batch = 2
[test]
batch = 4
section5_t_final = 0.2
[optimizer]
iterations = 24
patience = 0
[checkpoint]
every = 4
[baseline]
methods = ["random_search"]
budget_factor = 0.5
"""


def _env(cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_NUM_CPU_DEVICES="1",
               JAX_COMPILATION_CACHE_DIR=str(cache),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", FASJAX_COMPILATION_CACHE="1")
    env.pop("XLA_FLAGS", None)
    return env


def _cli(spec: Path, out: Path, env: dict, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fasjax", "tune", str(spec), "--out",
                             str(out), "--quiet", *extra], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _ckpt_iteration(path: Path) -> int:
    try:
        with np.load(path, allow_pickle=False) as z:
            return int(z["iteration"])
    except (OSError, ValueError, KeyError, EOFError):
        return -1


def test_cli_resumes_after_sigkill_to_the_same_result_and_guards_its_outputs(tmp_path):
    env = _env(tmp_path / "jax-cache")
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY + "[debug]\nsleep = 0.05\n")
    # the uninterrupted reference run (no comparison: only the training result matters here)
    ref = _cli(spec, tmp_path / "ref", env, "--no-compare")
    out, err = ref.communicate(timeout=900)
    assert ref.returncode == 0, err
    # the same run, killed with SIGKILL after its second checkpoint, then restarted
    proc = _cli(spec, tmp_path / "run", env, "--no-compare")
    ckpt_path = tmp_path / "run" / "checkpoint.npz"
    deadline = time.time() + 240
    while _ckpt_iteration(ckpt_path) < 8 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=300)
    killed_at = _ckpt_iteration(ckpt_path)
    assert 8 <= killed_at < 24 and not (tmp_path / "run" / "tuned_gains.json").exists()
    again = _cli(spec, tmp_path / "run", env, "--no-compare")
    out2, err2 = again.communicate(timeout=900)
    assert again.returncode == 0, err2
    assert f"resuming from {ckpt_path} at iteration {killed_at}" in out2
    with np.load(tmp_path / "ref" / "checkpoint.npz") as a, np.load(ckpt_path) as b:
        for key in ("theta", "best_theta", "best_loss", "iteration", "history/loss",
                    "history/grad_norm", "opt_000", "opt_001", "opt_002"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    ref_gains = json.loads((tmp_path / "ref" / "tuned_gains.json").read_text())
    run_gains = json.loads((tmp_path / "run" / "tuned_gains.json").read_text())
    for key in ("x_poles", "z_poles", "epsilon", "mu"):
        assert ref_gains[key] == run_gains[key]
    # the tuned gains load through the API (validated again by Config.replace)
    cfg = fj.paper_setup().replace(**fj.load_gains(tmp_path / "run" / "tuned_gains.json"))
    assert cfg.gains_variant == "custom" and cfg.epsilon == run_gains["epsilon"]
    hist = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert hist[0].startswith("iteration,loss,grad_norm") and len(hist) == 25
    for name in ("loss.png", "eigenvalues.png", "baseline.png", "baseline_random_search.npz"):
        assert (tmp_path / "run" / name).exists(), name

    # another spec on the same directory: refused before anything runs
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("batch = 2", "batch = 3"))
    bad = _cli(other, tmp_path / "run", env)
    _, err3 = bad.communicate(timeout=600)
    assert bad.returncode == 2 and "written for another spec" in err3
    assert len(err3.strip().splitlines()) == 1


def _fake(problem, f, grad):
    """Replace the rollout loss by an analytic one (no compilation)."""
    problem.value_and_grad = lambda theta, mode=None: (f(theta), grad(theta), {"fake": 0.0})
    return problem


@pytest.fixture()
def tiny_problem():
    return tuning.build_problem(tuning.spec_from_dict({
        "simulation": {"t_final": 0.2}, "train": {"batch": 2},
        "optimizer": {"iterations": 10, "patience": 0, "learning_rate": 0.1},
        "checkpoint": {"every": 2}}))


def test_rejected_step_keeps_theta_and_optimiser_state_and_halves_the_step(tiny_problem,
                                                                          tmp_path):
    target = tiny_problem.theta0 + 1.0
    prob = _fake(tiny_problem, lambda th: float(np.sum((th - target) ** 2)),
                 lambda th: 2 * (th - target))
    calls = []
    real_check = prob.check

    def check(theta):
        calls.append(theta.copy())
        if len(calls) in (3, 4):
            raise ValueError("rejected by the core")
        return real_check(theta)

    prob.check = check
    state = optimize.train(prob, tmp_path, progress=False, log=lambda s: None)
    acc = state.history["accepted"]
    assert acc[:5] == [1.0, 1.0, 0.0, 0.0, 1.0]
    th = np.asarray([[state.history[f"theta_{n}"][i] for n in prob.pmap.names]
                     for i in range(5)])
    np.testing.assert_array_equal(th[2], th[3])  # a rejected step leaves theta
    np.testing.assert_array_equal(th[3], th[4])
    assert state.history["trust"][:5] == [1.0, 1.0, 1.0, 0.5, 0.25]
    # the accepted step after two rejections is the optax step the state gave, x 0.25
    np.testing.assert_allclose(th[4] + 0.25 * (calls[2] - th[2]), calls[4], rtol=0,
                               atol=1e-12)
    assert state.stop_reason == "iterations" and state.best_loss < prob.value_and_grad(
        prob.theta0)[0]


@pytest.mark.parametrize("input_bound", ["augmented_lagrangian", "none"])
def test_keep_feasible_keeps_the_bound_only_where_the_spec_sets_one(tiny_problem, tmp_path,
                                                                    input_bound):
    """An analytic loss whose minimum lies beyond the input bound (any rise of the first
    parameter exceeds it): with a bound, ``keep_feasible`` takes every step that leaves it
    back and the best point stays feasible; with ``input_bound = "none"`` nothing is
    infeasible and the run descends towards the unconstrained minimum."""
    theta0 = tiny_problem.theta0.copy()
    target = theta0 + 1.0

    def f(th):
        return float(np.sum((th - target) ** 2))

    prob = tiny_problem
    prob.value_and_grad = lambda th, mode=None: (
        f(th), 2 * (th - target), {"objective": f(th), "violation": max(0.0, th[0] - theta0[0])})
    spec = prob.spec
    prob.spec = dataclasses.replace(
        spec, constraint=dataclasses.replace(spec.constraint, input_bound=input_bound,
                                             keep_feasible=True),
        optimizer=dataclasses.replace(spec.optimizer, iterations=40, max_rejections=40))
    state = optimize.train(prob, tmp_path, progress=False, log=lambda s: None)
    assert state.best_theta is not None
    if input_bound == "none":
        assert state.best_loss < 0.25 * f(theta0)
        assert state.best_theta[0] > theta0[0] + 0.5
    else:
        assert state.best_feasible and state.best_theta[0] <= theta0[0]
        assert 0.0 in state.history["accepted"]  # steps were taken back


def test_a_copy_with_another_horizon_compiles_its_own_loss(tiny_problem):
    """Copies made with dataclasses.replace share the compiled losses: a copy whose horizon
    differs gets the value of a problem built afresh for its spec, and a copy that changes
    only the optimiser reuses the compiled function."""
    prob = tiny_problem
    theta = prob.theta0
    v0 = prob.value(theta)[0]
    spec2 = dataclasses.replace(prob.spec, simulation=dataclasses.replace(
        prob.spec.simulation, t_final=0.1))
    v_copy = dataclasses.replace(prob, spec=spec2).value(theta)[0]
    assert v_copy == pytest.approx(tuning.build_problem(spec2).value(theta)[0], rel=1e-6)
    assert v_copy != pytest.approx(v0, rel=1e-3)
    n = len(prob._compiled)
    same = dataclasses.replace(prob, spec=dataclasses.replace(
        prob.spec, optimizer=dataclasses.replace(prob.spec.optimizer, iterations=3)))
    assert same.value(theta)[0] == v0 and len(prob._compiled) == n


def test_one_non_finite_loss_after_a_step_sends_theta_back_to_the_best_point(tiny_problem,
                                                                             tmp_path):
    count = {"n": 0}
    seen: list[np.ndarray] = []

    def f(th):
        count["n"] += 1
        seen.append(np.array(th))
        return float("nan") if count["n"] == 6 else float(np.sum(th ** 2))

    prob = _fake(tiny_problem, f, lambda th: 2 * th)
    state = optimize.train(prob, tmp_path, progress=False, log=lambda s: None)
    # the sixth evaluation (iteration 5's theta) failed: the seventh is at iteration 4's theta
    np.testing.assert_array_equal(seen[6], seen[4])
    assert state.stop_reason == "iterations" and len(state.history["loss"]) == \
        prob.spec.optimizer.iterations
    assert state.best_loss < float(np.sum(prob.theta0 ** 2))


def test_nan_loss_stops_naming_the_iteration_and_keeps_the_last_checkpoint(tiny_problem,
                                                                           tmp_path):
    count = {"n": 0}

    def f(th):  # non-finite from the sixth evaluation on: the retreat cannot help
        count["n"] += 1
        return float("nan") if count["n"] >= 6 else float(np.sum(th ** 2))

    prob = _fake(tiny_problem, f, lambda th: 2 * th)
    with pytest.raises(optimize.NonFiniteError,
                       match=r"loss became non-finite at iteration 5 .*\(iteration 4\)"):
        optimize.train(prob, tmp_path, progress=False, log=lambda s: None)
    with np.load(tmp_path / "checkpoint.npz") as z:
        assert int(z["iteration"]) == 4 and len(z["history/loss"]) == 4
    grad_nan = _fake(tiny_problem, lambda th: 1.0, lambda th: th * np.nan)
    with pytest.raises(optimize.NonFiniteError, match="gradient became non-finite at "
                                                      "iteration 4"):
        optimize.train(grad_nan, tmp_path, progress=False, log=lambda s: None)


def test_nan_injected_by_the_spec_option_stops_the_cli_with_status_1(tiny_problem, tmp_path,
                                                                     monkeypatch, capsys):
    spec = dataclasses.replace(tiny_problem.spec,
                               debug=tuning.spec.Debug(nan_at_iteration=3))
    prob = _fake(dataclasses.replace(tiny_problem, spec=spec),
                 lambda th: float(np.sum(th ** 2)), lambda th: 2 * th)
    with pytest.raises(optimize.NonFiniteError, match=r"at iteration 3 .*\(iteration 2\)"):
        optimize.train(prob, tmp_path, progress=False, log=lambda s: None)

    def fake_tune(*args, **kwargs):
        optimize.train(prob, tmp_path / "cli", progress=False, log=lambda s: None)

    monkeypatch.setattr(tuning, "tune", fake_tune)
    from fasjax.cli import main

    assert main(["tune", "--out", str(tmp_path / "cli")]) == 1
    err = capsys.readouterr().err
    assert "non-finite at iteration 3" in err and "iteration 2" in err
    assert not (tmp_path / "cli" / "tuned_gains.json").exists()


def test_checkpoint_of_another_spec_is_refused(tiny_problem, tmp_path):
    prob = _fake(tiny_problem, lambda th: float(np.sum(th ** 2)), lambda th: 2 * th)
    optimize.train(prob, tmp_path, progress=False, log=lambda s: None)
    other = tuning.spec_from_dict({"train": {"batch": 3}})
    with pytest.raises(ValueError, match="written for another spec"):
        tuning.tune(other, tmp_path, progress=False, log=lambda s: None)
    with pytest.raises(ValueError, match="written for another spec"):
        checkpoint.load(tmp_path / "checkpoint.npz", tuning.spec_hash(other), None)


@pytest.mark.parametrize("method", ["random_search", "cma"])
def test_baseline_cache_replays_an_interrupted_search(tmp_path, method):
    pytest.importorskip("cma") if method == "cma" else None
    target = np.array([0.3, -0.2, 0.5])
    evaluated = []

    def value(th):
        evaluated.append(th.copy())
        if len(evaluated) == 9 and stop["now"]:
            raise KeyboardInterrupt  # a kill between two evaluations
        return float(np.sum((th - target) ** 2))

    stop = {"now": False}
    kw = dict(theta0=np.zeros(3), n_evals=20, sigma=0.3, seed=4, every=2, spec_hash="h")
    best_ref, trace_ref, _ = baseline.run_baseline(method, value, lambda th: None,
                                                   out_dir=tmp_path / "ref", **kw)
    evaluated.clear()
    stop["now"] = True
    with pytest.raises(KeyboardInterrupt):
        baseline.run_baseline(method, value, lambda th: None, out_dir=tmp_path / "run", **kw)
    stop["now"] = False
    evaluated.clear()
    best, trace, replayed = baseline.run_baseline(method, value, lambda th: None,
                                                  out_dir=tmp_path / "run", **kw)
    assert replayed == 8 and len(evaluated) == 20 - 8  # cached values are not recomputed
    np.testing.assert_array_equal(best, best_ref)
    assert trace == trace_ref and len(trace) == 20
    assert min(trace) < trace[0]  # the search makes progress on a quadratic


def test_tuning_figures_and_comparison_pass_the_checks(tmp_path, monkeypatch):
    from _figures import check_figures
    from _outputs import check_summary

    from tuning import plots

    drawn = {}
    save_all = plots.save_all

    def keep(out, history, curves):  # the data the run draws, for the same functions
        drawn.update(history=history, curves=curves)
        return save_all(out, history, curves)

    monkeypatch.setattr(plots, "save_all", keep)

    spec = tuning.spec_from_dict({
        "params": {"per_channel_epsilon": False}, "simulation": {"t_final": 0.2},
        "train": {"batch": 2}, "test": {"batch": 2, "section5": False},
        "optimizer": {"iterations": 3, "patience": 0}, "checkpoint": {"every": 3},
        "baseline": {"methods": ["random_search"], "budget_factor": 0.5}})
    result = tuning.tune(spec, tmp_path, progress=False, log=lambda s: None)
    doc = check_summary(tmp_path / "comparison.json", "tune_comparison")
    assert doc["format"] == "fasjax-tune-comparison/1" and doc["verdict"] == result.verdict
    figs = plots.make_figures(drawn["history"], drawn["curves"])
    assert set(figs) == {"loss.png", "eigenvalues.png", "baseline.png"}
    assert all((tmp_path / name).exists() for name in figs)
    check_figures(figs)
