"""simulate_batch's default diagnostics (the x-channel ones on a 10-step grid) against the
same rollouts diagnosed at every step, on the paper's Section 5 scenario: the same Theorem 1
verdicts, grid maxima that are maxima over a subset of the instants, and the same
every-step metrics."""

import numpy as np
import pytest

import fasjax as fj
from fasjax._simulate import DEFAULT_DIAGNOSTICS_EVERY
from fasjax.reproduce._settings import INITIAL_STATES, initial_state

TOL = 1e-3  # a sweep's default theorem1_tol: V / envelope <= 1 + tol counts as inside


@pytest.fixture(scope="module")
def runs():
    cfg = fj.paper_setup()
    rng = np.random.default_rng(11)
    named = [initial_state(name, cfg) for name in INITIAL_STATES]
    on_ref = initial_state("on_reference", cfg)
    near = on_ref + rng.normal(0.0, 1.0, (4, 6)) * [0.05, 0.05, 0.02, 0.05, 0.05, 0.0]
    x0s = np.concatenate([named, near])
    kw = dict(t_final=10.0, dt=1e-3)
    default = fj.simulate_batch(cfg, x0s, **kw)
    every = fj.simulate_batch(cfg, x0s, **kw, diagnostics_every=1)
    return cfg, default, every


def _verdicts(cfg, m):
    bound = float(fj.design(cfg).bound)
    # the paper's |d2| reaches rho2 exactly: Assumption 2 compared up to rounding
    return {"theorem1_x": m["theorem1_ratio_x"] <= 1 + TOL,
            "theorem1_z": m["theorem1_ratio_z"] <= 1 + TOL,
            "assumption2_x": m["psi_x_max"] <= cfg.rho[0] * (1 + 1e-12),
            "assumption2_z": m["psi_z_max"] <= cfg.rho[1] * (1 + 1e-12),
            "ultimate_x": m["V_x_tail_max"] <= bound,
            "ultimate_z": m["V_z_tail_max"] <= bound,
            "failed": m["failed"]}


def test_the_default_grid_is_coarse_and_gives_the_same_theorem1_verdicts(runs):
    cfg, default, every = runs
    assert DEFAULT_DIAGNOSTICS_EVERY == 10
    a, b = _verdicts(cfg, default.metrics), _verdicts(cfg, every.metrics)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    # both outcomes occur (docs/paper-notes.md items 5 and 6): the z channel inside its envelope,
    # the x channel, whose hypothesis fails, outside
    assert np.all(b["theorem1_z"]) and not np.any(b["theorem1_x"])


def test_grid_maxima_are_maxima_over_a_subset_and_other_metrics_are_unchanged(runs):
    _, default, every = runs
    for name in ("V_x_max", "V_x_tail_max", "theorem1_ratio_x", "psi_x_max"):
        d, e = default.metrics[name], every.metrics[name]
        assert np.all(d <= e * (1 + 1e-9) + 1e-300), name
        # a 10 ms grid misses little of these slowly varying signals
        np.testing.assert_allclose(d, e, rtol=2e-3, err_msg=name)
    np.testing.assert_allclose(default.metrics["V_x_final"], every.metrics["V_x_final"],
                               rtol=1e-9)
    for name in ("max_abs_ex", "rms_ez", "peak_u2", "theorem1_ratio_z", "V_z_max"):
        np.testing.assert_allclose(default.metrics[name], every.metrics[name], rtol=1e-9,
                                   err_msg=name)


def test_kept_trajectories_carry_their_diagnostics_at_every_saved_sample():
    cfg = fj.paper_setup()
    x0 = initial_state("perturbed", cfg)[None]
    kept = fj.simulate_batch(cfg, x0, t_final=1.0, dt=1e-3, metrics_only=False,
                             save_every=5)  # the default grid becomes gcd(10, 5) = 5
    one = fj.simulate(cfg, x0[0], t_final=1.0, dt=1e-3, save_every=5, diagnostics="lyapunov")
    np.testing.assert_allclose(kept.trajectories["V_x"][0], one["V_x"], rtol=1e-9)
    np.testing.assert_allclose(kept.trajectories["psi_x"][0], one["psi_x"], rtol=1e-9,
                               atol=1e-15)


def test_full_diagnostics_on_a_grid_and_in_a_saved_trajectory_match_every_step():
    """The "full" level three ways: on simulate_batch's default grid (the maxima over a
    subset, the final values equal), and simulate's, whose x-channel diagnostics of a
    trajectory saved at every step are computed chunk by chunk after the steps: the same
    metrics and signals as computed in each step (simulate_batch at every step, simulate
    saving every second step)."""
    cfg = fj.paper_setup()
    x0s = initial_state("perturbed", cfg) + np.array([[0.0] * 6, [0.02, -0.03, 0.01, 0, 0, 0],
                                                       [-0.05, 0.04, 0.0, 0.1, 0, 0]])
    kw = dict(t_final=0.5, dt=1e-3, diagnostics="full")
    grid = fj.simulate_batch(cfg, x0s, **kw).metrics
    every = fj.simulate_batch(cfg, x0s, **kw, diagnostics_every=1).metrics
    for name in ("V_x_max", "theorem1_ratio_x", "psi_x_max", "phi_x_max"):
        assert np.all(grid[name] <= every[name] * (1 + 1e-9)), name
    np.testing.assert_allclose(grid["V_x_final"], every["V_x_final"], rtol=1e-9)
    one = fj.simulate(cfg, x0s[2], **kw)
    for name, value in one.metrics.items():
        np.testing.assert_allclose(value, every[name][2], rtol=1e-9, atol=1e-15, err_msg=name)
    half = fj.simulate(cfg, x0s[2], **kw, save_every=2)
    for sig in ("V_x", "psi_x", "phi_x"):
        np.testing.assert_allclose(one[sig][::2], half[sig], rtol=1e-9, atol=1e-12,
                                   err_msg=sig)
