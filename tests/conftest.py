"""Test-run settings that cut XLA compilation time, which dominates the suite on 2 CPU cores.

- XLA's CPU backend compiles at LLVM optimisation level 0: the tests run tiny batches for a
  few steps, so compile time matters and run time does not (about -25 % on tests/test_hand.py
  on the 2-core machine). Production runs (train.py, benchmarks) keep XLA's default level.
  Set DLSRL_TEST_XLA_OPT=default to test at the default level.
  Demonstration collection, which is bound by run time, pins full optimisation itself
  (dlsrl_jax.data.FULL_OPTIMISATION).
- A persistent compilation cache, fresh for each test run (a temporary folder) unless
  DLSRL_TEST_CACHE names one to keep: identical programs compiled by different test modules
  through different jitted wrappers are compiled once.
Both are set here, before any test module imports jax.
"""

import os
import tempfile

_LEVEL = os.environ.get("DLSRL_TEST_XLA_OPT", "0")
if _LEVEL not in ("0", "1", "2", "3", "default"):
    raise ValueError(f"DLSRL_TEST_XLA_OPT={_LEVEL!r}: allowed are 0, 1, 2, 3 or default")
if _LEVEL != "default":
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_backend_optimization_level={_LEVEL}").strip()

import jax  # noqa: E402  (after XLA_FLAGS)

# Set in the environment, so that pytest-xdist's workers (started after this file is read by
# the controlling process) share the one folder.
if not os.environ.get("DLSRL_TEST_CACHE"):
    os.environ["DLSRL_TEST_CACHE"] = tempfile.mkdtemp(prefix="dlsrl_test_xla_cache_")
jax.config.update("jax_compilation_cache_dir", os.environ["DLSRL_TEST_CACHE"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
