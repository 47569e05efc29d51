"""The layer under the commands: one suggestion function, one shape of message for the same
kind of mistake from every command, the same options everywhere, folders owned, no import
circle and no module importing its caller's layer."""

import ast
import json
import pathlib

import jax
import pytest

from fasjax import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
COMMANDS = ("reproduce", "sweep", "tune", "compare", "falsify")

#: per command: a minimal valid spec, and how to write one mistake of each kind into it
SPECS = {
    "reproduce": "",
    "sweep": "samples = 4\n",
    "tune": "",
    "compare": "",
    "falsify": '[[properties]]\nname = "max_abs_ex"\nthreshold = 0.01\n',
}
MISTAKES = {
    "unknown key": {
        "reproduce": ("t_finale = 1.0\n", "t_finale"),
        "sweep": ("sampels = 4\n", "sampels"),
        "tune": ("[optimizer]\nlearnig_rate = 0.1\n", "learnig_rate"),
        "compare": ("[batch]\nseeed = 1\n", "seeed"),
        "falsify": ("budgett = 10\n", "budgett"),
    },
    "wrong type": {
        "reproduce": ("dpi = 'high'\n", "dpi"),
        "sweep": ("seed = 'one'\n", "seed"),
        "tune": ("[train]\nbatch = 'many'\n", "batch"),
        "compare": ("dt = 'small'\n", "dt"),
        "falsify": ("budget = 'lots'\n", "budget"),
    },
    "negative count": {
        "reproduce": ("save_every = -2\n", "save_every"),
        "sweep": ("chunk_size = -2\n", "chunk_size"),
        "tune": ("[train]\nbatch = -2\n", "batch"),
        "compare": ("[batch]\nn = -2\n", "n"),
        "falsify": ("batch = -2\n", "batch"),
    },
}


def _run(argv, capsys):
    try:
        rc = cli.main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    return rc, capsys.readouterr().err.strip()


def _spec_file(tmp_path, command, extra=""):
    text = SPECS[command]
    # a top-level key must come before the tables of the spec
    path = tmp_path / f"{command}.toml"
    path.write_text(extra + text if not extra.startswith("[") else text + extra)
    return path


def test_one_function_suggests_the_nearest_name():
    hits = [p for folder in ("fasjax", "tuning") for p in (ROOT / folder).rglob("*.py")
            if "get_close_matches" in p.read_text()]
    assert [p.relative_to(ROOT).as_posix() for p in hits] == ["fasjax/_spec.py"]


@pytest.mark.parametrize("kind", list(MISTAKES))
@pytest.mark.parametrize("command", COMMANDS)
def test_the_same_mistake_gets_the_same_one_line_shape_from_every_command(
        command, kind, tmp_path, capsys):
    text, key = MISTAKES[kind][command]
    spec = _spec_file(tmp_path, command, text)
    out = tmp_path / "out"
    rc, err = _run([command, str(spec), "--out", str(out), "--quiet"], capsys)
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and err.startswith(f"fasjax {command}: error: ")
    # every command names the spec file first, then what is wrong in it
    assert err.startswith(f"fasjax {command}: error: {spec}: "), err
    assert key in err and "Traceback" not in err
    if kind == "unknown key":
        assert f": unknown key {key!r}; did you mean " in err
    elif kind == "negative count":
        assert f"{key} must be an integer " in err and "got -2" in err
    else:
        assert "must be" in err
    assert not out.exists()  # refused before anything was written


