"""Named controllers, so that sweeps, reports and the CLI can pick one by name.

A factory maps a :class:`fasjax.Config` to a controller pytree with the
:class:`fasjax.Controller` interface. The FAS controller is registered here; baseline
controllers register themselves from their own modules (imported on first lookup).
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from typing import Any

from ._config import Config, make_controller

ControllerFactory = Callable[[Config], Any]

_REGISTRY: dict[str, tuple[ControllerFactory, str]] = {}
#: modules that register further controllers when imported (missing ones are skipped)
PLUGIN_MODULES: tuple[str, ...] = ("fasjax.baselines",)
_loaded = False


def register_controller(name: str, factory: ControllerFactory, description: str = "") -> None:
    """Make ``factory(cfg)`` available under ``name``."""
    _REGISTRY[name] = (factory, description)


def _load_plugins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in PLUGIN_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


def controller_names() -> tuple[str, ...]:
    """Every registered controller name."""
    _load_plugins()
    return tuple(_REGISTRY)


def describe_controllers() -> dict[str, str]:
    """Name -> one-line description."""
    _load_plugins()
    return {k: v[1] for k, v in _REGISTRY.items()}


def get_controller(name: str, cfg: Config) -> Any:
    """The controller registered as ``name``, built for ``cfg``."""
    _load_plugins()
    if name not in _REGISTRY:
        near = difflib.get_close_matches(name, list(_REGISTRY), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ValueError(f"unknown controller {name!r}{hint} Known: {', '.join(_REGISTRY)}")
    return _REGISTRY[name][0](cfg)


register_controller("fas", lambda cfg: make_controller(cfg.replace(robust=True)),
                    "FAS law with the robust compensator (the paper's proposal)")
register_controller("fas_nominal", lambda cfg: make_controller(cfg.replace(robust=False)),
                    "FAS law without the compensator (the paper's baseline)")
