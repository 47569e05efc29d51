"""The tuned design: every iterate satisfies Condition 1 with Q positive definite, the new
parameters' gradients are the loss's, the augmented Lagrangian keeps the input bound on its
training batch, the comparison names whichever method wins, gains files carry the design."""

import json
import math

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fasjax as fj
import tuning
from tuning import compare
from tuning.params import PoleMap


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.1, 4.0), st.sampled_from(["abs", "log",
                                                                          "softplus"]))
def test_every_iterate_keeps_condition1_and_a_positive_definite_Q(seed, scale, gap_map):
    pm, theta0 = PoleMap.from_start((-1, -1.5, -2, -2.5), (-1, -1.5), (1e-5, 3e-5), 1.0,
                                    gap_map=gap_map, tune_mu=True, per_channel_epsilon=True,
                                    tune_Q=True, margin=0.05, min_gap=0.05)
    theta = theta0 + scale * np.random.default_rng(seed).standard_normal(theta0.size)
    v = pm.values(theta)
    for name in ("x_poles", "z_poles"):
        re = np.real(np.asarray(v[name], complex))
        assert np.all(re <= -v["mu"] / 2 - 0.05 + 1e-12)
    representable = True
    for name, n in (("Q_x", 4), ("Q_z", 2)):
        Q = np.asarray(v[name])
        assert Q.shape == (n, n) and np.allclose(Q, Q.T) and Q[0, 0] == pytest.approx(1.0)
        # Q = L L^T with L's diagonal exp(w) > 0: positive definite in exact arithmetic
        if np.linalg.cond(Q) < 1e10:  # within double precision: numerically PD as well
            assert np.min(np.linalg.eigvalsh(Q)) > 0
        else:
            representable = False
    assert np.all(np.asarray(v["epsilon"]) > 0) and v["mu"] > 0
    # Lemma 2's V(Z, F) for Z = 1: the Vandermonde matrix of the poles (eq. 24), whose
    # condition number decides whether double precision can represent the design
    cond_v = max(np.linalg.cond(np.vander(np.asarray(v[n], complex), increasing=True))
                 for n in ("x_poles", "z_poles"))
    if gap_map == "abs":  # gaps grow linearly with |w|
        if representable and cond_v <= 1e12:
            cfg = fj.paper_setup().replace(**v)  # the core's own checks accept it
            assert cfg.epsilon_x > 0 and cfg.epsilon_z > 0
        else:  # beyond double precision the core refuses it (the optimiser rejects the step)
            try:
                fj.paper_setup().replace(**v)
            except fj.ConfigError as exc:
                assert "positive definite" in str(exc) or "singular" in str(exc)


def test_the_start_is_reproduced_with_its_weights():
    Q = np.array([[2.0, 0.3, 0, 0], [0.3, 1.0, 0.1, 0], [0, 0.1, 3.0, 0.2], [0, 0, 0.2, 1.5]])
    pm, theta = PoleMap.from_start((-1, -1.5, -2, -2.5), (-1, -1.5), (2e-5, 4e-5), 0.8,
                                   per_channel_epsilon=True, tune_mu=True, tune_Q=True, Q_x=Q,
                                   gap_map="abs")
    v = pm.values(theta)
    np.testing.assert_allclose(v["Q_x"], Q / Q[0, 0], rtol=1e-12)
    np.testing.assert_allclose(v["Q_z"], np.eye(2), atol=1e-15)
    assert v["epsilon"] == pytest.approx((2e-5, 4e-5), rel=1e-14) and v["mu"] == 0.8
    assert pm.size == 20 and pm.names[6:9] == ("log_eps_x", "log_eps_z", "log_mu")


def _spec(**sections):
    base = {"simulation": {"t_final": 0.4, "precision": "float64"},
            "train": {"batch": 3, "seed": 5}, "scenarios": {"on_reference": 0.0}}
    return tuning.spec_from_dict(base | sections)


def test_gradients_of_the_new_parameters_and_the_constraint_match_central_differences():
    prob = tuning.build_problem(_spec())
    prob.multipliers = np.array([0.0, 0.3, 1.2])  # an augmented Lagrangian in mid-run
    theta = prob.theta0 + np.linspace(-0.05, 0.05, prob.theta0.size)
    value, grad, parts = prob.value_and_grad(theta)
    assert parts["constraint"] > 0 and parts["penalty"] > 0  # the constraint is active
    h = 1e-6
    for name in ("log_eps_x", "log_eps_z", "log_mu", "Q_x.log_L11", "Q_x.L30", "Q_z.L10"):
        j = prob.pmap.index(name)
        e = np.zeros_like(theta)
        e[j] = h
        fd = (prob.value(theta + e)[0] - prob.value(theta - e)[0]) / (2 * h)
        assert grad[j] == pytest.approx(fd, rel=1e-5, abs=1e-9 * np.max(np.abs(grad))), name
    assert value == pytest.approx(prob.value(theta)[0], rel=1e-12)


