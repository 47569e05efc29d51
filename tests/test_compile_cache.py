"""fasjax._compile_cache: where the persistent compilation cache goes, the off switch, that a
second process loads what the first compiled, and that a sweep's workers inherit it. Each
case runs in a fresh process (JAX reads its cache settings once)."""

import json
import os
import pathlib
import subprocess
import sys

import jax

from fasjax import _compile_cache
from fasjax.sweep import workers

ROOT = pathlib.Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json, sys
import jax
from fasjax._compile_cache import enable_compilation_cache
hits = []
jax.monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name.endswith("cache_hits") else None)
kw = json.loads(sys.argv[1])
folder = enable_compilation_cache(**kw)
y = jax.jit(lambda x: (x * 3.0 + 1.0).sum())(jax.numpy.arange(7.0))
print(json.dumps({"folder": folder, "config": jax.config.jax_compilation_cache_dir,
                  "hits": len(hits), "y": float(y)}))
"""


def _run(tmp_path, env=None, **kwargs) -> dict:
    base = {k: v for k, v in os.environ.items()
            if not k.startswith(("JAX_", "XLA_", "FASJAX_", "XDG_"))}
    base.update(PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", HOME=str(tmp_path / "home"))
    base.update(env or {})
    out = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(kwargs)], env=base,
                         capture_output=True, text=True, timeout=900, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_default_folder_follows_xdg_and_a_second_process_loads_the_program(tmp_path):
    xdg = tmp_path / "xdg"
    first = _run(tmp_path, env={"XDG_CACHE_HOME": str(xdg)})
    assert first["folder"] == str((xdg / "fasjax" / "jax").resolve()) == first["config"]
    assert (xdg / "fasjax" / "jax").stat().st_mode & 0o777 == 0o700
    assert first["hits"] == 0 and any((xdg / "fasjax" / "jax").iterdir())
    second = _run(tmp_path, env={"XDG_CACHE_HOME": str(xdg)})
    assert second["hits"] >= 1 and second["y"] == first["y"] == 70.0
    # without XDG_CACHE_HOME: ~/.cache/fasjax/jax
    home = _run(tmp_path)
    assert home["folder"] == str((tmp_path / "home" / ".cache" / "fasjax" / "jax").resolve())


def test_explicit_folder_jax_variable_and_the_off_switches(tmp_path):
    explicit = _run(tmp_path, path=str(tmp_path / "here"))
    assert explicit["folder"] == str((tmp_path / "here").resolve())
    respected = _run(tmp_path, env={"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jaxs")})
    assert respected["folder"] == str((tmp_path / "jaxs").resolve())
    for value in ("0", "off", "False"):
        off = _run(tmp_path, env={"FASJAX_COMPILATION_CACHE": value,
                                  "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jaxs")})
        assert off["folder"] is None and off["config"] is None
    assert _run(tmp_path, enabled=False)["folder"] is None
    forced = _run(tmp_path, env={"FASJAX_COMPILATION_CACHE": "0"}, enabled=True,
                  path=str(tmp_path / "forced"))
    assert forced["folder"] == str((tmp_path / "forced").resolve())


def test_sweep_workers_inherit_the_cache_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "c"))  # no compile meanwhile
    try:
        env = workers._worker_env(0, 2, -1)
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    assert env["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "c")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "d"))
    assert workers._worker_env(1, 2, -1)["JAX_COMPILATION_CACHE_DIR"] == str(tmp_path / "d")
    monkeypatch.setenv(_compile_cache.ENV_SWITCH, "0")
    assert workers._worker_env(1, 2, -1)[_compile_cache.ENV_SWITCH] == "0"


CLI_SPEC = """
name = "cache"
samples = 4
horizon = 0.05
dt = 0.001
seed = 3
chunk_size = 4
block = 4
worst = 0
controllers = ["fas"]
[setup]
disturbance = "paper"
[families.sensor_noise]
sigma = 1e-4
"""


def _cli_sweep(tmp_path, out: pathlib.Path, xdg: pathlib.Path, *extra: str) -> dict:
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JAX_", "XLA_", "FASJAX_", "XDG_"))}
    env.update(PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu", XDG_CACHE_HOME=str(xdg),
               HOME=str(tmp_path / "home"))
    spec = tmp_path / "spec.toml"
    spec.write_text(CLI_SPEC)
    subprocess.run([sys.executable, "-m", "fasjax", "sweep", str(spec), "--out", str(out),
                    "--quiet", "--no-figures", "--workers", "1", *extra], env=env,
                   capture_output=True, text=True, timeout=900, check=True)
    (record,) = (out / "runs").glob("process-*.json")
    return json.loads(record.read_text())


def test_every_command_takes_the_switch():
    from fasjax import cli

    parser = cli.build_parser()
    assert {"reproduce", "sweep", "tune", "compare", "falsify"} <= set(cli.COMMANDS)
    for name in cli.COMMANDS:
        args = parser.parse_args([name, "x.toml", "--out", "o", "--no-compilation-cache"])
        assert args.no_compilation_cache, name


def test_the_cli_caches_by_default_and_a_second_run_loads_from_the_cache(tmp_path):
    """``fasjax sweep`` twice: the second run's record shows cache hits; with
    ``--no-compilation-cache`` no cache folder is made and nothing is loaded."""
    xdg = tmp_path / "xdg"
    first = _cli_sweep(tmp_path, tmp_path / "a", xdg)
    assert any((xdg / "fasjax" / "jax").iterdir())
    second = _cli_sweep(tmp_path, tmp_path / "b", xdg)
    assert second["compile_cache_hits"] >= 1
    assert second["compile_cache_hits"] > first["compile_cache_hits"]
    off = _cli_sweep(tmp_path, tmp_path / "c", tmp_path / "xdg-off", "--no-compilation-cache")
    assert off["compile_cache_hits"] == 0 and not (tmp_path / "xdg-off").exists()
