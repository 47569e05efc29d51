"""Small helpers that turn frozen dataclasses into JAX pytrees.

Array-valued fields are pytree leaves (traced under ``jit``, batched under ``vmap``,
differentiated under ``grad``); fields declared with :func:`static` are part of the tree
structure and must be hashable.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, TypeVar

import jax

if TYPE_CHECKING:
    # Tells type checkers that ``pytree_dataclass`` builds a frozen dataclass (``__init__``,
    # ``dataclasses.replace``, ...). Only type checkers read it, so ``typing_extensions`` is
    # no runtime dependency.
    from typing_extensions import dataclass_transform
else:
    def dataclass_transform(**_kwargs: Any) -> Any:
        return lambda decorated: decorated

T = TypeVar("T")


def static(*, default: Any = dataclasses.MISSING, **kwargs: Any) -> Any:
    """A dataclass field that is static metadata of the pytree (hashable, never traced).

    ``default`` is keyword-only: type checkers read a field's default from that keyword.
    """
    metadata = dict(kwargs.pop("metadata", {}), static=True)
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static))
def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass registered as a JAX pytree node."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)
