"""The one entry-point helper for JAX settings (CLI, benchmarks, tests).

The library never changes global JAX configuration on import; an entry point calls
:func:`configure` first thing. It sets

* ``jax_enable_x64``: GP solves need float64 (an RBF Gram of 1000 points, condition
  4e5, left a residual of 3e-2 in float32 and 7e-11 in float64);
* ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` unless XLA_FLAGS is already set:
  on the CPU, MJX kinematics of the 16-body arm and hand ran 100x faster and compiled
  about twice as fast with the flag (it slows one dense GP solve by about 1.5x).

The flag only takes effect if it is set before JAX starts its backend, so call
:func:`configure` before any array is made.
"""

from __future__ import annotations

import os

__all__ = ["CPU_XLA_FLAGS", "configure", "quiet_mjx_import"]

CPU_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"


def configure(*, x64: bool = True, cpu_flags: bool = True) -> None:
    """Sets float64 and the CPU XLA flag (module docstring); idempotent."""
    if cpu_flags:
        os.environ.setdefault("XLA_FLAGS", CPU_XLA_FLAGS)
    import jax

    jax.config.update("jax_enable_x64", bool(x64))


def quiet_mjx_import():
    """Imports ``mujoco.mjx`` with its "Failed to import warp" lines kept off stdout.

    MJX probes for its optional Warp backend on import and prints a line for each
    failure; the JAX backend this library uses is unaffected.
    """
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx
