"""Checks of the commands' JSON outputs: each summary validates against its documented
schema (``docs/schemas``, equal to the code's), and no value is a Python repr."""

from __future__ import annotations

import json
import pathlib
import re
from typing import Any

import jsonschema

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: what a Python repr looks like inside a string: "Sinusoid(amplitude=", "array([", "(-1+2j)"
REPR = re.compile(r"[A-Za-z_]\w*\(\w+=|array\(|\(-?[\d.]+[+-][\d.]+j\)|^\['|^<\w+ ")


def stored_schema(name: str) -> dict[str, Any]:
    """docs/schemas/<name>.json, checked to equal the code's schema."""
    from fasjax._schemas import schema_texts

    text = (ROOT / "docs" / "schemas" / f"{name}.json").read_text(encoding="utf-8")
    assert text == schema_texts()[f"{name}.json"], f"docs/schemas/{name}.json is stale"
    schema = json.loads(text)
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def python_reprs(doc: Any, where: str = "") -> list[str]:
    """Every string value of a JSON document that looks like a Python repr."""
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in python_reprs(v, f"{where}.{k}")]
    if isinstance(doc, list):
        return [p for i, v in enumerate(doc) for p in python_reprs(v, f"{where}[{i}]")]
    if isinstance(doc, str) and REPR.search(doc):
        return [f"{where}: {doc[:80]!r}"]
    return []


def check_summary(path: str | pathlib.Path, schema: str) -> dict[str, Any]:
    """Read a JSON output, validate it against docs/schemas/<schema>.json and assert that
    it holds no Python repr; returns it."""
    doc = json.loads(pathlib.Path(path).read_text(encoding="utf-8"))
    jsonschema.validate(doc, stored_schema(schema))
    reprs = python_reprs(doc)
    assert not reprs, reprs
    return doc
