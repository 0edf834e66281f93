"""The one entry-point helper for JAX settings (CLI, benchmarks, tests).

The library never changes global JAX configuration on import; an entry point calls
:func:`configure` first thing. It sets

* ``jax_enable_x64``: GP solves need float64 (an RBF Gram of 1000 points, condition
  4e5, left a residual of 3e-2 in float32 and 7e-11 in float64);
* ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` unless XLA_FLAGS is already set,
  with jaxlib older than 0.11 only: on the CPU (jax 0.10.2), MJX kinematics of the
  16-body arm and hand ran 100x faster and compiled about twice as fast with the flag
  (it slows one dense GP solve by about 1.5x). The XLA of jaxlib 0.11 no longer knows
  the flag and aborts the process on it (seen with 0.11.2), so it is left out there.

The flag only takes effect if it is set before JAX starts its backend, so call
:func:`configure` before any array is made.
"""

from __future__ import annotations

import os

__all__ = ["CPU_XLA_FLAGS", "configure", "cpu_xla_flags", "jaxlib_version", "quiet_mjx_import"]

CPU_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
FLAG_LAST_JAXLIB = (0, 10)  # newest jaxlib (major, minor) whose XLA accepts CPU_XLA_FLAGS


def jaxlib_version() -> tuple[int, ...]:
    """(major, minor) of the installed jaxlib, read without importing JAX; (0, 0) if unknown."""
    from importlib import metadata

    try:
        return tuple(int(part) for part in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return (0, 0)


def cpu_xla_flags(*extra: str) -> str:
    """The XLA_FLAGS value :func:`configure` sets for this jaxlib, followed by ``extra``."""
    flags = [CPU_XLA_FLAGS] if jaxlib_version() <= FLAG_LAST_JAXLIB else []
    return " ".join(flags + list(extra))


def configure(*, x64: bool = True, cpu_flags: bool = True) -> None:
    """Sets float64 and the CPU XLA flag (module docstring); idempotent."""
    if cpu_flags and cpu_xla_flags():
        os.environ.setdefault("XLA_FLAGS", cpu_xla_flags())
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
