"""JAX's persistent compilation cache for the command-line tools.

A rollout of the closed loop takes several seconds to compile on a CPU; with the cache on,
a second run of the same program (a resumed sweep, a sweep's second worker, the same spec
again) loads the compiled program from disk instead. JAX's CPU backend caches like the
others: the entry is keyed by the program, the compiler options, the JAX and XLA versions
and the device, so a change to any of them compiles afresh.

Where the cache lives, in order: an explicit ``path``; ``JAX_COMPILATION_CACHE_DIR`` (or
``jax_compilation_cache_dir``) where already set; else ``$XDG_CACHE_HOME/fasjax/jax`` or
``~/.cache/fasjax/jax``. ``FASJAX_COMPILATION_CACHE=0`` (or ``false``, ``off``, ``no``) or
``enabled=False`` turns it off (whatever folder JAX was given), and JAX's own
``jax_enable_compilation_cache = False`` is respected. The choice is exported to the
environment (``JAX_COMPILATION_CACHE_DIR``, or ``FASJAX_COMPILATION_CACHE=0``) so that
subprocesses (a sweep's workers) make the same one.

The cache is trusted: whoever can write to its folder can make JAX run code of theirs, so
keep it private to the user (the default folder is created with mode 0o700).
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

#: the environment variable that turns the cache off ("0", "false", "off", "no")
ENV_SWITCH = "FASJAX_COMPILATION_CACHE"
#: JAX's own environment variable for the cache folder (read when JAX is imported)
JAX_ENV_DIR = "JAX_COMPILATION_CACHE_DIR"
_OFF = ("0", "false", "off", "no")
#: programs that compile faster than this (s) are not written to the cache: none is
#: skipped (a sweep's first chunk also compiles some twenty small programs, its draws and
#: the gain design, a few seconds together)
MIN_COMPILE_TIME_S = 0.0


def default_cache_dir() -> pathlib.Path:
    """``$XDG_CACHE_HOME/fasjax/jax``, or ``~/.cache/fasjax/jax`` without XDG_CACHE_HOME."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "fasjax" / "jax"


def cache_switched_off() -> bool:
    """Whether ``FASJAX_COMPILATION_CACHE`` turns the cache off."""
    return os.environ.get(ENV_SWITCH, "").strip().lower() in _OFF


def _config(name: str) -> Any:
    """A JAX configuration value by name (the cache's options are not in jax.config's stubs)."""
    import jax

    config: Any = jax.config
    return getattr(config, name)


def enable_compilation_cache(path: str | os.PathLike | None = None, *,
                             enabled: bool | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache; return its folder, or None when off.

    Args:
        path: the cache folder (created if missing). None: ``JAX_COMPILATION_CACHE_DIR`` /
            ``jax_compilation_cache_dir`` where set, else :func:`default_cache_dir`.
        enabled: False turns the cache off for this process (as ``FASJAX_COMPILATION_CACHE
            =0`` does, which is checked when None); True turns it on whatever that says.

    Call it before the first compilation whose result should be cached; a later call with
    another folder switches to it.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    on = not cache_switched_off() if enabled is None else bool(enabled)
    if not _config("jax_enable_compilation_cache"):
        return None
    if not on:
        if _config("jax_compilation_cache_dir"):
            compilation_cache.reset_cache()
            jax.config.update("jax_compilation_cache_dir", None)
        os.environ.pop(JAX_ENV_DIR, None)
        os.environ[ENV_SWITCH] = "0"  # and so for subprocesses
        return None
    if path is not None:
        folder = pathlib.Path(path).expanduser()
    elif _config("jax_compilation_cache_dir") or os.environ.get(JAX_ENV_DIR):
        folder = pathlib.Path(_config("jax_compilation_cache_dir")
                              or os.environ[JAX_ENV_DIR]).expanduser()
    else:
        folder = default_cache_dir()
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    folder = folder.resolve()
    current = _config("jax_compilation_cache_dir")
    if current and pathlib.Path(current).expanduser().resolve() != folder:
        compilation_cache.reset_cache()  # drop the cache already opened at the old folder
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    os.environ[JAX_ENV_DIR] = str(folder)
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(MIN_COMPILE_TIME_S)
    if enabled:
        os.environ.pop(ENV_SWITCH, None)
    return str(folder)
