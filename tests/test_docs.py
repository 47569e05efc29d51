"""The documentation: the site builds strictly, every link and path it names exists, the API
reference documents exactly the public names, and the example specs list the defaults."""

import importlib.util
import json
import os
import pathlib
import re
import subprocess
import sys

import pytest

import fasjax
import tuning

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.rglob("*.md"))
MARKDOWN = [ROOT / "README.md", ROOT / "CHANGELOG.md", *PAGES]
#: folders whose text files may name repository paths
SOURCES = ("fasjax", "tuning", "benchmarks", "examples", "notebooks", "tests", "docs", ".ci")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".ipynb", ".yml", ".yaml", ".cff", ".json", ".txt", ""}
#: a path inside the repository, as a text names it (a docs page, an example spec, ...)
REPO_PATH = re.compile(r"(?<![\w./-])((?:docs|examples|benchmarks|notebooks|tests|fasjax|tuning)"
                       r"/[\w./-]*\w\.(?:md|json|toml|py|ipynb|png|pdf|csv|cff|yml))(?![\w/])")
#: outputs that the commands and benchmarks write (not part of a checkout)
GENERATED = ("benchmarks/results/",)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _text_files() -> list[pathlib.Path]:
    files = [p for p in ROOT.iterdir() if p.is_file() and p.suffix in TEXT_SUFFIXES]
    for top in SOURCES:
        for p in (ROOT / top).rglob("*"):
            if p.is_file() and p.suffix in TEXT_SUFFIXES and "__pycache__" not in p.parts:
                files.append(p)
    return files


def _read(path: pathlib.Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return ""


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs", reason="mkdocs is not installed (pip install -e '.[docs]')")
    pytest.importorskip("material", reason="mkdocs-material is not installed")
    pytest.importorskip("mkdocstrings_handlers.python", reason="mkdocstrings-python is not "
                                                                "installed")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
         str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "WARNING" not in proc.stderr, proc.stderr
    assert (tmp_path / "site" / "api" / "fasjax" / "index.html").is_file()


def test_markdown_links_resolve():
    missing = []
    for page in MARKDOWN:
        for target in LINK.findall(_read(page)):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path = target.split("#", 1)[0]
            resolved = (page.parent / path).resolve()
            inside = DOCS if page.is_relative_to(DOCS) else ROOT
            if not resolved.exists() or not resolved.is_relative_to(inside):
                missing.append(f"{page.relative_to(ROOT)}: {target}")
    assert not missing, missing


def test_named_repository_paths_exist():
    missing = []
    for f in _text_files():
        for path in REPO_PATH.findall(_read(f)):
            if "*" in path or path.startswith(GENERATED):
                continue
            if not (ROOT / path).exists():
                missing.append(f"{f.relative_to(ROOT)}: {path}")
    assert not missing, missing


def test_nothing_points_outside_the_repository():
    outside = ".." + "/shared"  # spelled in two parts so that this file does not match
    hits = [str(f.relative_to(ROOT)) for f in _text_files()
            if outside in _read(f) or "/work/" + "shared" in _read(f)]
    assert not hits, hits


def test_the_notes_the_code_cites_are_in_the_repository():
    assert (DOCS / "paper-notes.md").is_file()
    loose = []
    for f in _text_files():
        if f.is_relative_to(DOCS) or f.name in ("test_docs.py", "mkdocs.yml"):
            continue
        for m in re.finditer(r"paper-notes", _read(f)):
            text = _read(f)
            if text[max(0, m.start() - 5):m.start()] != "docs/" or \
                    text[m.end():m.end() + 3] != ".md":
                loose.append(f"{f.relative_to(ROOT)}: {text[m.start() - 10:m.end() + 10]!r}")
    assert not loose, loose


def _directives(page: pathlib.Path) -> list[str]:
    return re.findall(r"^::: ([\w.]+)$", _read(page), re.M)


def test_api_reference_documents_exactly_the_public_names():
    modules = {n for n in fasjax.__all__ if n in ("errors", "families", "baselines", "compare",
                                                  "controllers", "falsify", "sweep")}
    names = set(fasjax.__all__) - modules
    core = _directives(DOCS / "api" / "fasjax.md")
    assert len(core) == len(set(core)), "a name is documented twice"
    assert {d.removeprefix("fasjax.") for d in core} == names
    everywhere = {d for p in (DOCS / "api").glob("*.md") for d in _directives(p)}
    for sub in modules | {"reproduce"}:
        assert f"fasjax.{sub}" in everywhere, sub
    assert "tuning" in everywhere
    for sub in ("losses", "race", "robust"):
        assert sub in tuning.__all__ and f"tuning.{sub}" in everywhere


def test_example_specs_list_the_defaults():
    from fasjax.compare import load_spec as load_compare
    from fasjax.reproduce import ReproduceSettings
    from fasjax.reproduce._settings import load_settings

    assert load_settings(ROOT / "examples" / "reproduce_paper.toml") == ReproduceSettings()
    assert load_compare(ROOT / "examples" / "compare.toml") == load_compare()


def _performance():
    spec = importlib.util.spec_from_file_location("performance", DOCS / "performance.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_performance_page_renders_the_benchmarks_json(tmp_path):
    perf = _performance()
    empty = perf.render(tmp_path)
    for name in perf.BENCHMARKS:
        assert f"python benchmarks/{name}.py" in empty
    (tmp_path / "rollout.json").write_text(json.dumps({
        "benchmark": "rollout", "command": "python benchmarks/rollout.py",
        "machine": "a test machine",
        "rows": [{"what": "batched rollout", "value": 1.5e8, "target": ">= 1.5e7"}]}))
    (tmp_path / "falsify.json").write_text(json.dumps({
        "benchmark": "falsify", "quick": True, "machine": "x86_64", "cores": 2,
        "gradient_cost": {"reverse": 3.4}, "best_value": 10.6,
        "methods": {"gradient": {"best_at": {"100": 9.0, "1000": 9.8},
                                 "rollouts_to_reach": 300.0, "seconds_to_reach": 1.0}},
        "verdicts": {"value_vs_mc": {"ratio": 1.3, "target": 1.5}}}))
    text = perf.render(tmp_path)
    assert "| `rollout` | batched rollout | 1.5e+08 | >= 1.5e7 |" in text
    assert "`python benchmarks/rollout.py` on a test machine" in text
    assert "`python benchmarks/falsify.py --quick` on x86_64, 2 cores" in text
    assert "not a measurement" in text
    assert "python benchmarks/sweep.py" in text  # still without a results file
