"""Test configuration: float64 and the CPU XLA flag, before any array is made.

Compiled executables go to a persistent cache under ``.pytest_cache/jax`` (JAX's own
compilation cache, keyed by the program and the flags), so the two xdist workers, which
compile many of the same kinematics and GP programs, compile each once, and a rerun on
the same machine reuses them. ``GPISP_TEST_JAX_CACHE=0`` turns it off.
"""
import os
from pathlib import Path

from gpjax_isp.runtime import configure, enable_compilation_cache

configure(compilation_cache=False)

if os.environ.get("GPISP_TEST_JAX_CACHE", "1") != "0":
    enable_compilation_cache(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax", min_compile_seconds=0.5)
