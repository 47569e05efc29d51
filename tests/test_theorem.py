"""Theorem 1 along trajectories (``docs/paper-notes.md`` items 5 and 6)."""

import numpy as np

import fasjax as fj


def test_z_channel_stays_inside_its_lyapunov_envelope_under_the_paper_disturbance():
    """|d2| <= rho2 holds (0.02 sin(pi t)), so V_z <= V_z(0) e^{-mu t} + (eps/mu)(1 - e^{-mu t})
    along the whole trajectory (eq. 34 via the comparison lemma), up to RK4 error."""
    cfg = fj.paper_setup()
    for x0 in (np.zeros(6), np.array([0.1, 1.3, 0.1, 1.0, -0.3, 0.0])):
        res = fj.simulate(cfg, x0, t_final=10.0, dt=1e-3, save_every=10)
        g = fj.design(cfg)
        V0 = res["V_z"][0]
        envelope = V0 * np.exp(-cfg.mu * res.time) + (g.bound) * (1 - np.exp(-cfg.mu * res.time))
        assert np.all(res["V_z"] <= envelope * (1 + 1e-6) + 1e-12)
        assert res.metrics["theorem1_ratio_z"] <= 1 + 1e-6
        assert res.metrics["psi_z_max"] <= cfg.rho[1] + 1e-12
        # ultimately inside eps/mu (the corrected ellipsoid e^T P e <= 2 eps/mu)
        assert res.metrics["V_z_tail_max"] <= float(g.bound)


def test_z_bound_is_violated_when_the_disturbance_exceeds_rho2():
    """The hypothesis matters: with |d2| = 5 rho2 the ultimate bound fails."""
    cfg = fj.paper_setup(disturbance=fj.Sinusoid(amplitude=np.array([0.0, 0.1, 0.0]),
                                                 frequency=np.full(3, np.pi)))
    res = fj.simulate(cfg, np.zeros(6), t_final=10.0, dt=1e-3, save_every=10)
    assert res.metrics["V_z_tail_max"] > float(fj.design(cfg).bound)


def test_x_channel_hypothesis_fails_in_the_paper_scenario():
    """docs/paper-notes.md item 6: the x closed loop sees phi_x far beyond rho1 (the
    controller uses the nominal x'', x''' without d1, d1'), while Assumption 2's own term
    stays near 0.02-0.05."""
    cfg = fj.paper_setup()
    res = fj.simulate(cfg, np.zeros(6), t_final=10.0, dt=1e-3, save_every=10)
    assert res.metrics["psi_x_max"] < cfg.rho[0]
    assert res.metrics["phi_x_max"] > 10 * cfg.rho[0]
    bound = float(fj.design(cfg).bound)
    assert res.metrics["V_x_tail_max"] > 100 * bound  # V_x stays far above eps/mu
