"""Atomic writes and the gains file."""

import json
import os

import numpy as np
import pytest

import fasjax as fj
from fasjax._io import atomic_write_json, atomic_write_npz


def test_gains_file_round_trip_including_complex_poles(tmp_path):
    path = tmp_path / "g.json"
    fj.save_gains(path, x_poles=[-2 + 1j, -2 - 1j, -3, -4], z_poles=[-1.0, -2.0], epsilon=1e-4,
                  mu=0.5, method="test")
    cfg = fj.paper_setup().replace(**fj.load_gains(path))
    assert cfg.x_poles == (-2 + 1j, -2 - 1j, -3.0, -4.0) and cfg.epsilon == 1e-4
    assert json.loads(path.read_text())["meta"] == {"method": "test"}


def test_gains_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        fj.load_gains(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        fj.load_gains(bad)
    bad.write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="is not a fasjax-gains/1"):
        fj.load_gains(bad)


def test_atomic_write_leaves_no_temporary_and_replaces_whole(tmp_path):
    path = tmp_path / "a.npz"
    atomic_write_npz(path, {"x": np.arange(3)})
    atomic_write_npz(path, {"x": np.arange(5)})
    with np.load(path, allow_pickle=False) as z:
        np.testing.assert_array_equal(z["x"], np.arange(5))
    assert os.listdir(tmp_path) == ["a.npz"]
    mask = os.umask(0)
    os.umask(mask)
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~mask  # as a plain open() would make it
    atomic_write_json(tmp_path / "b.json", {"v": float("inf"), "w": np.float32(2.0)})
    assert json.loads((tmp_path / "b.json").read_text()) == {"v": "inf", "w": 2.0}
