"""pyright in basic mode is clean over fasjax/ and tuning/ (pyrightconfig.json)."""

import json
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_pyright_basic_reports_no_error():
    exe = shutil.which("pyright") or str(pathlib.Path(sys.executable).parent / "pyright")
    if not pathlib.Path(exe).exists():
        pytest.skip("pyright is not installed (it is in the test extra)")
    proc = subprocess.run([exe, "--pythonpath", sys.executable, "--outputjson"], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    report = json.loads(proc.stdout)
    errors = [f"{d['file']}:{d['range']['start']['line'] + 1}: {d['message']}"
              for d in report["generalDiagnostics"] if d["severity"] == "error"]
    assert report["summary"]["filesAnalyzed"] > 50
    assert not errors, "\n".join(errors[:20])
