"""The one entry-point helper for JAX settings (CLI, benchmarks, tests).

The library never changes global JAX configuration on import; an entry point calls
:func:`configure` first thing. It sets

* ``jax_enable_x64``: GP solves need float64 (an RBF Gram of 1000 points, condition
  4e5, left a residual of 3e-2 in float32 and 7e-11 in float64);
* ``jax_default_matmul_precision="highest"``: float32 products in float32. JAX's
  default on GPUs is TF32 (10 mantissa bits), which on one H200 moved a float32 log
  marginal likelihood by 1.7e-3 relative and a rotated box's potential by 2e-3, against
  a few 1e-7 on the CPU. Float64 products are unaffected. Python users who run float32 on
  a GPU without :func:`configure` get TF32 unless they set it (``with
  jax.default_matmul_precision("highest"):``); the blocked triangular solves and the
  fused kernel products ask for it themselves.
* ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` unless XLA_FLAGS is already set,
  with jaxlib older than 0.11 only: on the CPU (jax 0.10.2), MJX kinematics of the
  16-body arm and hand ran 100x faster and compiled about twice as fast with the flag
  (it slows one dense GP solve by about 1.5x). The XLA of jaxlib 0.11 no longer knows
  the flag and aborts the process on it (seen with 0.11.2), so it is left out there.

* JAX's persistent compilation cache (:func:`enable_compilation_cache`): compiled
  programs (the planner takes about a minute to compile on two CPU cores) are kept on
  disk, so a second process with the same programs and flags loads them instead (all
  of them, however short their compile). The
  folder is ``$GPJAX_ISP_CACHE`` if set (empty: no cache), else
  ``$XDG_CACHE_HOME/gpjax_isp`` (default ``~/.cache/gpjax_isp``). Python users call
  :func:`enable_compilation_cache` themselves.

* ``MUJOCO_GL=egl`` (``osmesa`` where only libOSMesa is found; nothing where neither is)
  unless MUJOCO_GL is already set, on Linux without a display
  (no ``DISPLAY`` or ``WAYLAND_DISPLAY``) and before MuJoCo is imported: MuJoCo's
  default there is GLFW, which needs a window, so off-screen pictures
  (:mod:`gpjax_isp.robot.rendering`) would fail on a server.

On request (``configure(deterministic=True)`` or :func:`deterministic_gpu_ops`, for
studies whose records must repeat) it also adds ``--xla_gpu_deterministic_ops=true`` to
XLA_FLAGS. Without it, reductions on a GPU may sum in a different order from one run to
the next. On one H200, the information-gain explorer made the same 10 grasps in 40 of 40
paired runs with the flag; without it, all 60 runs of a pilot diverged by grasp 9,
because near-tied candidate scores flipped. CPU runs repeat either way, and CPU XLA
accepts the flag and ignores it.

The flags only take effect if they are set before JAX starts its backend, so call
:func:`configure` before any array is made.
"""

from __future__ import annotations

import os

__all__ = ["CPU_XLA_FLAGS", "DETERMINISTIC_XLA_FLAG", "abstract_signature", "cache_directory", "configure",
           "cpu_xla_flags", "deterministic_gpu_ops", "enable_compilation_cache", "headless_gl", "jaxlib_version",
           "package_version", "quiet_mjx_import"]

CPU_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
FLAG_LAST_JAXLIB = (0, 10)  # newest jaxlib (major, minor) whose XLA accepts CPU_XLA_FLAGS
DETERMINISTIC_XLA_FLAG = "--xla_gpu_deterministic_ops=true"


def package_version() -> str:
    """The installed gpjax-isp version ("unknown" when run from an uninstalled tree)."""
    from importlib import metadata

    try:
        return metadata.version("gpjax-isp")
    except metadata.PackageNotFoundError:
        return "unknown"


# ------------------------------------------------------------------ output folder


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


