"""Sweep specs: parsing, normal form and hash, the chunk plan, the draws, the results folder
checks, and every bad input rejected with a clear message before anything runs."""

import json
import os
import pathlib

import numpy as np
import pytest

import fasjax as fj
from fasjax import cli
from fasjax.sweep import SpecError, draw_chunk, load_spec, parse_spec, store

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASE = """
samples = 20
horizon = 0.1
chunk_size = 8
block = 4
[families.sinusoid]
amplitude = [0.0, 0.05]
frequency = [1.0, 2.0]
"""


def test_example_specs_parse():
    paper = load_spec(ROOT / "examples" / "sweep_paper.toml")
    assert paper.samples == 10_000 and paper.horizon == 20.0 and paper.precision == "float32"
    assert [c["label"] for c in paper.controllers] == ["fas", "fas_nominal"]
    grid = load_spec(ROOT / "examples" / "sweep_grid.toml")
    assert len(grid.cells) == 25 and grid.n_trajectories == 25 * 256


def test_hash_ignores_formatting_but_not_values():
    a = parse_spec(BASE)
    b = parse_spec("# a comment\n" + BASE.replace("horizon = 0.1", "horizon   = 1e-1")
                   .replace("[0.0, 0.05]", "[0, 0.05]"))
    assert a.hash == b.hash
    assert parse_spec(BASE.replace("samples = 20", "samples = 21")).hash != a.hash
    assert parse_spec("seed = 0\n" + BASE).hash == a.hash  # an explicit default
    assert parse_spec("seed = 1\n" + BASE).hash != a.hash


def test_defaults_come_from_the_samplers():
    spec = parse_spec("samples = 1\n[families.gust]\n")
    gust = spec.families["gust"]
    assert gust["duration"] == [[0.5, 3.0]] * 3 and gust["size"] == [[-0.1, 0.1]] * 3
    assert spec.horizon == 20.0 and spec.dt == 1e-3 and spec.diagnostics == "lyapunov"


def test_tuned_gains_are_embedded(tmp_path):
    fj.save_gains(tmp_path / "g.json", x_poles=[-2, -3, -4, -5], z_poles=[-2, -3],
                  epsilon=1e-4, mu=1.0)
    text = ('samples = 4\ncontrollers = ["fas", {name = "fas", label = "tuned", '
            'gains = "g.json"}]\n')
    (tmp_path / "s.toml").write_text(text)
    spec = load_spec(tmp_path / "s.toml")
    assert spec.controllers[1] == {"label": "tuned", "name": "fas", "gains": {
        "x_poles": [-2.0, -3.0, -4.0, -5.0], "z_poles": [-2.0, -3.0], "epsilon": 1e-4,
        "mu": 1.0}}
    h = spec.hash
    fj.save_gains(tmp_path / "g.json", x_poles=[-2, -3, -4, -6], z_poles=[-2, -3],
                  epsilon=1e-4, mu=1.0)
    assert load_spec(tmp_path / "s.toml").hash != h  # new gains, another sweep


def test_chunk_plan_covers_every_trajectory_once():
    spec = parse_spec(BASE + '[grid]\n"sinusoid.amplitude" = [0.0, 0.01, 0.02]\n')
    seen = set()
    for c in range(spec.n_chunks):
        info = spec.chunk(c)
        assert 0 < info.count <= spec.chunk_size
        for j in range(info.start, info.start + info.count):
            assert (info.cell, j) not in seen
            seen.add((info.cell, j))
    assert seen == {(cell, j) for cell in range(3) for j in range(20)}
    assert spec.n_chunks == 3 * 3 and spec.chunk(2).count == 4


def test_draws_are_reproducible_in_range_and_fixed_by_the_grid():
    spec = parse_spec(BASE + '[grid]\n"sinusoid.amplitude" = [0.0, 0.03]\n')
    a, b = draw_chunk(spec, 4), draw_chunk(spec, 4)
    for k in a.params:
        np.testing.assert_array_equal(a.params[k], b.params[k])
    assert spec.chunk(4).cell == 1
    np.testing.assert_array_equal(a.params["sinusoid.amplitude"], 0.03)
    f = draw_chunk(spec, 0).params["sinusoid.frequency"]
    assert f.shape == (8, 3) and np.all((f >= 1.0) & (f <= 2.0)) and np.unique(f).size == 24
    # a trajectory's draws depend on its place only: more samples keep the existing draws
    more = parse_spec(BASE.replace("samples = 20", "samples = 23"))
    short = draw_chunk(parse_spec(BASE), 2)
    np.testing.assert_array_equal(draw_chunk(more, 2).params["sinusoid.phase"][:4],
                                  short.params["sinusoid.phase"])


