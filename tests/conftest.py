"""Test configuration: float64 and strict dtype promotion, as in the libraries we admire."""

import atexit
import gc
import os
import pathlib
import shutil
import tempfile

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

# the command line's persistent compilation cache (on by default) stays off in this process
# and the subprocesses that inherit its environment, so that every compilation is a fresh
# one and nothing is written to the user's cache; tests/test_compile_cache.py and the
# resume tests turn it on in their own processes. Any cache folder that is made belongs to
# the session, not to the user.
os.environ["FASJAX_COMPILATION_CACHE"] = "0"
os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="fasjax-test-cache-")
atexit.register(shutil.rmtree, os.environ["XDG_CACHE_HOME"], True)


def _map_limit() -> int | None:
    """Linux's limit on a process's memory mappings (vm.max_map_count), None elsewhere."""
    try:
        return int(pathlib.Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return None


def _map_count() -> int:
    with open("/proc/self/maps", "rb") as f:
        return sum(1 for _ in f)


_MAP_LIMIT = _map_limit()


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs once they hold half of the process's memory maps.

    XLA's CPU backend maps each kernel of a compiled program on its own (a closed-loop
    rollout holds some 450 mappings), and JAX keeps every program it compiled. A session of
    hundreds of tests thus reaches Linux's default limit of 65530 mappings, after which the
    compiler's next mapping fails and the process dies with SIGSEGV inside XLA.
    """
    yield
    if _MAP_LIMIT is not None and _map_count() > _MAP_LIMIT // 2:
        jax.clear_caches()
        gc.collect()
