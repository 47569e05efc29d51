"""Every results folder owned, every cache self-healing, every size bounded, every mistake one
line (exit status 2), whichever command meets it; and whatever another command keeps in its
folder is left byte for byte as it was.

The commands run in this process (``fasjax.cli.main``) on tiny specs. The resumed runs after
damage are compared with a clean run array for array (timings aside: they are measured)."""

from __future__ import annotations

import errno
import json
import math
import os
import pathlib
import shutil

import numpy as np
import pytest

import fasjax as fj
from fasjax import _budget, _folder, _io, cli
from fasjax.errors import ConfigError

COMMANDS = ("reproduce", "sweep", "tune", "compare", "falsify")

#: per command, a tiny valid spec (the first line of a TOML file: top-level keys first)
SPECS = {
    "reproduce": "t_final = 0.2\ndt = 0.01\nsave_every = 1\nsensitivity = false\n",
    "sweep": "samples = 4\nhorizon = 0.1\ndt = 0.01\ncontrollers = ['fas']\n",
    "tune": "[simulation]\nt_final = 0.2\n[train]\nbatch = 2\n[test]\nbatch = 2\n"
            "section5 = false\n",
    "compare": "t_final = 0.2\ndt = 0.01\ncontrollers = ['fas']\n[batch]\nn = 2\n"
               "t_final = 0.2\n",
    "falsify": "horizon = 0.2\ndt = 0.01\nbudget = 4\nbatch = 2\nmethods = ['monte_carlo']\n"
               "[[properties]]\nname = 'max_abs_ex'\nthreshold = 0.01\n",
}


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``fasjax ARGV`` in this process: (exit status, stderr, stdout)."""
    try:
        rc = cli.main(argv)
    except SystemExit as exc:  # argparse
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    return rc, cap.err.strip(), cap.out.strip()


def _one_line(rc: int, err: str, command: str, *words: str) -> None:
    """Exit status 2 and exactly one line on stderr, the command's, naming ``words``."""
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"fasjax {command}: error: "), err
    for w in words:
        assert w in err, (w, err)


def _tree(folder: pathlib.Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes)."""
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture()
def theirs(tmp_path):
    """A results folder of ``fasjax tune`` (record, checkpoint, gains) that no other run may
    touch; the test's assertions end by checking it is byte for byte as it was."""
    folder = tmp_path / "theirs"
    _folder.ResultsFolder(folder, "tune", {"spec": 1}, ("checkpoint*.npz", "*.json")).claim()
    _folder.write_npz(folder / "checkpoint.npz", {"theta": np.arange(3.0)})
    (folder / "tuned_gains.json").write_text('{"x": 1}\n')
    before = _tree(folder)
    yield folder
    assert _tree(folder) == before


def _spec(tmp_path: pathlib.Path, command: str, text: str | None = None) -> pathlib.Path:
    path = tmp_path / f"{command}.toml"
    path.write_text(SPECS[command] if text is None else text)
    return path


def _argv(command: str, spec: pathlib.Path, out: pathlib.Path, *extra: str) -> list[str]:
    return [command, str(spec), "--out", str(out), "--quiet", *extra]


# ---- 1. results folders are owned ----------------------------------------------------------
def _foreign(tmp_path: pathlib.Path, owner: str) -> pathlib.Path:
    folder = tmp_path / f"of-{owner}"
    _folder.ResultsFolder(folder, owner, {"spec": owner}, ("summary.json", "parts")).claim()
    (folder / "summary.json").write_text('{"kept": true}\n')
    _folder.write_npz(folder / "parts" / "a.npz", {"v": np.ones(2)})
    return folder


@pytest.mark.parametrize("fresh", [False, True], ids=["resume", "fresh"])
@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_of_every_other_command_is_refused_and_left_byte_for_byte(
        command, fresh, tmp_path, capsys, theirs):
    spec = _spec(tmp_path, command)
    for owner in [c for c in COMMANDS + ("reproduce-audit",) if c != command]:
        folder = _foreign(tmp_path, owner)
        before = _tree(folder)
        rc, err, _ = _run(_argv(command, spec, folder, *(["--fresh"] if fresh else [])), capsys)
        _one_line(rc, err, command, f"holds the results of `fasjax {owner}`", str(folder))
        assert _tree(folder) == before


