"""``fasjax compare``: the report's numbers are the library's, parts resume, bad input exits 2."""

import json

import numpy as np

import fasjax as fj
from fasjax.cli import main
from fasjax.controllers import get_controller

ARGS = ["--controllers", "fas_nominal,eso_fas", "--t-final", "1.0", "--dt", "0.002",
        "--precision", "float64",
        "--batch", "3", "--batch-t-final", "1.0", "--seed", "3"]


def test_compare_writes_the_report_and_resumes(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--out", str(out), *ARGS]) == 0
    for name in ("report.md", "summary.json", "paper_errors.png", "paper_inputs.png",
                 "batch_metrics.png"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["paper"]) == {"fas_nominal", "eso_fas"}
    # the paper-scenario numbers are those of an independent fj.simulate call
    cfg = fj.paper_setup()
    res = fj.simulate(cfg, np.zeros(6), t_final=1.0, dt=0.002, diagnostics="basic",
                      controller=get_controller("eso_fas", cfg))
    for key in ("max_abs_ex", "rms_ez", "peak_u1", "peak_u2"):
        assert summary["paper"]["eso_fas"][key] == res.metrics[key]
    # batch statistics agree with the stored per-trajectory metrics
    part = np.load(out / "parts" / "batch__fas_nominal.npz")
    st = summary["batch"]["fas_nominal"]
    assert st["n"] == 3 and st["failures"] == int(part["m_failed"].sum())
    ok = ~part["m_failed"].astype(bool)
    assert st["metrics"]["max_abs_ez"]["worst"] == float(part["m_max_abs_ez"][ok].max())
    report = (out / "report.md").read_text()
    assert "`eso_fas`" in report and "![batch_metrics.png](batch_metrics.png)" in report
    capsys.readouterr()
    # a second run reuses every finished part; a deleted part alone is recomputed
    (out / "parts" / "batch__eso_fas.npz").unlink()
    assert main(["compare", "--out", str(out), *ARGS]) == 0
    err = capsys.readouterr().err
    assert err.count("reusing") == 3 and "batch scenario, eso_fas ..." in err
    assert json.loads((out / "summary.json").read_text())["batch"] == summary["batch"]


def test_compare_bad_input_exits_2(tmp_path, capsys):
    assert main(["compare", "--out", str(tmp_path), "--controllers", "fas,pid"]) == 2
    err = capsys.readouterr().err
    assert "unknown controller 'pid'" in err and len(err.strip().splitlines()) == 1
    assert main(["compare", "--out", str(tmp_path), "--batch", "0"]) == 2
    assert "--batch" in capsys.readouterr().err
    assert main(["compare", "--out", str(tmp_path), "--t-final", "1.0005"]) == 2
    assert "--t-final" in capsys.readouterr().err


def test_compare_figures_and_summary_pass_the_checks_and_quiet_is_silent(tmp_path, capsys):
    from _figures import check_figures
    from _outputs import check_summary

    from fasjax._folder import read_npz
    from fasjax.compare._report import make_figures

    out = tmp_path / "cmp"
    assert main(["compare", "--out", str(out), *ARGS, "--quiet"]) == 0
    assert capsys.readouterr().err == ""  # --quiet: no bar, no messages
    summary = check_summary(out / "summary.json", "compare_summary")
    assert summary["format"] == "fasjax-compare-summary/1"
    labels = list(summary["paper"])
    paper = {n: read_npz(out / "parts" / f"paper__{n}.npz") for n in labels}
    batch = {n: {k[2:]: v for k, v in read_npz(out / "parts" / f"batch__{n}.npz").items()
                 if k.startswith("m_")} for n in labels}
    figs = make_figures(paper, batch, fj.paper_setup().u_max)
    assert all((out / name).exists() for name in figs)
    check_figures(figs)