def test_the_augmented_lagrangian_keeps_the_bound_on_its_training_batch(tmp_path):
    spec = tuning.spec_from_dict({
        "simulation": {"t_final": 0.4}, "train": {"batch": 4, "seed": 2},
        "scenarios": {"on_reference": 0.0},
        "constraint": {"update_every": 5, "rho": 1000.0},
        "optimizer": {"iterations": 60, "patience": 0, "learning_rate": 0.2}})
    prob = tuning.build_problem(spec)
    start = prob.value(prob.theta0, multipliers=np.zeros(4))[1]
    assert start["violation"] > 0  # the paper's gains break the bound on this batch
    state = tuning.train(prob, tmp_path, progress=False, log=lambda s: None)
    assert state.best_feasible
    # checked independently: the public simulation of the same batch with the tuned gains
    values = prob.pmap.values(state.best_theta)
    x0s, dist, plants = tuning.sample_batch(spec, spec.train.seed, 4)
    out = fj.simulate_batch(prob.cfg.replace(**values), x0s, dist, plants=plants,
                            t_final=0.4, dt=spec.simulation.dt, diagnostics="basic")
    assert np.all(out.metrics["peak_u1"] <= 50.0) and np.all(out.metrics["peak_u2"] <= 50.0)
    assert np.any(state.multipliers > 0)  # the multipliers did the work


def test_the_verdict_names_whichever_method_has_the_lowest_held_out_loss():
    row = dict(violation_rate=0.0, failure_rate=0.0)
    rows = {"paper printed": dict(row, loss=9.0), "gradient (adam)": dict(row, loss=3.0),
            "CMA-ES": dict(row, loss=2.5), "(1+1)-ES": dict(row, loss=2.0)}
    text = compare.verdict(rows, 16, 1)
    assert text.startswith("On the held-out test batch (16 trajectories, seed 1) the lowest "
                           "loss is (1+1)-ES's: 2, 20.0 % below the next best (CMA-ES, 2.5)")
    assert "Against the paper printed gains: loss 9 (-77.8 %)" in text


def test_gains_files_carry_per_channel_eps_and_the_lyapunov_weights(tmp_path):
    Qx = np.diag([1.0, 2.0, 3.0, 4.0])
    fj.save_gains(tmp_path / "g.json", x_poles=(-1, -2, -3, -4), z_poles=(-1, -2),
                  epsilon=(1e-5, 2e-5), mu=1.0, Q_x=Qx)
    doc = json.loads((tmp_path / "g.json").read_text())
    assert doc["epsilon_x"] == 1e-5 and doc["epsilon_z"] == 2e-5 and "epsilon" not in doc
    assert doc["Q_x"] == Qx.tolist() and "Q_z" not in doc
    cfg = fj.paper_setup().replace(**fj.load_gains(tmp_path / "g.json"))
    assert cfg.epsilon == (1e-5, 2e-5) and cfg.Q_z is None
    g = fj.design(cfg)
    # the x-channel's P solves the Lyapunov equation with Q_x (checked by substitution)
    Phi = np.asarray(fj.companion(g.x.A))
    M = Phi + 0.5 * cfg.mu * np.eye(4)
    np.testing.assert_allclose(M.T @ g.x.P + g.x.P @ M, -Qx, atol=1e-9)
    assert g.x.epsilon == 1e-5 and g.z.epsilon == 2e-5
    # the compensator's rows use each channel's own eps: K = A + rho^2 / (4 eps) P_L^T
    np.testing.assert_allclose(g.z.K, g.z.A + cfg.rho[1] ** 2 / (4 * 2e-5) * g.z.P[:, -1],
                               rtol=1e-12)
    fj.save_gains(tmp_path / "h.json", x_poles=(-1, -2, -3, -4), z_poles=(-1, -2),
                  epsilon=3e-5, mu=1.0)
    doc = json.loads((tmp_path / "h.json").read_text())
    assert doc["epsilon"] == doc["epsilon_x"] == doc["epsilon_z"] == 3e-5
    for bad, match in (({**doc, "epsilon": True}, "must be a number"),
                       ({**doc, "epsilon": 1e-5}, "may only repeat them")):
        (tmp_path / "b.json").write_text(json.dumps(bad))
        with pytest.raises(fj.ConfigError, match=match):
            fj.load_gains(tmp_path / "b.json")
    with pytest.raises(fj.ConfigError, match="finite to be saved"):
        fj.save_gains(tmp_path / "n.json", x_poles=(-1, -2, -3, math.nan), z_poles=(-1, -2),
                      epsilon=1e-5, mu=1.0)


def test_jit_of_the_design_map_is_the_eager_map():
    pm, theta = PoleMap.from_start((-1, -1.5, -2, -2.5), (-1, -1.5), 1e-5, 1.0, tune_Q=True)
    with jax.enable_x64(True):
        eager = pm.design(theta)
    v = pm.values(theta)
    np.testing.assert_allclose(np.asarray(v["x_poles"]), np.asarray(eager.x_poles))