@pytest.mark.parametrize("action", ["resume", "report", "merge"])
def test_sweep_actions_refuse_another_commands_folder(action, tmp_path, capsys, theirs):
    rc, err, _ = _run(["sweep", action, str(theirs), "--quiet"], capsys)
    _one_line(rc, err, "sweep", "`fasjax tune`", str(theirs))


# ---- 2. damaged caches heal ----------------------------------------------------------------
def _damage(path: pathlib.Path, kind: str) -> None:
    """Truncate a file to half, empty it, or flip one bit of its contents (of an ``.npz``:
    in the middle of its largest array's bytes; a flip in the padding of an array's header
    changes no data and is rightly not noticed)."""
    data = path.read_bytes()
    if kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "emptied":
        path.write_bytes(b"")
    else:
        at = len(data) // 2
        if path.suffix == ".npz":
            arrays = _folder.read_npz(path, set_aside=False)
            assert arrays is not None
            raw = max((np.ascontiguousarray(a).tobytes() for a in arrays.values()), key=len)
            at = data.index(raw) + len(raw) // 2
        b = bytearray(data)
        b[at] ^= 0x01
        path.write_bytes(bytes(b))


def _arrays(path: pathlib.Path, skip: str = "seconds") -> dict[str, np.ndarray]:
    """A checksummed file's arrays (timings and the checksum, which covers them, left out)."""
    arrays = _folder.read_npz(path, set_aside=False)
    assert arrays is not None, path
    return {k: v for k, v in arrays.items() if skip not in k}


def _assert_same_arrays(a: pathlib.Path, b: pathlib.Path, skip: str = "seconds") -> None:
    x, y = _arrays(a, skip), _arrays(b, skip)
    assert sorted(x) == sorted(y), (a, b)
    for k in x:
        np.testing.assert_array_equal(x[k], y[k], err_msg=f"{b}: {k}")


