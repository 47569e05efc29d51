"""The parametrisation: Condition 1 and distinct eigenvalues by construction, exact start."""

import math

import numpy as np
import pytest

import fasjax as fj
from tuning.params import PoleMap
from tuning.spec import Params


@pytest.mark.parametrize("gap_map", ["softplus", "log"])
@pytest.mark.parametrize("forms,x,z", [
    (("real", "real"), (-2.5, -1.0, -2.0, -1.5), (-1.5, -1.0)),
    (("complex", "complex"), (-2 + 1j, -2 - 1j, -4 + 3j, -4 - 3j), (-1 + 0.5j, -1 - 0.5j)),
    (("complex", "real"), (-3 - 2j, -1 + 1j, -1 - 1j, -3 + 2j), (-7.0, -2.0)),
])
def test_start_is_reproduced_exactly(gap_map, forms, x, z):
    pm, theta = PoleMap.from_start(x, z, 3e-4, 1.0, x_form=forms[0], z_form=forms[1],
                                   gap_map=gap_map, per_channel_epsilon=False, tune_mu=False,
                                   tune_Q=False)
    v = pm.values(theta)
    assert sorted(v["x_poles"], key=lambda p: (complex(p).real, complex(p).imag)) == \
        pytest.approx(sorted(x, key=lambda p: (p.real, p.imag)), abs=1e-12)
    assert sorted(v["z_poles"], key=lambda p: (complex(p).real, complex(p).imag)) == \
        pytest.approx(sorted(z, key=lambda p: (p.real, p.imag)), abs=1e-12)
    assert v["epsilon"] == pytest.approx(3e-4, rel=1e-14) and v["mu"] == 1.0
    assert len(theta) == pm.size == 7


@pytest.mark.parametrize("gap_map", ["softplus", "log"])
@pytest.mark.parametrize("forms", [("real", "real"), ("complex", "complex")])
def test_every_theta_satisfies_condition1_and_the_core_accepts_it(gap_map, forms):
    x = (-1, -1.5, -2, -2.5) if forms[0] == "real" else (-1 + 1j, -1 - 1j, -2 + 1j, -2 - 1j)
    z = (-1, -1.5) if forms[1] == "real" else (-1 + 1j, -1 - 1j)
    pm, theta0 = PoleMap.from_start(x, z, 1e-5, 0.8, x_form=forms[0], z_form=forms[1],
                                    gap_map=gap_map, tune_mu=True, margin=0.1, min_gap=0.2,
                                    per_channel_epsilon=False, tune_Q=False)
    rng = np.random.default_rng(0)
    for _ in range(40):
        theta = theta0 + rng.normal(0.0, 2.0, theta0.shape)
        v = pm.values(theta)
        mu = v["mu"]
        for name in ("x_poles", "z_poles"):
            p = np.asarray(v[name], complex)
            assert np.all(p.real < -mu / 2 - 0.1 + 1e-12)
            d = np.abs(p[:, None] - p[None, :]) + np.eye(len(p)) * 1e9
            assert d.min() >= 0.2 - 1e-9  # distinct: V of eq. (24) invertible
        assert v["epsilon"] > 0 and mu > 0
        assert math.isclose(v["epsilon"], math.exp(theta[6]), rel_tol=1e-14)
        cfg = fj.paper_setup().replace(**v)  # the core's Condition 1 / det V checks
        assert float(fj.condition1_margin(np.asarray(cfg.x_poles), cfg.mu)) < 0


@pytest.mark.parametrize("x,msg", [
    ((-0.4, -1.5, -2.0, -2.5), "Condition 1"),
    ((-1.0, -1.01, -2.0, -2.5), "min_gap"),
    ((-1 + 1j, -1 - 1j, -2.0, -2.5), "x_form = 'real' needs real"),
])
def test_bad_starts_are_refused(x, msg):
    with pytest.raises(ValueError, match=msg):
        PoleMap.from_start(x, (-1.0, -1.5), 1e-5, 1.0)


def test_bad_start_values():
    with pytest.raises(ValueError, match="epsilon must be finite and > 0"):
        PoleMap.from_start((-1, -2, -3, -4), (-1, -2), 0.0, 1.0)
    with pytest.raises(ValueError, match="mu must be finite and > 0"):
        PoleMap.from_start((-1, -2, -3, -4), (-1, -2), 1e-5, -1.0)
    with pytest.raises(ValueError, match="conjugate pair"):
        PoleMap.from_start((-1, -2, -3, -4), (-1 + 1j, -2), 1e-5, 1.0, z_form="complex")
    with pytest.raises(ValueError, match="x_form must be one of"):
        PoleMap(Params(x_form="mixed"), 1.0)
