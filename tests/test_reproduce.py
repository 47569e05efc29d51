"""`fasjax reproduce` end to end on a short horizon: files, schema, figures against
fj.simulate, the metrics against the saved trajectories, tuned gains, baselines, bad input."""

import json
import math
import pathlib
import warnings

import jsonschema
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import matplotlib.image  # noqa: E402

import fasjax as fj  # noqa: E402
from fasjax import controllers  # noqa: E402
from fasjax._folder import write_json_cache  # noqa: E402
from fasjax.cli import main  # noqa: E402
from fasjax.reproduce import (  # noqa: E402
    FIGURES,
    ReproduceSettings,
    make_figures,
    reference_state,
    run_cases,
    schema_text,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "docs" / "reproduce_schema.json").read_text())
T, SENS_T, EVERY = 1.0, 0.5, 1
# on the reference at t = 0, by hand: x* = sin t, z* = cos t; theta = atan2(x*'', g + z*'')
# = 0, theta' = x*''' / (g + z*'') = -1 / (9.8 - 1)
ON_REF = np.array([0.0, 1.0, 0.0, 1.0, 0.0, -1.0 / 8.8])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """One short run of the command with a tuned-gains file and --compare (a test baseline
    that is the robust FAS law under another name)."""
    out = tmp_path_factory.mktemp("results")
    gains = out.parent / "tuned.json"
    fj.save_gains(gains, x_poles=(-2.0, -3.0, -4.0, -5.0), z_poles=(-2.0, -3.0), epsilon=1e-4,
                  mu=1.0, method="test")
    controllers._load_plugins()
    saved = dict(controllers._REGISTRY)
    controllers.register_controller("test_copy", controllers._REGISTRY["fas"][0], "robust FAS")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rc = main(["reproduce", "--out", str(out), "--t-final", str(T),
                       "--sensitivity-t-final", str(SENS_T), "--save-every", str(EVERY),
                       "--dpi", "150", "--quiet", "--gains", str(gains), "--compare"])
    finally:
        controllers._REGISTRY.clear()
        controllers._REGISTRY.update(saved)
    assert rc == 0
    # with --compare's many cases every figure must still be laid out (legends fit the axes)
    layout = [str(w.message) for w in caught if "layout not applied" in str(w.message)]
    assert not layout, layout
    return out


def test_writes_every_file_and_png_decodes_at_150_dpi(run_dir):
    from PIL import Image

    for name in FIGURES:
        img = matplotlib.image.imread(run_dir / f"{name}.png")
        assert img.ndim == 3 and img.shape[0] > 400 and img.shape[1] > 400
        assert np.ptp(img) > 0  # not blank
        with Image.open(run_dir / f"{name}.png") as im:
            assert min(im.info["dpi"]) >= 149.9
        assert (run_dir / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"
    report = (run_dir / "report.md").read_text()
    for name in FIGURES:
        assert f"]({name}.png)" in report
    assert "Does any combination reproduce the paper?" in report
    assert "initial state" in report and "on_reference" in report


def test_summary_validates_against_the_documented_schema(run_dir):
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    summary = json.loads((run_dir / "summary.json").read_text())
    jsonschema.validate(summary, SCHEMA)
    assert json.loads((run_dir / "summary.schema.json").read_text()) == SCHEMA
    assert (ROOT / "docs" / "reproduce_schema.json").read_text() == schema_text()
    s = summary["settings"]
    assert s["t_final"] == T and s["dt"] == 1e-3 and s["mu"] == 1.0
    assert s["p_method"] == "lyapunov" and s["Q"] == "1 I" and s["eq19"] == "corrected"
    np.testing.assert_allclose(s["initial_state"]["value"], ON_REF, atol=1e-15)
    baselines = set(summary["compare"]["baselines"])
    assert "test_copy" in baselines
    assert baselines >= set(controllers.controller_names()) - {"fas", "fas_nominal"}
    assert set(summary["cases"]) == {"nominal", "robust", "tuned"} | baselines
    bad = dict(summary, cases={"robust": summary["cases"]["robust"]})
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, SCHEMA)


