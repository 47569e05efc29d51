"""Bad input to the tuner: clear errors before anything compiles, also from the CLI."""

import dataclasses
from pathlib import Path

import pytest

import tuning
from fasjax.cli import main
from tuning import optimize, spec_from_dict

ROOT = Path(__file__).resolve().parents[1]


def test_example_spec_lists_exactly_the_defaults():
    example = tuning.load_spec(ROOT / "examples" / "tune_default.toml")
    assert example == tuning.Spec() and tuning.spec_hash(example) == tuning.spec_hash(
        tuning.load_spec(None))


@pytest.mark.parametrize("doc,exc,match", [
    ({"params": {"x_poles": [-0.3, -1.5, -2.0, -2.5]}}, ValueError,
     r"x_poles = .* violates Condition 1 for mu = 1.0.*Re\(lambda\) < -mu/2"),
    ({"params": {"z_poles": [-1.0, -1.5]}, "design": {"mu": 2.5}}, ValueError,
     "violates Condition 1"),
    ({"params": {"epsilon": 0.0}}, ValueError, r"\[params\] epsilon must be finite and > 0"),
    ({"params": {"epsilon": -1e-5}}, ValueError, r"epsilon must be finite and > 0"),
    ({"optimizer": {"learning_rate": 0.0}}, ValueError,
     r"\[optimizer\] learning_rate must be finite and > 0"),
    ({"optimizer": {"learning_rate": -0.1}}, ValueError, "learning_rate must be"),
    ({"optimizer": {"name": "adamm"}}, ValueError,
     r"unknown optimiser 'adamm'; did you mean 'adam'\?"),
    ({"optimizer": {"schedule": "cosin"}}, ValueError,
     r"unknown schedule 'cosin'; did you mean 'cosine'\?"),
    ({"loss": {"weights": {"ise": 1.0, "input_exces": 1.0}}}, ValueError,
     r"unknown loss term 'input_exces'; did you mean 'input_excess'\?"),
    ({"loss": {"weights": {"ise": -1.0}}}, ValueError, "must be finite and >= 0"),
    ({"loss": {"reduce": "smoothmax"}}, ValueError, r"did you mean 'smooth_max'\?"),
    ({"optimiser": {}}, ValueError, r"unknown spec section \[optimiser\]; did you mean "
                                    r"'optimizer'\?"),
    ({"optimizer": {"learnig_rate": 0.1}}, ValueError,
     r"\[optimizer\]: unknown key 'learnig_rate'; did you mean 'learning_rate'\?"),
    ({"gradient": {"mode": "backward"}}, ValueError, r"\[gradient\] mode must be one of"),
    ({"test": {"seed": 0}}, ValueError, "must differ from"),
    ({"train": {"batch": 2.5}}, TypeError, r"\[train\] batch must be an integer"),
    ({"params": {"x_poles": [-1, "abc", -2, -3]}}, ValueError, "cannot read the pole"),
    ({"baseline": {"methods": ["cmaes"]}}, ValueError, r"did you mean 'cma'\?"),
    ({"simulation": {"control_period": 0.003}}, ValueError, "multiple of dt"),
])
def test_bad_specs_raise_clear_errors_before_compiling(doc, exc, match):
    with pytest.raises(exc, match=match):
        spec = spec_from_dict(doc)
        optimize.make_optimizer(spec.optimizer)
        tuning.build_problem(spec)


def test_complex_poles_in_the_spec():
    spec = spec_from_dict({"params": {"x_poles": ["-1+1j", [-1, -1], "-2+0.5j", [-2, -0.5]],
                                      "z_poles": [[-2.0, 0.0], -3], "x_form": "complex"}})
    assert spec.params.x_poles == (-1 + 1j, -1 - 1j, -2 + 0.5j, -2 - 0.5j)
    assert spec.params.z_poles == (-2.0, -3.0)


def test_spec_hash_ignores_only_the_checkpoint_interval():
    a = tuning.Spec()
    assert tuning.spec_hash(a) == tuning.spec_hash(
        dataclasses.replace(a, checkpoint=tuning.spec.Checkpoint(every=3)))
    assert tuning.spec_hash(a) != tuning.spec_hash(spec_from_dict({"train": {"seed": 7}}))


@pytest.mark.parametrize("text,match", [
    ("[optimizer]\nlearning_rate = -1.0\n", "learning_rate must be finite and > 0"),
    ("[params]\nx_poles = [-0.1, -1.5, -2.0, -2.5]\n", "violates Condition 1"),
    ("[params]\nepsilon = 0.0\n", "epsilon must be finite and > 0"),
    ("[optimizer]\nname = 'nadamm'\n", "did you mean"),
    ("[loss.weights]\nisee = 1.0\n", "did you mean 'ise'"),
    ("not toml = = 1\n", "is not valid TOML"),
])
def test_cli_reports_bad_specs_in_one_line_with_status_2(tmp_path, capsys, text, match):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    assert main(["tune", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fasjax tune: error:") and match in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out" / "checkpoint.npz").exists()


def test_cli_missing_spec_file(tmp_path, capsys):
    assert main(["tune", str(tmp_path / "none.toml"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
