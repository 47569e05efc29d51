"""Min-max robust tuning: the worst cases it keeps are valid scenarios of its declared space
whose losses it reports truly, its gain steps lower the loss on them, and a run into the same
folder replays to the same robust gains."""

import sys

import jax
import jax.numpy as jnp
import numpy as np

import fasjax as fj
import tuning
from tuning import robust
from tuning.problem import build_problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TINY = """
[params]
per_channel_epsilon = false
[simulation]
t_final = 0.2
[train]
batch = 2
[test]
batch = 2
section5 = false
[optimizer]
iterations = 4
patience = 0
[robust]
enabled = true
rounds = 1
steps = 4
starts = 2
search_steps = 3
keep = 2
frequencies = 2
amplitude = [0.4, 0.4, 0.4]
"""


def _problem():
    return build_problem(tuning.spec_from_dict(tomllib.loads(TINY)))


def _loss_on_reference(problem, values, points):
    """The per-trajectory tuning loss of the scenarios ``points``, simulated afresh by
    ``fj.simulate_batch`` in float64 (not through the search's objective)."""
    space = robust.robust_space(problem.spec, problem.cfg)
    s = problem.spec.simulation
    with jax.enable_x64(True):
        x0s, dist, plants = space.scenarios(jnp.asarray(points, jnp.float64))
        out = fj.simulate_batch(problem.cfg.replace(**values), np.asarray(x0s), dist,
                                plants=plants, t_final=s.t_final, dt=s.dt,
                                diagnostics="basic", block=s.block, dtype=np.float64,
                                t_settle=s.t_settle)
        ctx = problem.context(e0=0.0)
        metrics = {k: jnp.asarray(v) for k, v in out.metrics.items()}
        return np.asarray(problem.loss.per_trajectory(metrics, ctx))


def test_the_worst_cases_lie_in_the_space_and_their_losses_are_true(tmp_path):
    problem = _problem()
    spec = problem.spec
    values = problem.pmap.values(problem.theta0)
    value, z = robust.worst_case(problem, values, seed=3)
    space = robust.robust_space(spec, problem.cfg)
    # the disturbance's peak (bias included) on a fine grid of the slowest period
    bias, sin, cos = (np.asarray(a)[0] for a in space.coefficients(z[None]))
    freqs = np.asarray(space.frequencies)
    t = np.linspace(0.0, 2 * np.pi / freqs.min(), 20001)
    d = bias[:, None] + sin @ np.sin(np.outer(freqs, t)) + cos @ np.cos(np.outer(freqs, t))
    assert np.all(np.max(np.abs(d), axis=1) <= np.asarray(spec.robust.amplitude) * (1 + 1e-9))
    mass, inertia = (float(np.ravel(v)[0]) for v in space.plant_values(z[None]))
    assert spec.robust.mass[0] - 1e-12 <= mass <= spec.robust.mass[1] + 1e-12
    assert spec.robust.inertia[0] - 1e-12 <= inertia <= spec.robust.inertia[1] + 1e-12
    # the value the search reports is the loss of that scenario, simulated afresh
    np.testing.assert_allclose(value, _loss_on_reference(problem, values, z[None])[0],
                               rtol=1e-3)
    # and the ascent climbed: at least the best of as many random points of the space
    rng = np.random.default_rng(3)
    random = _loss_on_reference(problem, values, space.sample(rng, spec.robust.starts))
    assert value >= random.max() * (1 - 1e-6)


def test_a_robust_round_lowers_the_loss_on_its_worst_cases_and_replays(tmp_path):
    problem = _problem()
    theta0 = np.asarray(problem.theta0, np.float64)
    theta, kept = robust.robust_tune(problem, theta0, tmp_path / "a", log=lambda s: None)
    assert len(kept) == 1 and kept[0].shape[0] == problem.spec.robust.keep
    before = _loss_on_reference(problem, problem.pmap.values(theta0), kept[0]).mean()
    after = _loss_on_reference(problem, problem.pmap.values(theta), kept[0]).mean()
    assert after < before
    problem.check(theta)  # the design map keeps Condition 1 (a ConfigError otherwise)
    # the same call into the same folder replays its search and checkpoint: the same gains
    again, kept_again = robust.robust_tune(_problem(), theta0, tmp_path / "a",
                                           log=lambda s: None)
    np.testing.assert_array_equal(again, theta)
    np.testing.assert_array_equal(kept_again[0], kept[0])
