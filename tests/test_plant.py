"""Equations (1) and (2) and the thrust conversions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fasjax as fj

finite = st.floats(-20, 20)


@settings(max_examples=30, deadline=None)
@given(u1=finite, u2=finite, m=st.floats(0.1, 5), J=st.floats(1e-3, 1))
def test_thrust_conversion_round_trip(u1, u2, m, J):
    f1, f2 = fj.thrusts_from_inputs(np.array([u1, u2]), m, J)
    # hand-derived: f1 + f2 = m u1, f2 - f1 = J u2
    assert float(f1 + f2) == pytest.approx(m * u1, abs=1e-9)
    assert float(f2 - f1) == pytest.approx(J * u2, abs=1e-9)
    np.testing.assert_allclose(fj.inputs_from_thrusts(f1, f2, m, J), [u1, u2], atol=1e-9)


def test_eq1_with_nominal_thrusts_equals_eq2():
    s = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    u = np.array([9.0, -2.0])
    d = np.array([0.01, -0.02, 0.03])
    p = fj.PlantParams(mass=1.3, inertia=0.02, gravity=9.81)
    f1, f2 = fj.thrusts_from_inputs(u, 1.3, 0.02)
    np.testing.assert_allclose(fj.plant_rhs_thrusts(s, f1, f2, d, p),
                               fj.plant_rhs(s, u, d, 9.81), rtol=1e-12)
    # a hand-computed value of eq. (2)
    expected = [0.4, -0.5, 0.6, 9 * np.sin(0.3) + 0.01, 9 * np.cos(0.3) - 9.81 - 0.02, -2 + 0.03]
    np.testing.assert_allclose(fj.plant_rhs(s, u, d, 9.81), expected, rtol=1e-12)


def test_model_mismatch_scales_the_realised_acceleration():
    s = np.zeros(6)
    f1, f2 = fj.thrusts_from_inputs(np.array([10.0, 1.0]), 1.0, 0.01)  # nominal model
    true = fj.PlantParams(mass=1.25, inertia=0.02, gravity=9.8)
    sd = np.asarray(fj.plant_rhs_thrusts(s, f1, f2, np.zeros(3), true))
    assert sd[4] == pytest.approx(10.0 / 1.25 - 9.8)
    assert sd[5] == pytest.approx(0.01 / 0.02)


def test_collective_thrust_form_under_model_mismatch():
    # eq. (1) driven by the nominal model's allocation f1 + f2 = m_n u1, f2 - f1 = J_n u2,
    # against the hand-written eq. (1) with the true m, J (what the closed loop integrates)
    from fasjax._plant import plant_rows_collective
    s = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    u1, u2, d = 9.0, -2.0, np.array([0.01, -0.02, 0.03])
    m_n, J_n = 1.0, 0.01
    true = fj.PlantParams(mass=1.3, inertia=0.025, gravity=9.81)
    rows = np.array([np.asarray(r) for r in
                     plant_rows_collective(s, m_n * u1, J_n * u2, d, true)])
    a = m_n * u1 / 1.3
    expected = [0.4, -0.5, 0.6, a * np.sin(0.3) + 0.01, a * np.cos(0.3) - 9.81 - 0.02,
                J_n * u2 / 0.025 + 0.03]
    np.testing.assert_allclose(rows, expected, rtol=1e-12)
    f1, f2 = fj.thrusts_from_inputs(np.array([u1, u2]), m_n, J_n)
    np.testing.assert_allclose(fj.plant_rhs_thrusts(s, f1, f2, d, true), expected, rtol=1e-12)