@pytest.mark.parametrize("command", COMMANDS)
def test_a_spec_path_that_is_a_folder_is_one_line(command, tmp_path, capsys):
    rc, err = _run([command, str(tmp_path), "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and len(err.splitlines()) == 1
    assert "is a folder, not a file" in err and str(tmp_path) in err


#: per command: a library call the command makes once its precision is in force (sweep's
#: launch turns x64 on before it counts the workers), and how it holds the precision
RUNS = {
    "reproduce": ("fasjax.reproduce._pipeline.reproduce", lambda a: a[0].precision),
    "sweep": ("fasjax.sweep.launch.worker_count", lambda a: a[1].precision),
    "tune": ("tuning.tune", lambda a: a[0].simulation.precision),
    "compare": ("fasjax.compare.run_compare", lambda a: a[0]["precision"]),
    "falsify": ("fasjax.falsify.falsify", lambda a: a[0]["precision"]),
}


class _Reached(Exception):
    """Raised by the stand-in of the library call: the command got that far."""


@pytest.mark.parametrize("command", COMMANDS)
def test_precision_is_the_spec_s_unless_the_flag_says_otherwise_and_the_command_turns_x64_on(
        command, tmp_path, monkeypatch):
    """JAX starts with 32-bit floats, as outside the tests; every command reads ``precision``
    from its spec (``[simulation] precision`` for tune), ``--precision`` overrides it, and a
    float64 run finds x64 on without any other switch (reproduce scopes x64 to its own
    computations with ``jax.enable_x64``, so only its precision is seen here)."""
    target, read = RUNS[command]
    seen = []

    def reached(*args, **kwargs):
        seen.append((read(args), bool(jax.config.read("jax_enable_x64"))))
        raise _Reached

    monkeypatch.setattr(target, reached)
    line = "[simulation]\nprecision = '{}'\n" if command == "tune" else "precision = '{}'\n"
    for in_spec, flag, expected in (("float64", None, "float64"), ("float32", None, "float32"),
                                    ("float64", "float32", "float32"),
                                    ("float32", "float64", "float64")):
        path = _spec_file(tmp_path, command, line.format(in_spec))
        jax.config.update("jax_enable_x64", False)
        try:
            with pytest.raises(_Reached):
                cli.main([command, str(path), "--out", str(tmp_path / "out"), "--quiet",
                          *(("--precision", flag) if flag else ())])
        finally:
            jax.config.update("jax_enable_x64", True)
        precision, x64 = seen[-1]
        assert precision == expected, (in_spec, flag)
        if command != "reproduce":
            assert x64 == (expected == "float64"), (in_spec, flag)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_takes_the_same_options(command, capsys):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    opts = {o: a for a in sub._actions for o in a.option_strings}
    for name in ("--out", "--precision", "--fresh", "--quiet"):
        assert name in opts, (command, name)
    assert tuple(opts["--precision"].choices) == ("float32", "float64")
    assert opts["--out"].required == (command != "sweep")  # sweep's actions name their folder
    if command != "sweep":
        rc, err = _run([command, "--quiet"], capsys)
        assert rc == 2 and "--out" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("command", COMMANDS)
def test_a_folder_of_another_command_is_refused_and_left_as_it_was(command, tmp_path, capsys):
    other = "tune" if command != "tune" else "sweep"
    folder = tmp_path / "theirs"
    folder.mkdir()
    record = {"format": "fasjax-results/1", "command": other, "hash": "0" * 64, "spec": {}}
    (folder / "spec.json").write_text(json.dumps(record))
    (folder / "summary.json").write_text("{}")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    spec = _spec_file(tmp_path, command)
    rc, err = _run([command, str(spec), "--out", str(folder), "--quiet", "--fresh"], capsys)
    assert rc == 2 and len(err.splitlines()) == 1
    assert f"holds the results of `fasjax {other}`" in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


# ---- the house: no import circle, no module importing its caller's layer ---------------
def _imports() -> dict[str, set[str]]:
    """Module -> the fasjax modules it imports (at any depth of its code), from the source."""
    pkg = ROOT / "fasjax"
    modules = {}
    for path in pkg.rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts)
        modules[name.removesuffix(".__init__")] = path
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")
                    parts = parts[:len(parts) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    deps.add(full if full in modules else base)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def test_no_import_circle():
    graph = _imports()
    # the top-level package re-exports everything; a module asking it for its version is
    # not a circle of the data flow
    edges = {m: deps - {"fasjax"} for m, deps in graph.items() if m != "fasjax"}
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for d in edges.get(m, ()):
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join(path + [m, d]))
            if d not in state:
                visit(d, path + [m])
        state[m] = 2

    for m in edges:
        if m not in state:
            visit(m, [])


#: the data flow, upstream first: no module imports a later layer
LAYERS = [
    {"fasjax.errors", "fasjax._spec", "fasjax._pytree", "fasjax._math", "fasjax._io",
     "fasjax._derivatives", "fasjax._budget"},
    {"fasjax._plant", "fasjax._reference", "fasjax._disturbance", "fasjax._sensor",
     "fasjax._folder"},
    {"fasjax._config"},
    {"fasjax._gains"},
    {"fasjax._controller"},
    {"fasjax._metrics", "fasjax._adjoint", "fasjax._rollout"},
    {"fasjax._results", "fasjax._simulate", "fasjax.families", "fasjax._setup"},
]


def test_no_module_imports_a_later_layer():
    graph = _imports()
    rank = {m: i for i, layer in enumerate(LAYERS) for m in layer}
    for m, deps in graph.items():
        if m not in rank:
            continue
        for d in deps:
            assert d in rank, f"{m} (a core module) imports {d}, a command-level module"
            assert rank[d] <= rank[m], f"{m} imports {d}, a later layer of the data flow"


def test_command_modules_only_parse_arguments_and_call_the_library():
    for path in (ROOT / "fasjax" / "commands").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for n in names:
                assert not n.startswith(("jax", "numpy", "matplotlib")), (path.name, n)
        assert len(path.read_text().splitlines()) < 260, path.name


def test_one_settings_hash_for_plain_values_tuples_and_arrays():
    """The hash of plain settings is the SHA-256 of their canonical JSON (computed here
    independently); tuples hash as lists; an array counts by every value, dtype and shape."""
    import hashlib

    import numpy as np

    from fasjax._spec import settings_hash

    plain = {"b": [1, 2.5, None], "a": {"z": "x", "y": True}}
    text = json.dumps(plain, sort_keys=True, separators=(",", ":"))
    assert settings_hash(plain) == hashlib.sha256(text.encode()).hexdigest()
    assert settings_hash({"b": (1, 2.5, None), "a": {"y": True, "z": "x"}}) == \
        settings_hash(plain)
    assert settings_hash({"k": np.float64(0.5)}) == settings_hash({"k": 0.5})
    a = np.linspace(0.0, 1.0, 7)
    b = a.copy()
    b[3] = np.nextafter(b[3], 2.0)  # one ulp
    assert settings_hash({"k": a}) == settings_hash({"k": a.copy()})
    assert len({settings_hash({"k": v}) for v in (a, b, a.astype(np.float32),
                                                  a.reshape(7, 1))}) == 4
    c = a.copy()
    c[0] = np.nan
    assert settings_hash({"k": c}) == settings_hash({"k": c.copy()}) != settings_hash({"k": a})
    with pytest.raises(TypeError):
        settings_hash({"k": object()})
