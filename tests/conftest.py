import atexit
import os
import shutil
import tempfile

# Tests see four CPU devices, so the sharded paths run for real; set before jax is imported.
# Most tests compile a tiny program and run it a few steps, so LLVM optimising the code is much
# of the suite's time: optimisation level 0 cut the XLA compilation of the quick paper pipeline
# from 87 s to 55 s (CONTRIBUTING.md, "Test"). Results agree to float32 rounding, not bit for
# bit, with the default level; every comparison within the suite runs at one level.
os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4 "
                      "--xla_backend_optimization_level=0")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Many tests compile the same small programs (a tiny network's train step, its inference) in
# new jitted functions, and subprocess tests compile them again: an XLA compilation cache per
# test process (each xdist worker its own: JAX writes entries without a lock), shared with the
# processes its tests start and removed at exit, lets each program compile once there. It
# changes no result; a cache directory the user set is kept.
_OWN_CACHE = "DRJAX_TESTS_OWN_XLA_CACHE"
# Unset, or set by this file in the process that started this one: ours to make.
if os.environ.get("JAX_COMPILATION_CACHE_DIR") in (None, os.environ.get(_OWN_CACHE)):
    _cache = tempfile.mkdtemp(prefix="drjax-tests-xla-cache-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[_OWN_CACHE] = _cache
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")

from hypothesis import settings  # noqa: E402

settings.register_profile("ci", max_examples=30, deadline=None)
settings.load_profile("ci")
