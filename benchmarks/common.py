"""Shared benchmark helpers: environment record, compile-apart timing, medians.

Import this module first in a benchmark script: it calls :func:`gpjax_isp.runtime.configure`
(float64, the CPU XLA flag) before JAX starts. Run a benchmark from the repository root
as ``python -m benchmarks.NAME``.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from pathlib import Path

from gpjax_isp.io import files
from gpjax_isp.runtime import configure

configure()

import jax  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def block(x):
    """Blocks until every array leaf of x (JAX or torch) is computed.

    One ``jax.block_until_ready`` for all JAX leaves, and a CUDA synchronisation only once
    a benchmark has imported torch (GPyTorch's outputs). Before, each call blocked leaf by
    leaf and imported torch: a 16-contact add and a refit on the 2-core CPU, which has no
    torch, measured 0.96 and 0.69 ms that way against 0.64 and 0.37 ms, the difference
    being that failed import."""
    jax.block_until_ready([leaf for leaf in jax.tree_util.tree_leaves(x) if isinstance(leaf, jax.Array)])
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        torch.cuda.synchronize()
    return x


def time_call(fn, *args, repeats: int = 5, warmup: bool = True):
    """Returns (first-call seconds, median seconds of ``repeats`` later calls, output).

    The first call includes tracing and compilation for a jitted ``fn``; the
    median is over calls after it, each ended with ``block_until_ready``.
    """
    t0 = time.perf_counter()
    out = block(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = block(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), out


def environment() -> dict:
    dev = jax.devices()[0]
    env = {
        "jax_version": jax.__version__,
        "backend": jax.default_backend(),
        "device": getattr(dev, "device_kind", str(dev)),
        "device_count": jax.device_count(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "x64": bool(jax.config.jax_enable_x64),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    try:
        import numpy

        env["numpy_version"] = numpy.__version__
    except ImportError:  # pragma: no cover
        pass
    return env


def device_tag() -> str:
    return "gpu" if jax.default_backend() == "gpu" else "cpu"


def write_json(path: Path, data: dict) -> None:
    """Writes JSON atomically (:func:`gpjax_isp.io.files.write_json`), creating the folder,
    so an interrupted run keeps the last good file."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    files.write_json(path, data)
