"""Test configuration: float64 and strict dtype promotion, as in the libraries we admire."""

import atexit
import gc
import os
import pathlib
import shutil
import tempfile

import jax
import pytest

from fasjax._compile_cache import enable_compilation_cache

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

# One folder per test session, shared by pytest-xdist's workers (they inherit the variable
# from the controlling process): the user's cache folder is never touched, and JAX's
# persistent compilation cache lives there, on in this process and in every subprocess
# that inherits the environment, so that a program compiled by one test (a CLI run, a
# worker's rollout) loads from disk in the next instead of compiling again. Tests of the
# cache itself (tests/test_compile_cache.py) and the resume tests give their processes
# their own folders.
if not os.environ.get("FASJAX_TEST_SESSION_DIR"):
    os.environ["FASJAX_TEST_SESSION_DIR"] = tempfile.mkdtemp(prefix="fasjax-test-session-")
    atexit.register(shutil.rmtree, os.environ["FASJAX_TEST_SESSION_DIR"], True)
_SESSION = pathlib.Path(os.environ["FASJAX_TEST_SESSION_DIR"])
os.environ["XDG_CACHE_HOME"] = str(_SESSION / "xdg")
os.environ.pop("FASJAX_COMPILATION_CACHE", None)
enable_compilation_cache(_SESSION / "jax")
# only programs that take a second or more to compile are written here (the CLI writes all)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "1"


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
