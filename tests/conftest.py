"""Test configuration: float64 and strict dtype promotion, as in the libraries we admire."""

import atexit
import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

# the command line's persistent compilation cache (on by default) in a folder of the test
# session's, not the user's: subprocesses that name no JAX_COMPILATION_CACHE_DIR inherit it
os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="fasjax-test-cache-")
atexit.register(shutil.rmtree, os.environ["XDG_CACHE_HOME"], True)