@pytest.mark.parametrize("text, message", [
    ("samples = [1, 2", "not valid TOML"),
    ("sampels = 10", "unknown key 'sampels'; did you mean 'samples'?"),
    ("samples = 10\n[setup]\nepsilom = 1e-4", "unknown key 'epsilom'; did you mean 'epsilon'?"),
    ("samples = 10\n[families.sinusiod]", "unknown key 'sinusiod'; did you mean 'sinusoid'?"),
    ("samples = 10\n[families.sinusoid]\namplitud = [0, 1]",
     "unknown key 'amplitud'; did you mean 'amplitude'?"),
    ("samples = 10\n[families.sinusoid]\n[grid]\n'sinusoid.frequncy' = [1.0]",
     "did you mean 'sinusoid.frequency'?"),
    ('samples = 10\ncontrollers = ["fas_nominl"]', "did you mean 'fas_nominal'?"),
    ("samples = 10\n[families.sinusoid]\namplitude = [-0.1, 0.2]",
     "families.sinusoid.amplitude must be >= 0"),
    ("samples = 10\n[families.sinusoid]\namplitude = [[0, 1], [0, 1], [-1, 1]]",
     "families.sinusoid.amplitude must be >= 0"),
    ("samples = 10\n[families.sinusoid]\n[grid]\n'sinusoid.amplitude' = [0.1, -0.2]",
     "must be >= 0"),
    ("samples = 10\n[families.sinusoid]\nfrequency = [0.0, 2.0]",
     "families.sinusoid.frequency must be > 0 (rad/s)"),
    ("samples = 10\n[families.sinusoid]\nfrequency = [-1.0, 2.0]", "must be > 0 (rad/s)"),
    ("samples = 10\n[families.band_limited]\ncutoff = 0", "cutoff must be > 0 (rad/s)"),
    ("samples = 10\n[families.sinusoid]\n[grid]\n'sinusoid.frequency' = [1.0, 0.0]",
     "grid.'sinusoid.frequency' must be > 0 (rad/s)"),
    ("samples = 0", "samples must be an integer >= 1, got 0"),
    ("samples = -5", "samples must be an integer >= 1, got -5"),
    ("samples = 2.5", "samples must be an integer >= 1"),
    ("samples = true", "samples must be an integer >= 1"),
    ("horizon = 1.0", "'samples' is required"),
    ("samples = 4\nhorizon = 0.0105", "horizon = 0.0105 must be a positive integer multiple"),
    ("samples = 4\nchunk_size = 10\nblock = 4", "chunk_size = 10 must be a multiple of block"),
    ("samples = 4\n[families.sinusoid]\namplitude = [0.2, 0.1]", "low <= high"),
    ("samples = 4\n[setup]\nmu = 5.0", "Condition 1"),
    ("samples = 4\n[families.sensor_noise]", "families.sensor_noise.sigma is required"),
    ("samples = 4\n[families.control_period]\nvalues = [0.0015]",
     "must be a positive integer multiple of dt"),
    ("samples = 4\n[grid]\n'gust.size' = [0.1]", "needs its own [families.gust] table"),
    ("samples = 4\nprecision = 'float16'", "precision must be one of"),
])
def test_bad_specs_are_refused_with_a_clear_message(text, message):
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_cli_reports_bad_spec_in_one_line_before_anything_runs(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("samples = 10\n[families.sinusoid]\nfrequency = [0.0, 1.0]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "frequency must be > 0" in err and err.startswith("fasjax")
    assert not out.exists()
    assert cli.main(["sweep", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_folder_of_another_spec_is_refused_and_left_alone(tmp_path, capsys):
    out = tmp_path / "out"
    first = parse_spec(BASE)
    assert store.prepare(out, first) is False
    assert store.prepare(out, first) is True  # the same spec resumes
    before = sorted(p.name for p in out.rglob("*"))
    other = parse_spec(BASE.replace("samples = 20", "samples = 30"))
    with pytest.raises(SpecError, match=r"holds the results of another sweep spec.*samples: "
                                         r"20 -> 30"):
        store.prepare(out, other)
    spec_file = tmp_path / "other.toml"
    spec_file.write_text(BASE.replace("samples = 20", "samples = 30"))
    assert cli.main(["sweep", str(spec_file), "--out", str(out), "--quiet"]) == 2
    assert "another sweep spec" in capsys.readouterr().err
    assert sorted(p.name for p in out.rglob("*")) == before
    assert json.loads((out / "spec.json").read_text())["hash"] == first.hash
    # a folder holding something else is not taken either
    (tmp_path / "misc").mkdir()
    (tmp_path / "misc" / "notes.txt").write_text("x")
    with pytest.raises(SpecError, match="not empty and holds no sweep"):
        store.prepare(tmp_path / "misc", first)


def _chunk_arrays(spec, index):
    n = spec.chunk(index).count
    metrics = [{m: np.zeros(n, np.float32) for m in store.expected_metrics(spec)}
               for _ in spec.controllers]
    return metrics, {"x0": np.zeros((n, 6), np.float32)}


def test_only_complete_chunk_files_of_this_spec_count(tmp_path):
    spec = parse_spec(BASE)
    store.prepare(tmp_path, spec)
    for c in range(3):
        store.write_chunk(tmp_path, spec, c, *_chunk_arrays(spec, c))
    assert store.finished_chunks(tmp_path, spec) == {0, 1, 2}
    path = store.chunk_path(tmp_path, 1)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # a half-written file under the final name
    other = parse_spec("seed = 5\n" + BASE)
    store.write_chunk(tmp_path / "x", other, 2, *_chunk_arrays(other, 2))
    os.replace(store.chunk_path(tmp_path / "x", 2), store.chunk_path(tmp_path, 2))
    assert store.finished_chunks(tmp_path, spec) == {0}
    assert path.with_suffix(".bad").exists() and not path.exists()
    with pytest.raises(ValueError, match="2 of 3 chunks are not finished"):
        store.load_results(tmp_path, spec)


def test_left_over_temporaries_of_own_chunks_only_are_removed(tmp_path):
    spec = parse_spec(BASE)
    store.prepare(tmp_path, spec)
    mine = tmp_path / "chunks" / ".chunk-000000.npz.abc123.tmp"
    theirs = tmp_path / "chunks" / ".chunk-000001.npz.def456.tmp"
    mine.write_bytes(b"partial")
    theirs.write_bytes(b"partial")
    assert store.clean_temporaries(tmp_path, [0, 2]) == 1
    assert not mine.exists() and theirs.exists()


def test_the_tuned_examples_embed_the_committed_gains_file():
    """``sweep_tuned.toml`` and ``falsify_compare.toml`` run the design of
    ``examples/gains/tuned_default.json`` (read here with ``json``, not fasjax), and that
    design keeps Condition 1 (every F eigenvalue left of -mu/2) with Q_x, Q_z positive
    definite."""
    from fasjax import falsify as fz

    raw = json.loads((ROOT / "examples" / "gains" / "tuned_default.json").read_text())
    assert raw["format"] == "fasjax-gains/1"
    sweep = load_spec(ROOT / "examples" / "sweep_tuned.toml").controllers
    falsify = fz.load_spec(ROOT / "examples" / "falsify_compare.toml")["controllers"]
    for entry in (sweep[1], falsify[3]):
        assert entry["label"] == "fas_tuned" and entry["name"] == "fas"
        for key in ("x_poles", "z_poles", "epsilon_x", "epsilon_z", "mu"):
            np.testing.assert_array_equal(entry["gains"][key], raw[key])
        for key in ("Q_x", "Q_z"):
            np.testing.assert_array_equal(entry["gains"][key], raw[key])
    assert [c if isinstance(c, str) else c["label"] for c in falsify] == [
        "fas", "fas_nominal", "cascaded_pid", "fas_tuned"]
    mu = raw["mu"]
    assert max(np.real(raw["x_poles"] + raw["z_poles"])) < -mu / 2
    for key in ("Q_x", "Q_z"):
        q = np.asarray(raw[key])
        np.testing.assert_array_equal(q, q.T)
        assert np.linalg.eigvalsh(q).min() > 0
