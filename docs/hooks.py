"""MkDocs hooks of the documentation site (``hooks:`` in ``mkdocs.yml``).

* The performance page's tables are rendered at build time from the benchmarks' JSON files
  (``docs/performance.py``), in place of the line ``<!-- benchmark tables -->``, so that the
  page always shows the figures the repository holds.
* The gallery page, generated with its figures by the gallery script, joins the navigation
  when it exists.
"""

from __future__ import annotations

import importlib.util
import pathlib
from typing import Any

DOCS = pathlib.Path(__file__).resolve().parent
MARKER = "<!-- benchmark tables -->"


def _performance() -> Any:
    spec = importlib.util.spec_from_file_location("fasjax_docs_performance",
                                                  DOCS / "performance.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def on_config(config: Any) -> Any:
    if (DOCS / "gallery.md").exists():
        nav = config["nav"]
        guides = next(item for item in nav if isinstance(item, dict) and "Guides" in item)
        pages = guides["Guides"]
        if not any(isinstance(p, dict) and "gallery.md" in p.values() for p in pages):
            pages.append({"Gallery": "gallery.md"})
    return config


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    if page.file.src_uri == "performance.md":
        return markdown.replace(MARKER, _performance().render())
    return markdown