def test_a_damaged_npz_of_any_kind_is_set_aside_never_raised(tmp_path):
    arrays = {"theta": np.linspace(0.0, 1.0, 5), "name": np.asarray("spec" * 8),
              "n": np.asarray(3)}
    good = _folder.npz_bytes(arrays)
    path = tmp_path / "cache.npz"
    damages = [good[:n] for n in range(0, len(good), 3)]
    for i in range(0, 8 * len(good), 11):  # one flipped bit, all over the file
        b = bytearray(good)
        b[i // 8] ^= 1 << (i % 8)
        damages.append(bytes(b))
    from tuning import checkpoint

    for data in damages:
        path.write_bytes(data)
        checkpoint.check_hash(path, "0" * 64)  # no hash to compare: never an exception
        got = _folder.read_npz(path)  # never an exception
        if got is None:
            assert not path.exists() and path.with_suffix(".bad").read_bytes() == data
        else:  # a flip the zip format ignores (a timestamp, a comment): the data is whole
            assert sorted(got) == sorted(arrays)
            for k, v in arrays.items():
                np.testing.assert_array_equal(got[k], v)


def test_a_damaged_json_cache_of_any_kind_is_set_aside_never_raised(tmp_path):
    path = tmp_path / "calibration.json"
    _folder.write_json_cache(path, {"fas/max_abs_ex": 2.5, "nan": float("nan")})
    good = path.read_bytes()
    damages = [good[:n] for n in range(len(good))]
    for i in range(8 * len(good)):
        b = bytearray(good)
        b[i // 8] ^= 1 << (i % 8)
        damages.append(bytes(b))
    for data in damages:
        path.write_bytes(data)
        got = _folder.read_json_cache(path)
        if got is None:
            assert path.with_suffix(".bad").read_bytes() == data
        else:  # whitespace flipped into whitespace: the same document
            assert got == {"fas/max_abs_ex": 2.5, "nan": "nan"}


TUNE_TINY = """
[params]
per_channel_epsilon = false
[simulation]
t_final = 0.1
[train]
batch = 2
[test]
batch = 2
section5 = false
[optimizer]
iterations = 8
patience = 0
[checkpoint]
every = 4
[baseline]
methods = ["random_search"]
budget_factor = 0.5
"""


@pytest.mark.slow
def test_tune_heals_every_damaged_cache_to_the_clean_result(tmp_path, monkeypatch):
    import tuning
    from fasjax._spec import parse_toml
    from tuning import race

    # the gradient's cost is measured (wall time); fixed, the runs are deterministic
    monkeypatch.setattr(race, "measure_gradient_cost", lambda problem: 2.0)
    spec = tuning.spec_from_dict(parse_toml(TUNE_TINY))
    problem = tuning.build_problem(spec)

    def tune(out: pathlib.Path) -> None:
        tuning.tune(spec, out, progress=False, comparison=False, log=lambda s: None,
                    problem=problem)

    clean = tmp_path / "clean"
    tune(clean)
    # the checkpoint falls back to the one before it; with both damaged training starts over
    cases = {"checkpoint truncated, baseline cache bit-flipped": {
                 "checkpoint.npz": "truncated", "baseline_random_search.npz": "bit-flipped"},
             "both checkpoints damaged": {"checkpoint.npz": "emptied",
                                          "checkpoint.prev.npz": "bit-flipped"}}
    for name, damage in cases.items():
        run = tmp_path / name.replace(" ", "_").replace(",", "")
        shutil.copytree(clean, run)
        for file, kind in damage.items():
            _damage(run / file, kind)
        tune(run)
        for file in damage:
            assert (run / file).with_suffix(".bad").exists(), (name, file)
        assert json.loads((run / "tuned_gains.json").read_text()) == json.loads(
            (clean / "tuned_gains.json").read_text()), name
        for file in ("checkpoint.npz", "baseline_random_search.npz"):
            _assert_same_arrays(clean / file, run / file)


COMPARE_ARGS = ["--controllers", "fas", "--t-final", "0.2", "--dt", "0.01",
                "--batch", "2", "--batch-t-final", "0.2", "--quiet"]


@pytest.mark.slow
def test_compare_heals_every_damaged_part_to_the_clean_result(tmp_path, capsys):
    clean, run = tmp_path / "clean", tmp_path / "run"
    assert _run(["compare", "--out", str(clean), *COMPARE_ARGS], capsys)[0] == 0
    shutil.copytree(clean, run)
    damage = {"paper__fas.npz": "truncated", "batch__fas.npz": "bit-flipped"}
    for file, kind in damage.items():
        _damage(run / "parts" / file, kind)
    assert _run(["compare", "--out", str(run), *COMPARE_ARGS], capsys)[0] == 0
    for file in damage:
        assert (run / "parts" / file).with_suffix(".bad").exists()
    for part in sorted((clean / "parts").glob("*.npz")):
        _assert_same_arrays(part, run / "parts" / part.name)
    assert json.loads((run / "summary.json").read_text()) == json.loads(
        (clean / "summary.json").read_text())


FALSIFY_TINY = """
horizon = 0.2
dt = 0.01
budget = 8
batch = 2
seeds = [0, 1]
methods = ["monte_carlo", "one_plus_one"]
[space]
frequencies = 2
omega_min = 1.0
omega_max = 4.0
[[properties]]
name = "max_abs_ex"
threshold = 0.005
t_start = 0.1
"""


def _without_seconds(doc):
    if isinstance(doc, dict):
        return {k: _without_seconds(v) for k, v in doc.items() if "seconds" not in k}
    if isinstance(doc, list):
        return [_without_seconds(v) for v in doc]
    return doc


@pytest.mark.slow
def test_falsify_heals_every_damaged_search_cache_to_the_clean_result(tmp_path, capsys):
    spec = tmp_path / "falsify.toml"
    spec.write_text(FALSIFY_TINY)
    clean, run = tmp_path / "clean", tmp_path / "run"
    assert _run(_argv("falsify", spec, clean), capsys)[0] == 0
    shutil.copytree(clean, run)
    damage = {"fas__max_abs_ex__monte_carlo__s0.npz": "truncated",
              "fas__max_abs_ex__monte_carlo__s1.npz": "emptied",
              "fas__max_abs_ex__one_plus_one__s0.npz": "bit-flipped"}
    for file, kind in damage.items():
        _damage(run / "parts" / file, kind)
    assert _run(_argv("falsify", spec, run), capsys)[0] == 0
    for file in damage:
        assert (run / "parts" / file).with_suffix(".bad").exists(), file
    for part in sorted((clean / "parts").glob("*.npz")):
        _assert_same_arrays(part, run / "parts" / part.name)
    worst = [_without_seconds(json.loads((f / "worst.json").read_text())) for f in (clean, run)]
    assert worst[0] == worst[1]


SWEEP_TINY = ("samples = 6\nhorizon = 0.1\ndt = 0.01\nchunk_size = 2\nblock = 2\n"
              "controllers = ['fas']\ndiagnostics = 'basic'\n[families.sinusoid]\n")


@pytest.mark.slow
def test_sweep_heals_every_damaged_chunk_to_the_clean_result(tmp_path, capsys):
    spec = _spec(tmp_path, "sweep", SWEEP_TINY)
    clean, run = tmp_path / "clean", tmp_path / "run"
    args = ("--workers", "1", "--no-figures")
    assert _run(_argv("sweep", spec, clean, *args), capsys)[0] == 0
    shutil.copytree(clean, run)
    for i, kind in enumerate(("truncated", "emptied", "bit-flipped")):
        _damage(run / "chunks" / f"chunk-{i:06d}.npz", kind)
    rc, err, _ = _run(_argv("sweep", spec, run, *args), capsys)
    assert rc == 0 and "3 chunk(s) computed" in err
    for i in range(3):
        assert (run / "chunks" / f"chunk-{i:06d}.bad").exists()
        _assert_same_arrays(clean / "chunks" / f"chunk-{i:06d}.npz",
                            run / "chunks" / f"chunk-{i:06d}.npz")
    assert (run / "summary.json").read_bytes() == (clean / "summary.json").read_bytes()
    # --fresh with another spec removes exactly the sweep's files: a user's file stays
    (run / "notes.txt").write_text("mine\n")
    other = _spec(tmp_path, "sweep", SWEEP_TINY.replace("samples = 6", "samples = 2"))
    assert _run(_argv("sweep", other, run, *args, "--fresh"), capsys)[0] == 0
    assert (run / "notes.txt").read_text() == "mine\n"
    assert sorted(p.name for p in (run / "chunks").iterdir()) == ["chunk-000000.npz"]


# ---- 3. sizes bounded before anything runs ------------------------------------------------
def _grid(n: int) -> str:
    return ", ".join(f"{1.0 + i * 1e-3:.4f}" for i in range(n))


#: per case: the command, a spec that cannot fit, and what the refusal names
OVERSIZED = {
    "1e12 samples": ("sweep", "samples = 1000000000000\n", "memory"),
    "2000 x 2000 grid": ("sweep", "samples = 1\n[families.sinusoid]\n[grid]\n"
                         f"'sinusoid.frequency' = [{_grid(2000)}]\n"
                         f"'sinusoid.phase' = [{_grid(2000)}]\n", "files"),
    "1e8 band-limited components": ("sweep", "samples = 4\n[families.band_limited]\n"
                                    "components = 100000000\n", "memory"),
    "sweep horizon 1e308, dt 1e-300": ("sweep", "samples = 4\nhorizon = 1e308\n"
                                       "dt = 1e-300\n", "overflow"),
    "tune batch 1e12": ("tune", "[train]\nbatch = 1000000000000\n", "memory"),
    "tune 1e20 iterations": ("tune", "[optimizer]\niterations = 100000000000000000000\n",
                             "iterations"),
    "tune horizon 1e308, dt 1e-300": ("tune", "[simulation]\nt_final = 1e308\ndt = 1e-300\n"
                                      "control_period = 1e-300\n", "overflow"),
    "compare batch 1e12": ("compare", "[batch]\nn = 1000000000000\n", "memory"),
    "compare horizon 1e308, dt 1e-300": ("compare", "t_final = 1e308\ndt = 1e-300\n",
                                         "overflow"),
    "falsify budget 1e9 at batch 1": ("falsify", SPECS["falsify"].replace(
        "budget = 4\nbatch = 2", "budget = 1000000000\nbatch = 1"), "memory"),
    "falsify horizon 1e308, dt 1e-300": ("falsify", SPECS["falsify"].replace(
        "horizon = 0.2\ndt = 0.01", "horizon = 1e308\ndt = 1e-300"), "overflow"),
}


@pytest.mark.parametrize("case", list(OVERSIZED))
def test_a_spec_that_cannot_fit_is_refused_at_once_with_its_estimate(case, tmp_path, capsys,
                                                                     theirs):
    command, text, why = OVERSIZED[case]
    out = tmp_path / "out"
    rc, err, _ = _run(_argv(command, _spec(tmp_path, command, text), out), capsys)
    _one_line(rc, err, command, "cannot run on this machine", why, "trajectory-steps",
              "peak memory", f"on {_budget.cores()} CPU core")
    assert not out.exists()


def test_reproduce_and_its_audit_are_bounded_too(tmp_path, capsys, theirs):
    rc, err, _ = _run(["reproduce", "--out", str(tmp_path / "o"), "--audit",
                       "--audit-t-final", "1e6", "--dt", "1e-6"], capsys)
    _one_line(rc, err, "reproduce", "cannot run on this machine", "trajectory-steps")
    rc, err, _ = _run(["reproduce", "--out", str(tmp_path / "o"), "--t-final", "600",
                       "--dt", "1e-6", "--save-every", "1"], capsys)
    _one_line(rc, err, "reproduce", "memory", "trajectory-steps")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", COMMANDS)
def test_dry_run_prints_the_estimate_and_writes_nothing(command, tmp_path, capsys, theirs):
    out = tmp_path / "out"
    rc, err, stdout = _run(_argv(command, _spec(tmp_path, command), out, "--dry-run"), capsys)
    assert rc == 0 and err == "", err
    assert len(stdout.splitlines()) == 1 and stdout.startswith(f"fasjax {command}: estimate: ")
    for word in ("trajectory-steps", "peak memory", "CPU core"):
        assert word in stdout
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [f"{command}.toml", "theirs"])


def test_the_estimate_counts_what_the_spec_asks_for(tmp_path):
    from fasjax.sweep import load_spec
    from fasjax.sweep.budget import estimate

    one = estimate(load_spec(_spec(tmp_path, "sweep", SWEEP_TINY)).data)
    grid = estimate(load_spec(_spec(tmp_path, "sweep", SWEEP_TINY + "[grid]\n"
                                    "'sinusoid.frequency' = [1.0, 2.0, 3.0]\n")).data)
    # 6 samples x 1 controller x 10 steps, then 3 cells of them
    assert one.trajectory_steps == 6 * 10 and grid.trajectory_steps == 3 * 6 * 10
    assert one.seconds == pytest.approx(60 / (_budget.STEPS_PER_SECOND_PER_CORE *
                                              _budget.cores()))
    assert one.problem() is None and 0 < one.peak_bytes < 1e9


def test_a_100_by_100_grid_plans_its_chunks_without_listing_its_cells(tmp_path):
    from fasjax.sweep import load_spec

    spec = load_spec(_spec(tmp_path, "sweep", SWEEP_TINY + "[grid]\n"
                           f"'sinusoid.frequency' = [{_grid(100)}]\n"
                           f"'sinusoid.phase' = [{_grid(100)}]\n"))
    assert spec.n_cells == 10_000 and spec.n_chunks == 10_000 * 3
    infos = [spec.chunk(i) for i in range(spec.n_chunks)]
    assert "cells" not in vars(spec)  # the bookkeeping never built the list of cells
    assert [(c.cell, c.part, c.start, c.count) for c in infos[:4]] == [
        (0, 0, 0, 2), (0, 1, 2, 2), (0, 2, 4, 2), (1, 0, 0, 2)]
    assert infos[-1].cell == 9_999 and len(spec.cells) == 10_000
    assert spec.cells[-1] == {"sinusoid.frequency": 1.099, "sinusoid.phase": 1.099}


# ---- 4. every user mistake is one line ------------------------------------------------------
@pytest.mark.parametrize("command", COMMANDS)
def test_a_file_where_the_results_folder_belongs(command, tmp_path, capsys, theirs):
    spec = _spec(tmp_path, command)
    rc, err, _ = _run(_argv(command, spec, theirs / "tuned_gains.json"), capsys)
    _one_line(rc, err, command, "is a file, not a folder")


@pytest.mark.parametrize("command", COMMANDS)
def test_a_spec_path_that_is_missing_a_folder_under_a_file_or_a_symlink_loop(
        command, tmp_path, capsys, theirs):
    loop = tmp_path / "loop.toml"
    loop.symlink_to(loop)
    cases = {str(tmp_path / "missing.toml"): "does not exist",
             str(theirs / "tuned_gains.json" / "spec.toml"): "Not a directory",
             str(loop): "symbolic links", str(tmp_path): "is a folder, not a file"}
    for path, words in cases.items():
        rc, err, _ = _run([command, path, "--out", str(tmp_path / "out"), "--quiet"], capsys)
        _one_line(rc, err, command, path, words)
    assert not (tmp_path / "out").exists()


def test_a_results_folder_under_a_file_or_in_a_symlink_loop(tmp_path, capsys, theirs):
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    spec = _spec(tmp_path, "sweep")
    for out in (theirs / "tuned_gains.json" / "out", loop):
        rc, err, _ = _run(_argv("sweep", spec, out), capsys)
        _one_line(rc, err, "sweep", str(out))


def _failing_disk(monkeypatch, code: int, when) -> None:
    """Make every atomic write whose path ``when(path)`` selects fail as a disk would."""
    real = _io._write

    def write(path: pathlib.Path, data: bytes) -> None:
        if when(path):
            raise OSError(code, os.strerror(code), str(path))
        real(path, data)

    monkeypatch.setattr(_io, "_write", write)


def test_a_read_only_disk_is_one_line_naming_the_file(tmp_path, capsys, monkeypatch, theirs):
    _failing_disk(monkeypatch, errno.EROFS, lambda p: True)
    out = tmp_path / "out"
    rc, err, _ = _run(_argv("compare", _spec(tmp_path, "compare"), out), capsys)
    _one_line(rc, err, "compare", str(out / "spec.json"), "Read-only file system")


@pytest.mark.slow
def test_a_full_disk_is_one_line_and_what_was_finished_stays_usable(tmp_path, capsys,
                                                                   monkeypatch):
    spec = _spec(tmp_path, "sweep", SWEEP_TINY)
    out = tmp_path / "out"
    args = ("--workers", "1", "--no-figures")
    # the disk fills up after the chunks: the summary cannot be written
    _failing_disk(monkeypatch, errno.ENOSPC, lambda p: p.name == "summary.json")
    rc, err, _ = _run(_argv("sweep", spec, out, *args), capsys)
    _one_line(rc, err, "sweep", str(out / "summary.json"), "No space left on device")
    monkeypatch.undo()  # space freed: the same command only writes the summary
    rc, err, _ = _run(_argv("sweep", spec, out, *args), capsys)
    assert rc == 0 and "0 chunk(s) computed, 3 already finished" in err, err
    assert json.loads((out / "summary.json").read_text())["scenarios"] == 6


def _gains(tmp_path: pathlib.Path, text: str) -> pathlib.Path:
    path = tmp_path / "gains.json"
    path.write_text(text)
    return path


GAINS = {"format": "fasjax-gains/1", "x_poles": [-1.0, -1.5, -2.0, -2.5],
         "z_poles": [-1.0, -1.5], "epsilon": 1e-5, "mu": 1.0}


@pytest.mark.parametrize("text,words", [
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (json.dumps(GAINS).replace('"mu": 1.0', '"mu": ' + "9" * 400), "400 digits"),
    (json.dumps(GAINS).replace('"mu": 1.0', '"mu": ' + "9" * 5000), "not valid JSON"),
    (json.dumps({k: v for k, v in GAINS.items() if k != "epsilon"}), "needs 'epsilon'"),
    (json.dumps({**GAINS, "mu": True}), "mu must be a number, got True"),
    (json.dumps({**GAINS, "epsilon": "1e-5"}), "epsilon must be a number, got '1e-5'"),
    (json.dumps({**GAINS, "x_poles": [-1.0, False, -2.0, -2.5]}), "x_poles"),
])
def test_a_bad_gains_file_is_one_line(text, words, tmp_path, capsys, theirs):
    gains = _gains(tmp_path, text)
    rc, err, _ = _run(["reproduce", "--gains", str(gains), "--out", str(tmp_path / "o"),
                       "--t-final", "0.2", "--dt", "0.01", "--save-every", "1",
                       "--no-sensitivity", "--quiet"], capsys)
    _one_line(rc, err, "reproduce", str(gains), words)
    spec = _spec(tmp_path, "compare", SPECS["compare"].replace(
        "controllers = ['fas']", f"controllers = [{{name = 'fas', gains = '{gains}'}}]"))
    rc, err, _ = _run(_argv("compare", spec, tmp_path / "o"), capsys)
    _one_line(rc, err, "compare", words)
    assert not (tmp_path / "o").exists()


def test_a_results_record_too_deep_or_too_large_is_one_line(tmp_path, capsys, theirs):
    for text in ("[" * 100_000 + "]" * 100_000, '{"format": ' + "7" * 5000 + "}"):
        (tmp_path / "o").mkdir(exist_ok=True)
        (tmp_path / "o" / "spec.json").write_text(text)
        rc, err, _ = _run(["sweep", "resume", str(tmp_path / "o")], capsys)
        _one_line(rc, err, "sweep", "is not a fasjax results record")


TUNE_MISTAKES = {
    "x0_scale of 2 entries": ("[scenarios]\nx0_scale = [0.1, 0.2]\n", "x0_scale"),
    "x0_base of strings": ("[scenarios]\nx0_base = ['a', 0, 0, 0, 0, 0]\n", "x0_base"),
    "a mass range below 0": ("[scenarios]\nmass = [-1.0, 1.0]\n", "mass"),
    "a reversed range": ("[scenarios]\ngust_duration = [3.0, 0.5]\n", "gust_duration"),
    "robust amplitude of strings": ("[robust]\namplitude = ['a', 0.1, 0.1]\n", "amplitude"),
    "a loss term's weight as a string": ("[loss]\nweights = {tail_rms = 'x'}\n", "tail_rms"),
    "an unknown optimiser": ("[optimizer]\nname = 'adamm'\n", "adamm"),
    "a bool iterations": ("[optimizer]\niterations = true\n", "iterations"),
}


@pytest.mark.parametrize("case", list(TUNE_MISTAKES))
def test_a_tune_setting_mistake_is_one_line_before_anything_runs(case, tmp_path, capsys,
                                                                theirs):
    text, key = TUNE_MISTAKES[case]
    spec = _spec(tmp_path, "tune", SPECS["tune"] + text)
    rc, err, _ = _run(_argv("tune", spec, tmp_path / "o"), capsys)
    _one_line(rc, err, "tune", key)
    assert not (tmp_path / "o").exists()


def test_library_mistakes_are_one_config_error(tmp_path):
    cfg = fj.paper_setup()
    x0s = np.tile(np.array([0.0, 1.0, 0.0, 1.0, 0.0, 0.0]), (2, 1))
    with pytest.raises(ConfigError, match="devices must name at least one device"):
        fj.simulate_batch(cfg, x0s, t_final=0.1, dt=0.01, devices=[])
    two = np.ones((2, 2))
    with pytest.raises(ConfigError, match=r"d\(t\) of one trajectory cannot be evaluated"):
        fj.simulate_batch(cfg, x0s, fj.Sinusoid(amplitude=two, frequency=two, phase=0 * two,
                                                bias=0 * two), t_final=0.1, dt=0.01)
    with pytest.raises(ConfigError, match=r"cfg.disturbance: d\(t\) of one trajectory"):
        fj.simulate(cfg.replace(disturbance=fj.Sinusoid(amplitude=np.ones(2),
                                                        frequency=np.ones(2))),
                    x0s[0], t_final=0.1, dt=0.01)
    from fasjax import sweep

    spec = sweep.load_spec(_spec(tmp_path, "sweep"))
    with pytest.raises(ConfigError, match="devices must name at least one device"):
        sweep.run_sweep(spec, tmp_path / "sweep", devices=[], progress=False)
    assert not (tmp_path / "sweep").exists()
    for bad in ({"mass": float("nan")}, {"inertia": -0.01}, {"mass": np.array([1.0, 0.0])},
                {"gravity": math.inf}, {"mass": 10**400}):
        with pytest.raises(ConfigError, match=f"PlantParams.{next(iter(bad))} must be finite "
                                              "and > 0"):
            fj.PlantParams(**bad)
    with pytest.raises(TypeError, match="PlantParams.mass must be a number"):
        fj.PlantParams(mass=True)
    for value in (float("nan"), math.inf):
        with pytest.raises(ConfigError, match="must be finite to be saved"):
            fj.save_gains(tmp_path / "g.json", x_poles=GAINS["x_poles"],
                          z_poles=GAINS["z_poles"], epsilon=value, mu=1.0)
    assert not (tmp_path / "g.json").exists()
    with pytest.raises(ConfigError, match="needs 'epsilon'"):
        fj.load_gains(_gains(tmp_path, json.dumps({k: v for k, v in GAINS.items()
                                                   if k != "epsilon"})))


def test_an_unexpected_error_keeps_its_traceback(tmp_path, monkeypatch):
    from fasjax.compare import _run as compare_run

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(compare_run, "run_paper", broken)
    with pytest.raises(ZeroDivisionError):
        cli.main(_argv("compare", _spec(tmp_path, "compare"), tmp_path / "o"))


# ---- 5. checks before the work --------------------------------------------------------------
CHECKS = {
    "tune control period not a multiple of dt": (
        "tune", SPECS["tune"].replace("t_final = 0.2", "t_final = 0.2\ncontrol_period = 0.005"),
        "control_period = 0.005 must be a positive integer multiple of dt = 0.004"),
    "tune negative section5_t_final": (
        "tune", SPECS["tune"].replace("section5 = false", "section5_t_final = -1.0"),
        "section5_t_final must be finite and > 0"),
    "tune section5_t_final not a multiple of dt": (
        "tune", SPECS["tune"].replace("section5 = false", "section5_t_final = 0.2001"),
        "section5_t_final = 0.2001 must be a positive integer multiple"),
    "tune t_settle not a multiple of dt": (
        "tune", SPECS["tune"].replace("t_final = 0.2", "t_final = 0.2\nt_settle = 0.1001"),
        "t_settle = 0.1001 must be a positive integer multiple"),
    "sweep control period not a multiple of dt": (
        "sweep", SPECS["sweep"] + "[setup]\ncontrol_period = 0.015\n",
        "setup.control_period = 0.015 must be a positive integer multiple of dt = 0.01"),
    "sweep grid of control periods": (
        "sweep", SPECS["sweep"] + "[grid]\n'setup.control_period' = [0.01, 0.025]\n",
        "0.025 must be a positive integer multiple of dt = 0.01"),
    "falsify control period not a multiple of dt": (
        "falsify", SPECS["falsify"].replace("[[properties]]", "[setup]\ncontrol_period = "
                                            "0.015\n[[properties]]"),
        "setup.control_period = 0.015 must be a positive integer multiple"),
    "reproduce negative sensitivity_t_final": (
        "reproduce", SPECS["reproduce"] + "sensitivity_t_final = -1.0\n",
        "sensitivity_t_final must lie in (0, 600] s"),
}


@pytest.mark.parametrize("case", list(CHECKS))
def test_a_setting_is_checked_before_the_work(case, tmp_path, capsys, theirs):
    command, text, words = CHECKS[case]
    out = tmp_path / "o"
    rc, err, _ = _run([command, str(_spec(tmp_path, command, text)), "--out", str(out)],
                      capsys)  # not quiet: the refusal is the only output
    _one_line(rc, err, command, words)
    assert not out.exists()

