"""Small helpers that turn frozen dataclasses into JAX pytrees.

Array-valued fields are pytree leaves (traced under ``jit``, batched under ``vmap``,
differentiated under ``grad``); fields declared with :func:`static` are part of the tree
structure and must be hashable.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def static(default: Any = dataclasses.MISSING, **kwargs: Any) -> Any:
    """A dataclass field that is static metadata of the pytree (hashable, never traced)."""
    metadata = dict(kwargs.pop("metadata", {}), static=True)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass registered as a JAX pytree node."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)
