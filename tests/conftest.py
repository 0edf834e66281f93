"""Test configuration: float64 and the CPU XLA flags, before any array is made.

Besides the library's flag, the tests compile with LLVM optimisation level 0
(``--xla_backend_optimization_level=0``): the suite spends most of its time compiling
small programs that then run briefly, and on two CPU cores this cut the planner tests from
97 to 77 s and the prior tests from 76 to 47 s. A user's own XLA_FLAGS are kept.

Compiled executables go to a persistent cache under ``.pytest_cache/jax`` (JAX's own
compilation cache, keyed by the program and the flags), so the two xdist workers, which
compile many of the same kinematics and GP programs, compile each once, and a rerun on
the same machine reuses them. Programs that compiled in 0.1 s or more are kept (with
0.5 s a cold run took 418-426 s on two cores, with 0.1 s 406 s; the cache holds about
19 MB). ``GPISP_TEST_JAX_CACHE=0`` turns it off. The command line
under test gets the same folder (``GPJAX_ISP_CACHE``), so tests never write to the
user's own cache.
"""
import os
from pathlib import Path

import pytest

from gpjax_isp.runtime import configure, cpu_xla_flags, enable_compilation_cache

os.environ.setdefault("XLA_FLAGS", cpu_xla_flags("--xla_backend_optimization_level=0"))
configure(compilation_cache=False)

TEST_CACHE = Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax"
if os.environ.get("GPISP_TEST_JAX_CACHE", "1") != "0":
    enable_compilation_cache(TEST_CACHE, min_compile_seconds=0.1)
    os.environ["GPJAX_ISP_CACHE"] = str(TEST_CACHE)  # the CLI under test: this cache, never the user's
else:
    os.environ["GPJAX_ISP_CACHE"] = ""


# Files that share one compiled program through session fixtures run in one xdist worker,
# as if they were one file: the verified planner's tests compare it with the planner of
# tests/optimisation/planning/conftest.py, which then compiles and traces once (15 s).
SHARED_WORKER = {"tests/optimisation/planning/test_verify.py": "tests/optimisation/planning/test_planner.py"}


@pytest.hookimpl(optionalhook=True)  # an xdist hook: unknown, and skipped, without the plugin
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` with the files of :data:`SHARED_WORKER` in one work unit; any
    other mode, or an xdist without this scheduler, keeps its own."""
    if config.getoption("dist", None) != "loadfile":
        return None
    try:
        from xdist.scheduler import LoadFileScheduling
    except ImportError:
        return None

    class SharedFileScheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            scope = super()._split_scope(nodeid)
            return SHARED_WORKER.get(scope, scope)

    return SharedFileScheduling(config, log)
