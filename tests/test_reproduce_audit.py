"""The paper audit: docs/paper_audit.md is generated from the command's JSON, its numbers
agree with independent computations, and the audit's measurements run."""

import copy
import json
import math
import pathlib

import numpy as np
import pytest
import scipy.linalg

import fasjax as fj
from fasjax.cli import main
from fasjax.reproduce import _audit
from fasjax.reproduce._audit_report import render_audit

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"
AUDIT = json.loads((DOCS / "paper_audit.json").read_text())
ITEMS = AUDIT["items"]


def test_paper_audit_md_is_the_rendering_of_the_commands_json():
    assert AUDIT["command"].startswith("fasjax reproduce --audit")
    assert (DOCS / "paper_audit.md").read_text() == render_audit(AUDIT, AUDIT["command"])


def test_item1_gains_against_the_characteristic_polynomial():
    it = ITEMS["1_gains"]
    # prod (s - p) for p in {-10,-15,-20,-25}: s^4 + 70 s^3 + 1775 s^2 + 19250 s + 75000
    np.testing.assert_allclose(it["stated_F"]["A_x"], [75000, 19250, 1775, 70], rtol=1e-12)
    np.testing.assert_allclose(it["stated_F"]["A_z"], [150, 25], rtol=1e-12)
    np.testing.assert_allclose(it["eigenvalues_of_printed"]["x"], [-2.5, -2, -1.5, -1],
                               atol=1e-9)
    np.testing.assert_allclose(it["ratio_stated_over_printed"]["A_x"], [1e4, 1e3, 1e2, 10])
    assert it["max_abs_diff_printed"] < 1e-10 and it["Z_relative_spread"] < 1e-10


def test_item2_corrected_law_is_exact_and_printed_is_not():
    runs = ITEMS["2_eq19"]["runs"]
    dt = ITEMS["2_eq19"]["dt"]
    for key, r in runs.items():
        assert r["max_dev_z"] < 1e-9, key
        if r["eq19"] == "corrected":
            assert r["max_dev_x"] < 1e-8, key
        else:
            assert r["max_dev_x"] > 1e-5, key
    c = runs[f"corrected/robust/dt={dt:g}"]["max_dev_x"] / runs[
        f"corrected/robust/dt={dt / 2:g}"]["max_dev_x"]
    p = runs[f"printed/robust/dt={dt:g}"]["max_dev_x"] / runs[
        f"printed/robust/dt={dt / 2:g}"]["max_dev_x"]
    assert 10 < c < 25  # RK4: 2^4
    assert abs(p - 1) < 0.05


def test_items3_4_identities():
    it = ITEMS["3_4_denominators"]
    assert it["denominator_rel_diff"] < 1e-12
    # (R1 (1 - tan^2) - R1 / cos^2) / (R1 / cos^2) = -2 sin^2(theta), largest at max |theta|
    assert it["coef_rel_diff_max"] == pytest.approx(2 * math.sin(it["max_abs_theta"]) ** 2,
                                                    rel=1e-9)
    assert it["psi_x_peak_correct"] == pytest.approx(it["psi_x_peak_rollout"], rel=1e-9)


def test_item5_bounds_and_item7_gains_against_scipy():
    th = ITEMS["5_theorem1"]
    assert th["bound_V_corrected"] == pytest.approx(1e-5) and th["bound_V_printed"] == 5e-6
    assert th["hypothesis_max_ratio"]["V_z"] <= 1.0
    for row in ITEMS["7_p_mu"]["rows"]:
        for K in (row["K_x"], row["K_z"]):
            n = len(K)
            Phi = np.eye(n, k=1)
            Phi[-1] = -np.asarray(K)
            assert np.max(np.abs(np.linalg.eigvals(Phi))) <= row["fastest_abs_eig"] * (1 + 1e-9)
        assert row["lambda_dt"] == pytest.approx(row["fastest_abs_eig"] * AUDIT["settings"]["dt"])
        if row["p_method"] == "lyapunov" and row["gains"] == "printed":
            A = np.array([7.5, 19.25, 17.75, 7.0])
            Phi = np.eye(4, k=1)
            Phi[-1] = -A
            M = Phi + 0.5 * row["mu"] * np.eye(4)
            P = scipy.linalg.solve_continuous_lyapunov(M.T, -np.eye(4))
            np.testing.assert_allclose(row["K_x"], A + 0.2**2 / (4 * 1e-5) * P[:, 3], rtol=1e-8)


def test_item8_excess_is_peak_minus_bound():
    for case in ITEMS["8_input_bounds"]["cases"].values():
        for u2, ex in zip(case["peak_u2"], case["max_bound_excess"], strict=True):
            assert ex == pytest.approx(max(u2 - 50.0, 0.0), abs=1e-9) or u2 < 50


def test_audit_eq19_measures_afresh():
    s = _audit.AuditSettings(t_final=0.5)
    out = _audit.audit_eq19(s, [("corrected", True, 1e-3), ("printed", True, 1e-3)])
    c, p = out["runs"]["corrected/robust/dt=0.001"], out["runs"]["printed/robust/dt=0.001"]
    assert c["max_dev_x"] < 1e-8 and p["max_dev_x"] > 1e-6
    assert c["max_dev_z"] < 1e-9 and p["max_dev_z"] < 1e-9
    cfg = fj.paper_setup()
    res = fj.simulate(cfg, fj.reproduce.initial_state("perturbed", cfg), t_final=0.5,
                      dt=1e-3, diagnostics="basic", dtype=np.float64)
    den = _audit.audit_denominators(cfg, res)
    assert den["denominator_rel_diff"] < 1e-12
    assert den["coef_rel_diff_max"] == pytest.approx(2 * math.sin(0.2) ** 2, rel=1e-9)


def test_audit_command_writes_the_rendered_files(tmp_path, monkeypatch):
    record = copy.deepcopy(AUDIT)
    for key in ("command", "timing_s"):
        record.pop(key)
    monkeypatch.setattr(_audit, "run_audit", lambda s, say: copy.deepcopy(record))
    assert main(["reproduce", "--audit", "--out", str(tmp_path), "--quiet"]) == 0
    written = json.loads((tmp_path / "paper_audit.json").read_text())
    assert written["items"] == json.loads(json.dumps(record["items"]))
    assert written["command"] == f"fasjax reproduce --audit --out {tmp_path}"
    assert (tmp_path / "paper_audit.md").read_text() == render_audit(written,
                                                                     written["command"])