def deterministic_gpu_ops() -> str:
    """Adds ``DETERMINISTIC_XLA_FLAG`` to ``XLA_FLAGS`` (once), so GPU programs give the
    same numbers run after run (module docstring); returns the new XLA_FLAGS. Takes
    effect only before JAX starts its backend, and is inherited by subprocesses."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    if DETERMINISTIC_XLA_FLAG not in flags:
        flags.append(DETERMINISTIC_XLA_FLAG)
    os.environ["XLA_FLAGS"] = " ".join(flags)
    return os.environ["XLA_FLAGS"]


def cache_directory():
    """The default compilation cache folder (module docstring), or None when
    ``GPJAX_ISP_CACHE`` is set empty."""
    from pathlib import Path

    if "GPJAX_ISP_CACHE" in os.environ:
        given = os.environ["GPJAX_ISP_CACHE"].strip()
        return Path(given).expanduser() if given else None
    base = os.environ.get("XDG_CACHE_HOME", "").strip() or Path.home() / ".cache"
    return Path(base) / "gpjax_isp"


def enable_compilation_cache(directory=None, *, min_compile_seconds: float = 0.0):
    """Turns on JAX's persistent compilation cache in ``directory`` (default
    :func:`cache_directory`); programs that compiled in less than
    ``min_compile_seconds`` are not stored. Returns the folder, or None when disabled.
    The default 0 keeps every program, where JAX keeps only those above 1 s. A
    ``gpisp explore`` run has about a hundred programs below 1 s (the play, the belief
    updates, the measures), 3-4 s of compiling in all on two CPU cores. Keeping them
    made a second 3-grasp run take 16 s instead of 19 s.

    Raises:
        ValueError: if the folder cannot be created.
    """
    from pathlib import Path

    folder = cache_directory() if directory is None else Path(directory).expanduser()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"directory: cannot create the compilation cache {str(folder)!r}: {err}") from err
    import jax

    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    return folder


def headless_gl() -> None:
    """Sets ``MUJOCO_GL`` to ``egl`` (or ``osmesa`` where only libOSMesa is installed) where
    MuJoCo would otherwise try a window it cannot have (module docstring); does nothing
    once MuJoCo is imported, when MUJOCO_GL is set, or when neither library is found (so
    importing MuJoCo never depends on a GL library)."""
    import ctypes.util
    import sys

    if (sys.platform.startswith("linux") and "mujoco" not in sys.modules and "MUJOCO_GL" not in os.environ
            and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY")):
        for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
            if ctypes.util.find_library(library):
                os.environ["MUJOCO_GL"] = backend
                return


def configure(*, x64: bool = True, cpu_flags: bool = True, compilation_cache: bool = True,
              matmul_precision: str | None = "highest", deterministic: bool = False) -> None:
    """Sets float64, full float32 products (``matmul_precision``; None keeps JAX's
    default), the CPU XLA flag, the persistent compilation cache, a headless OpenGL
    backend for MuJoCo and (``deterministic``) repeatable GPU reductions (module
    docstring); idempotent. An unusable cache folder only prints a warning."""
    if cpu_flags and cpu_xla_flags():
        os.environ.setdefault("XLA_FLAGS", cpu_xla_flags())
    if deterministic:
        deterministic_gpu_ops()
    headless_gl()
    import jax

    jax.config.update("jax_enable_x64", bool(x64))
    if matmul_precision is not None:
        jax.config.update("jax_default_matmul_precision", matmul_precision)
    if compilation_cache:
        try:
            enable_compilation_cache()
        except ValueError as err:
            import warnings

            warnings.warn(f"no compilation cache: {err}", stacklevel=2)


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


def abstract_signature(*args) -> tuple:
    """A hashable key of the arguments' pytree structure, shapes and dtypes: a jitted
    function compiles again exactly when this key is new."""
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(args)
    return treedef, tuple((tuple(getattr(x, "shape", ())), str(getattr(x, "dtype", type(x).__name__)))
                          for x in leaves)
