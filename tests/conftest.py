"""Test configuration: float64 and strict dtype promotion, as in the libraries we admire."""

import atexit
import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

# the command line's persistent compilation cache (on by default) stays off in this process
# and the subprocesses that inherit its environment: commands run in-process one after
# another, each switching the cache's folder, and a later compilation crashed (SIGSEGV)
# while writing to the cache; tests/test_compile_cache.py runs the cache in its own
# processes. Any cache folder that is made belongs to the session, not to the user.
os.environ["FASJAX_COMPILATION_CACHE"] = "0"
os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="fasjax-test-cache-")
atexit.register(shutil.rmtree, os.environ["XDG_CACHE_HOME"], True)