def _simulate(cfg, save_every=EVERY):
    return fj.simulate(cfg, ON_REF, t_final=T, dt=1e-3, save_every=save_every,
                       diagnostics="full", dtype=np.float64)


def test_figure_data_equal_fj_simulate(run_dir):
    data = np.load(run_dir / "figure_data.npz")
    for name, robust in (("nominal", False), ("robust", True)):
        ref = _simulate(fj.paper_setup(robust=robust))
        np.testing.assert_allclose(data[f"{name}/time"], ref.time, rtol=0, atol=1e-12)
        np.testing.assert_allclose(data[f"{name}/states"], ref.states, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(data[f"{name}/inputs"], ref.inputs, rtol=1e-12, atol=1e-12)
        for sig in ("f1", "f2", "V_x", "V_z", "phi_x"):
            np.testing.assert_allclose(data[f"{name}/{sig}"], ref[sig], rtol=1e-10, atol=1e-14)


def test_lines_drawn_are_the_simulated_signals():
    settings = ReproduceSettings(t_final=T, save_every=EVERY, sensitivity=False)
    figs = make_figures(run_cases(settings))
    sims = {lab: _simulate(fj.paper_setup(robust=r)) for lab, r in
            (("without compensator (basic FAS)", False), ("with robust compensator", True))}
    checks = {"fig2_states": (("x",), ("z",), ("theta",)), "fig3_errors": (("e_x",), ("e_z",)),
              "fig5_thrusts": (("f1",), ("f2",), ("f1", "f2"))}
    for fig_name, panels in checks.items():
        for ax, sig in zip(figs[fig_name].axes, panels, strict=True):
            for line in ax.get_lines():
                if line.get_label() not in sims:
                    continue
                r = sims[line.get_label()]
                want = r[sig[0]] if len(sig) == 1 else r[sig[0]] - r[sig[1]]
                np.testing.assert_allclose(line.get_xdata(), r.time, atol=1e-12)
                np.testing.assert_allclose(line.get_ydata(), want, rtol=1e-10, atol=1e-13)
    path = figs["fig4_trajectory"].axes[0]
    for line in path.get_lines():
        if line.get_label() in sims:
            r = sims[line.get_label()]
            np.testing.assert_allclose(line.get_xdata(), r["x"], atol=1e-13)
            np.testing.assert_allclose(line.get_ydata(), r["z"], atol=1e-13)
    ref_theta = figs["fig2_states"].axes[2].get_lines()[0].get_ydata()
    t = sims["with robust compensator"].time
    # theta* = atan2(-sin t, 9.8 - cos t) for x* = sin t, z* = cos t
    np.testing.assert_allclose(ref_theta, np.arctan2(-np.sin(t), 9.8 - np.cos(t)), atol=1e-12)


def test_metrics_and_reductions_match_the_trajectory(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    cases = summary["cases"]
    for name, robust in (("nominal", False), ("robust", True)):
        r = _simulate(fj.paper_setup(robust=robust), save_every=1)
        ex = r.states[:, 0] - np.sin(r.time)
        ez = r.states[:, 1] - np.cos(r.time)
        assert cases[name]["max_abs_ex"] == pytest.approx(np.max(np.abs(ex)), rel=1e-9)
        assert cases[name]["max_abs_ez"] == pytest.approx(np.max(np.abs(ez)), rel=1e-9)
        assert cases[name]["peak_u2"] == pytest.approx(np.max(np.abs(r.inputs_raw[:, 1])),
                                                       rel=1e-9)
        assert cases[name]["min_thrust"] == pytest.approx(np.min(np.minimum(r["f1"], r["f2"])),
                                                          rel=1e-9)
    for k in ("max_abs_ex", "max_abs_ez"):
        want = 100 * (1 - cases["robust"][k] / cases["nominal"][k])
        assert summary["reductions"][k]["measured_percent"] == pytest.approx(want, rel=1e-12)
        assert summary["reductions"][k]["paper_percent"] == {"max_abs_ex": 40.9,
                                                             "max_abs_ez": 53.0}[k]


def test_tuned_gains_and_baselines_are_cases(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    tuned = fj.simulate(fj.paper_setup(x_poles=(-2, -3, -4, -5), z_poles=(-2, -3),
                                       epsilon=1e-4), ON_REF, t_final=T, dt=1e-3,
                        diagnostics="full", dtype=np.float64)
    assert summary["cases"]["tuned"]["max_abs_ex"] == pytest.approx(
        tuned.metrics["max_abs_ex"], rel=1e-9)
    assert "tuned" in summary["other_reductions"]
    # the test baseline is the robust law: same numbers
    assert summary["cases"]["test_copy"]["max_abs_ex"] == pytest.approx(
        summary["cases"]["robust"]["max_abs_ex"], rel=1e-12)
    assert "test_copy" in summary["compare"]["baselines"]


def test_compare_without_baselines_says_so(tmp_path, monkeypatch):
    from fasjax.reproduce import _cases

    monkeypatch.setattr(_cases, "baseline_names", lambda: ())
    rc = main(["reproduce", "--out", str(tmp_path), "--t-final", str(T), "--no-sensitivity",
               "--save-every", str(EVERY), "--dpi", "150", "--quiet", "--compare"])
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["compare"]["baselines"] == [] and summary["sensitivity"] is None
    assert "no baseline controllers are registered" in (tmp_path / "report.md").read_text()


def test_sensitivity_table_rows(run_dir):
    sens = json.loads((run_dir / "summary.json").read_text())["sensitivity"]
    mus = {"printed": [0.1, 0.5, 1.0, 1.5, 1.9], "stated": [1.0, 5.0, 10.0, 15.0, 19.0],
           "tuned": [0.2, 1.0, 2.0, 3.0, 3.8]}  # fractions of 2 min|Re lambda| (hand values)
    for gains, want in mus.items():
        got = sorted({r["mu"] for r in sens["rows"] if r["gains"] == gains})
        np.testing.assert_allclose(got, want)
    assert sens["n_rows"] == 3 * 2 * 5 * 4
    for r in sens["rows"]:
        if r["diverged"]:
            assert r["reduction_ex_percent"] is None and not r["reproduces"]
        else:
            want = 100 * (1 - r["robust"]["max_abs_ex"] / r["nominal"]["max_abs_ex"])
            assert r["reduction_ex_percent"] == pytest.approx(want, rel=1e-12)
        assert r["bounds_broken"] == bool(r["robust"]["peak_u2"] > 50 or
                                          r["robust"]["peak_u1"] > 50 or
                                          r["nominal"]["peak_u2"] > 50 or
                                          r["nominal"]["peak_u1"] > 50)
    # the eigvec P with the printed gains is too stiff for RK4 at 1 ms (|lambda| dt ~ 36)
    assert all(r["diverged"] for r in sens["rows"]
               if r["gains"] == "printed" and r["p_method"] == "eigvec")


def test_verdict_logic_on_constructed_runs():
    from fasjax.reproduce._sensitivity import tabulate

    def m(ex, ez, failed=0.0):
        return dict(max_abs_ex=[ex], max_abs_ez=[ez], peak_u1=[10.0], peak_u2=[1.0],
                    bound_violation=[0.0], failed=[failed], t_fail=[math.inf])

    nominal = dict(run=dict(gains="printed", eq19="corrected", robust=False, p_method=None,
                            mu=None), metrics=m(1.0, 2.0))
    runs = [nominal] + [dict(run=dict(gains="printed", eq19="corrected", robust=True,
                                      p_method="lyapunov", mu=mu), metrics=met)
                        for mu, met in ((0.5, m(0.591, 0.94)), (1.0, m(0.5, 0.94)),
                                        (1.5, m(0.591, 0.94, failed=1.0)))]
    table = tabulate(ReproduceSettings(sensitivity_t_final=0.5), runs,
                     {"printed": ["on_reference"]})
    rows = {r["mu"]: r for r in table["rows"]}
    assert rows[0.5]["reproduces"] and rows[0.5]["reduction_ex_percent"] == pytest.approx(40.9)
    assert rows[0.5]["reduction_ez_percent"] == pytest.approx(53.0)
    assert not rows[1.0]["reproduces"] and rows[1.0]["distance_pp"] == pytest.approx(9.1)
    assert rows[1.5]["diverged"] and not rows[1.5]["reproduces"]
    assert table["reproduces_paper"] and table["closest"]["mu"] == 0.5


def test_sensitivity_resumes_without_recomputing(tmp_path, monkeypatch):
    from fasjax.reproduce import _sensitivity

    settings = ReproduceSettings(t_final=T, sensitivity_t_final=SENS_T, save_every=EVERY)
    cache = tmp_path / "sensitivity.json"
    calls = []
    real = _sensitivity._simulate

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(_sensitivity, "_simulate", counted)
    first = _sensitivity.run_sensitivity(settings, cache)
    n = len(calls)
    assert n == 2 * (1 + 2 * 5)
    doc = json.loads(cache.read_text())
    for key in list(doc["runs"])[:3]:  # as if killed before these were written
        del doc["runs"][key]
    write_json_cache(cache, doc)
    again = _sensitivity.run_sensitivity(settings, cache)
    assert len(calls) == n + 3
    assert json.dumps(again, sort_keys=True, default=str) == json.dumps(
        first, sort_keys=True, default=str)


def test_reference_state_is_on_the_reference():
    np.testing.assert_allclose(reference_state(fj.paper_setup()), ON_REF, atol=1e-15)


@pytest.mark.parametrize("argv, words", [
    (["--bogus"], "unrecognized arguments"),
    (["--mu", "5"], "Condition 1"),
    (["--dt", "-1"], "dt"),
    (["--dt", "abc"], "invalid float"),
    (["--t-final", "1.0005"], "multiple of dt"),
    (["--dpi", "72"], "dpi"),
    (["--tolerance", "0"], "tolerance_pp"),
    (["--x0", "1", "2"], "--x0"),
    (["--x0", "0", "0", "2", "0", "0", "0"], "theta"),
    (["--initial-state", "moon"], "invalid choice"),
    (["--gains", "/no/such/gains.json"], "does not exist"),
])
def test_bad_input_is_one_line_and_exit_2(argv, words, tmp_path, capsys):
    try:
        rc = main(["reproduce", "--out", str(tmp_path / "o"), "--quiet", *argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert words in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        rc = main(["reproduce", "--out", str(out), "--quiet", "--t-final", "0.01"])
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert str(out) in err


# ---- figures and reports a reviewer would accept ------------------------------------------
def test_every_figure_passes_the_reviewers_checks_with_many_cases(run_dir):
    """Baselines and tuned gains beside the paper's two cases (the cases of ``run_dir``,
    whose compiled programs this reuses): legends off the data, units on every axis,
    titles; the lines drawn are still the simulated signals."""
    from _figures import check_figures

    settings = ReproduceSettings(t_final=T, save_every=EVERY, sensitivity=False, compare=True,
                                 gains_file=str(run_dir.parent / "tuned.json"))
    cases = run_cases(settings)
    assert len(cases) >= 4
    figs = make_figures(cases)
    assert set(figs) == set(FIGURES)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*layout not applied")  # a collapsed layout
        check_figures(figs)
    # fig 5's panel of f1 - f2 draws it in N (its ticks read mN)
    robust = next(c for c in cases if c.name == "robust")
    line = next(ln for ln in figs["fig5_thrusts"].axes[2].get_lines()
                if ln.get_label() == robust.label)
    np.testing.assert_allclose(line.get_ydata(), robust.result["f1"] - robust.result["f2"])
    assert "mN" in figs["fig5_thrusts"].axes[2].get_ylabel()


def test_report_opens_with_findings_measured_on_the_saved_signals(run_dir):
    from _outputs import check_summary

    summary = check_summary(run_dir / "summary.json", "reproduce_summary")
    report = (run_dir / "report.md").read_text()
    findings = report[report.index("## Findings"):report.index("## What this run did")]
    assert report.index("## Findings") < report.index("## Settings")
    sens = summary["sensitivity"]
    assert f"{sens['n_rows']} combinations" in findings
    assert ("not reproduced" in findings) == (not summary["findings"]["reproduced"])
    red = summary["reductions"]["max_abs_ex"]
    assert f"{red['measured_percent']:.1f} %" in findings and "paper 40.9 %" in findings
    # every claim of Section 5 is in the findings, marked
    claims = {c["claim"]: c for c in summary["findings"]["claims"]}
    assert set(claims) == {"fig2_tracking", "fig4_transient", "fig5_delta_f",
                           "inputs_realizable", "theorem1_z", "theorem1_x"}
    for c in claims.values():
        assert c["paper"] in findings
    # Δf over the first quarter and the second half, from the saved thrusts
    data = np.load(run_dir / "figure_data.npz")
    t = data["robust/time"]
    df = np.abs(data["robust/f1"] - data["robust/f2"])
    first, tail = df[t <= 0.25 * t[-1]].max(), df[t >= 0.5 * t[-1]].max()
    v = claims["fig5_delta_f"]["values"]
    assert v["first_quarter_N"] == pytest.approx(first, rel=1e-12)
    assert v["second_half_N"] == pytest.approx(tail, rel=1e-12)
    assert claims["fig5_delta_f"]["holds"] == bool(tail <= 0.1 * first)
    # the distance to the reference over the first quarter, from the saved states
    dist = {}
    for name in ("nominal", "robust"):
        s, r = data[f"{name}/states"], data[f"{name}/reference"]
        d = np.hypot(s[:, 0] - r[:, 0], s[:, 1] - r[:, 1])
        dist[name] = d[data[f"{name}/time"] <= 0.25 * t[-1]].max()
    np.testing.assert_allclose(claims["fig4_transient"]["values"]["first_quarter_m"],
                               [dist["nominal"], dist["robust"]], rtol=1e-9)
    cases = summary["cases"]
    assert claims["inputs_realizable"]["holds"] == bool(
        cases["robust"]["peak_u1"] <= 50 and cases["robust"]["peak_u2"] <= 50
        and cases["robust"]["min_thrust"] > 0)
    assert claims["theorem1_x"]["holds"] == bool(cases["robust"]["theorem1_ratio_x"] <= 1.001)


def test_summary_stores_pytrees_as_parameters_and_the_report_numbers_as_numbers(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    s = summary["settings"]
    assert s["disturbance"] == {"type": "Sinusoid", "amplitude": [0.02] * 3,
                                "frequency": [math.pi] * 3, "phase": [0.0] * 3,
                                "bias": [0.0] * 3}
    assert s["reference"] == {"type": "PaperReference", "amplitude_x": 1.0,
                              "amplitude_z": 1.0, "frequency": 1.0}
    assert s["config"]["disturbance"] == s["disturbance"]
    assert s["x_poles"] == [-1.0, -1.5, -2.0, -2.5]
    report = (run_dir / "report.md").read_text()
    assert "A^x = [7.5, 19.25, 17.75, 7], A^z = [1.5, 2.5]" in report
    assert "['" not in report
