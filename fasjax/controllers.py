"""Named controllers, so that sweeps, reports and the CLI can pick one by name.

A factory maps a :class:`fasjax.Config` to a controller pytree with the
:class:`fasjax.Controller` interface. The FAS controller is registered here; baseline
controllers register themselves from their own modules (imported on first lookup).
"""

from __future__ import annotations

import importlib
import pathlib
from collections.abc import Callable, Mapping
from typing import Any

from . import _spec
from ._config import Config
from ._controller import make_controller
from ._io import gains_from_document, gains_to_document, load_gains
from .errors import ConfigError, FasjaxError, SpecError

ControllerFactory = Callable[[Config], Any]
#: keys of a controller entry in a spec: ``{name, label, gains}``
CONTROLLER_KEYS: tuple[str, ...] = ("name", "label", "gains")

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
        err = _spec.unknown("controller", name, _REGISTRY)
        raise ConfigError(str(err))
    return _REGISTRY[name][0](cfg)


def parse_gains(where: str, value: Any, base_dir: str | pathlib.Path = ".") -> dict[str, Any]:
    """Tuned gains in a spec, in normal form (JSON data): a ``fasjax-gains/1`` file's path
    (relative to ``base_dir``) or a table with the same keys."""
    if isinstance(value, str):
        path = pathlib.Path(value)
        path = path if path.is_absolute() else pathlib.Path(base_dir) / path
        try:
            return gains_to_document(load_gains(path))
        except FasjaxError as exc:
            raise SpecError(f"{where}: {exc}") from None
    if isinstance(value, Mapping):
        try:
            return gains_to_document(gains_from_document(dict(value), where))
        except FasjaxError as exc:
            raise SpecError(str(exc)) from None
    raise SpecError(f"{where} must be a gains file path or a table, got {value!r}")


def parse_controllers(raw: Any, base_dir: str | pathlib.Path = ".", *,
                      where: str = "controllers",
                      check: Callable[[dict[str, Any]], Any] | None = None
                      ) -> list[dict[str, Any]]:
    """The ``controllers`` of a spec in normal form: ``[{label, name, gains}, ...]``.

    Each entry is a registered name (``"fas"``) or a table ``{name, label, gains}`` whose
    ``gains`` are tuned gains (:func:`parse_gains`); ``check(gains)`` validates them against
    the spec's setup (Condition 1, ...). Labels must be unique.
    """
    if not isinstance(raw, list) or not raw:
        raise SpecError(f"{where} must be a non-empty list of controller names or tables "
                        "{name, label, gains}")
    known = controller_names()
    out: list[dict[str, Any]] = []
    for i, item in enumerate(raw):
        at = f"{where}[{i}]"
        item = {"name": item} if isinstance(item, str) else _spec.table(at, item)
        _spec.check_keys(at, item, CONTROLLER_KEYS)
        name = item.get("name")
        if not isinstance(name, str):
            raise SpecError(f"{at} needs a controller 'name' (one of {', '.join(known)})")
        if name not in known:
            raise _spec.unknown("controller", name, known, where=at)
        gains = None if item.get("gains") is None else parse_gains(f"{at}.gains",
                                                                   item["gains"], base_dir)
        label = item.get("label", name if gains is None else f"{name}_tuned")
        if not isinstance(label, str) or not label.replace("_", "").replace("-", "").isalnum():
            raise SpecError(f"{at}.label must be letters, digits, '_' or '-', got {label!r}")
        if gains is not None and check is not None:
            check(gains)
        out.append({"label": label, "name": name, "gains": gains})
    labels = [c["label"] for c in out]
    for lab in labels:
        if labels.count(lab) > 1:
            raise SpecError(f"{where}: label {lab!r} is used twice; give each a 'label'")
    return out


def entry_config(cfg: Config, entry: Mapping[str, Any]) -> Config:
    """``cfg`` with a controller entry's tuned gains applied (unchanged without gains)."""
    if entry.get("gains") is None:
        return cfg
    return cfg.replace(**gains_from_document(entry["gains"], "gains"))


def entry_controller(cfg: Config, entry: Mapping[str, Any]) -> Any:
    """The controller of a spec's entry, built for ``cfg`` with the entry's tuned gains."""
    return get_controller(entry["name"], entry_config(cfg, entry))


register_controller("fas", lambda cfg: make_controller(cfg.replace(robust=True)),
                    "FAS law with the robust compensator (the paper's proposal)")
register_controller("fas_nominal", lambda cfg: make_controller(cfg.replace(robust=False)),
                    "FAS law without the compensator (the paper's baseline)")
