"""A Griffe extension for the API reference: Sphinx roles in docstrings as code.

The docstrings name other objects with Sphinx's roles (``:func:`simulate```,
``:class:`~fasjax.errors.SpecError```); the reference renders Markdown, so each role becomes
an inline code span of the name (``~`` keeps only its last component, as in Sphinx).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:func|class|mod|meth|data|attr|exc|obj):`(~?)([^`]+)`")


def _code(match: re.Match[str]) -> str:
    short, name = match.groups()
    return f"`{name.rsplit('.', 1)[-1] if short else name}`"


class SphinxRolesAsCode(griffe.Extension):
    """Rewrite ``:role:`name``` as ```name``` in every docstring."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _ROLE.sub(_code, obj.docstring.value)
