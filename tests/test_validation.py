"""Bad input fails before anything is compiled, with a message naming the parameter."""

import math

import numpy as np
import pytest

import fasjax as fj

X0 = np.zeros(6)


@pytest.mark.parametrize("changes,match", [
    ({"x_poles": (-1, -1.5, -2, 0.1)}, r"x_poles .* violates Condition 1"),
    ({"z_poles": (-0.4, -1.5), "mu": 1.0}, r"z_poles .* Condition 1 .* -mu/2 = -0.5"),
    ({"mu": 2.5}, r"Condition 1 for mu = 2.5"),
    ({"x_poles": (-1, -1, -2, -3)}, r"x_poles .* repeats the pole"),
    ({"z_poles": (-2, -2), "p_method": "eigvec", "gain_method": "polynomial"}, r"repeats"),
    ({"x_poles": (-1, -2, -3)}, r"x_poles must hold exactly 4"),
    ({"x_poles": (-1 + 1j, -2, -3, -4)}, r"needs its conjugate"),
    ({"epsilon": 0.0}, r"epsilon must be finite and > 0"),
    ({"epsilon": -1e-5}, r"epsilon must be finite and > 0"),
    ({"rho": (-0.1, 0.02)}, r"rho\[0\] must be finite and >= 0"),
    ({"rho": (0.1,)}, r"rho must be a pair"),
    ({"mu": 0.0}, r"mu must be finite and > 0"),
    ({"mu": -1.0}, r"mu must be finite and > 0"),
    ({"mass": 0.0}, r"mass must be finite and > 0"),
    ({"inertia": -0.01}, r"inertia must be finite and > 0"),
    ({"gravity": float("nan")}, r"gravity must be finite"),
    ({"plant": "heavy"}, r"plant must be a fasjax.PlantParams"),
    ({"eq19": "typo"}, r"eq19 must be one of"),
    ({"p_method": "cholesky"}, r"p_method must be one of"),
    ({"control_period": -0.01}, r"control_period must be finite and > 0"),
    ({"theta_limit": 1.6}, r"theta_limit must lie in \(0, pi/2\)"),
    ({"u_max": (50.0, 0.0)}, r"u_max\[1\] must be finite and > 0"),
    ({"robust": "yes"}, r"robust must be True or False"),
    ({"reference": 3.0}, r"reference must be callable"),
])
def test_config_rejects(changes, match):
    with pytest.raises((ValueError, TypeError), match=match):
        fj.paper_setup(**changes)


def test_repeated_poles_are_fine_when_no_V_is_inverted():
    cfg = fj.paper_setup(x_poles=(-2, -2, -2, -2), gain_method="polynomial")
    np.testing.assert_allclose(fj.design(cfg).x.A, [16, 32, 24, 8])


def test_unknown_setting_names_the_nearest_valid_one():
    with pytest.raises(TypeError, match="did you mean 'epsilon'"):
        fj.paper_setup().replace(epsilon_=1.0)


def test_unknown_preset():
    with pytest.raises(ValueError, match=r"gains must be one of \('printed', 'stated'\)"):
        fj.paper_setup(gains="tuned")


@pytest.mark.parametrize("kwargs,match", [
    ({"dt": 0.0}, r"dt must be finite and > 0"),
    ({"dt": -1e-3}, r"dt must be finite and > 0"),
    ({"t_final": 0.0}, r"t_final must be finite and > 0"),
    ({"t_final": 1.0005, "dt": 1e-3}, r"t_final = 1.0005 must be a positive integer multiple"),
    ({"save_every": 0}, r"save_every must be a positive integer"),
    ({"save_every": 3, "t_final": 1.0}, r"save_every = 3 must divide"),
    ({"diagnostics": "everything"}, r"diagnostics must be one of"),
])
def test_simulate_rejects(kwargs, match):
    args = {"t_final": 1.0, "dt": 1e-3} | kwargs
    with pytest.raises((ValueError, TypeError), match=match):
        fj.simulate(fj.paper_setup(), X0, **args)


def test_control_period_must_be_a_multiple_of_dt():
    with pytest.raises(ValueError, match=r"control_period = 0.0025 must be a positive integer"):
        fj.simulate(fj.paper_setup(control_period=0.0025), X0, t_final=1.0, dt=1e-3)


@pytest.mark.parametrize("x0,match", [
    (np.array([0, 0, math.pi / 2, 0, 0, 0]), r"\|theta0\| = 1.5708 rad must be < theta_limit"),
    (np.array([0, 0, -2.0, 0, 0, 0]), r"\|theta0\|"),
    (np.array([0, np.nan, 0, 0, 0, 0]), r"x0 must be finite"),
    (np.array([0, np.inf, 0, 0, 0, 0]), r"x0 must be finite"),
    (np.zeros(5), r"x0 must have shape \(6,\)"),
])
def test_initial_state_rejected(x0, match):
    with pytest.raises(ValueError, match=match):
        fj.simulate(fj.paper_setup(), x0, t_final=1.0, dt=1e-3)


def test_batch_shapes_must_match():
    x0s = np.zeros((4, 6))
    bad = fj.Sinusoid(amplitude=np.zeros((3, 3)), frequency=np.ones((3, 3)),
                      phase=np.zeros((3, 3)), bias=np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"disturbances: .* leading batch axis of length 4"):
        fj.simulate_batch(fj.paper_setup(), x0s, bad, t_final=1.0, dt=1e-3)
    with pytest.raises(ValueError, match=r"plants: .* length 4"):
        fj.simulate_batch(fj.paper_setup(), x0s, plants=fj.PlantParams(mass=np.ones(3)),
                          t_final=1.0, dt=1e-3)
    with pytest.raises(ValueError, match=r"x0s must have shape \(B, 6\)"):
        fj.simulate_batch(fj.paper_setup(), np.zeros((4, 5)), t_final=1.0, dt=1e-3)
    with pytest.raises(ValueError, match=r"x0s: \|theta0\|"):
        fj.simulate_batch(fj.paper_setup(), np.array([[0, 0, 1.6, 0, 0, 0.0]]), t_final=1.0,
                          dt=1e-3)


@pytest.mark.parametrize("call,match", [
    (lambda k: fj.families.sample_sinusoids(k, 0), r"n .* must be a positive integer"),
    (lambda k: fj.families.sample_sinusoids(k, 3, amplitude=(-1, 1)), r"amplitude must be >= 0"),
    (lambda k: fj.families.sample_sinusoids(k, 3, frequency=(0, 1)), r"frequency must be > 0"),
    (lambda k: fj.families.sample_gusts(k, 3, duration=(1, 0.5)), r"low <= high"),
    (lambda k: fj.families.sample_band_limited(k, 3, cutoff=0.0), r"cutoff must be"),
    (lambda k: fj.families.sample_sensor_noise(k, 3, [0.1] * 6, period=0.0), r"period"),
])
def test_family_samplers_reject(call, match):
    import jax

    with pytest.raises(ValueError, match=match):
        call(jax.random.PRNGKey(0))
