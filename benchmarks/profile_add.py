"""Profile of the pieces of ``GPISP.add`` at 2048 contacts (triangular solves, GEMM, update
copy, Cholesky), used to explain the add-vs-refit ratio on the GPU.

Run: ``python -m benchmarks.profile_add`` (prints medians in ms; writes nothing).
``python -m benchmarks.profile_add --trace N ...`` instead runs the donated add (and a
refit) of N contacts under ``jax.profiler`` and prints, per call, the host's wall time,
the device's kernels (how many, their summed time, the longest) and the host's longest
spans, for the XLA panels and for the kernel solves of :mod:`gpjax_isp.panel_kernels`;
``--first`` only the XLA panels.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import collections
import functools
import glob
import statistics
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from benchmarks.add_ab import settings, with_blocks
from benchmarks.gp_throughput import contacts
from gpjax_isp import GPISP, triangular
from gpjax_isp.kernels import gram
from gpjax_isp.model import append_rows_in_place
from gpjax_isp.observations import pack_observations


def main(argv=None, n: int = 2048):
    pts, nrm = contacts(n + 1)
    model = GPISP.fit(pts[:n], nrm[:n], width=0.03, bias=0.03, capacity=n + 1, solver="dense")
    chol = model.cholesky
    rows = chol.shape[0]
    rhs = jnp.asarray(np.random.default_rng(0).normal(size=(rows, 4)))
    small = jnp.asarray(np.cov(np.random.default_rng(1).normal(size=(4, 12))) + np.eye(4))
    pieces = {
        "trsm4": (jax.jit(lambda L, B: jsl.solve_triangular(L, B, lower=True)), (chol, rhs)),
        "trsm4_T": (jax.jit(lambda L, B: jsl.solve_triangular(L.T, B, lower=False)), (chol, rhs)),
        "trsv": (jax.jit(lambda L, v: jsl.solve_triangular(L, v, lower=True)), (chol, rhs[:, 0])),
        "gemm4": (jax.jit(lambda L, B: L @ B), (chol, rhs)),
        "dus": (jax.jit(lambda L, B: jax.lax.dynamic_update_slice(L, B.T, (jnp.int32(rows - 4), jnp.int32(0)))),
                (chol, rhs)),
        "gram_cross": (jax.jit(lambda m: gram(m.kernel, m.points, m.mask, m.points[:1], m.mask[:1])), (model,)),
        "chol": (jax.jit(jnp.linalg.cholesky), (chol @ chol.T,)),
        "inv_trsm": (jax.jit(lambda L: jsl.solve_triangular(L, jnp.eye(L.shape[0]), lower=True)), (chol,)),
        "gemm4_T": (jax.jit(lambda L, B: B.T @ L), (chol, rhs)),
        "gemm4_f32": (jax.jit(lambda L, B: L @ B), (chol.astype(jnp.float32), rhs.astype(jnp.float32))),
        "read_pass": (jax.jit(jnp.sum), (chol,)),
        "gemm4_as_reduce": (jax.jit(lambda L, B: jnp.sum(L[:, :, None] * B[None, :, :], axis=1)), (chol, rhs)),
        "gemm4_T_as_reduce": (jax.jit(lambda L, B: jnp.sum(L[:, :, None] * B[:, None, :], axis=0)), (chol, rhs)),
        "copy": (jax.jit(jnp.copy), (chol,)),
        "chol4": (jax.jit(jnp.linalg.cholesky), (small,)),
        # the add's unrolled steps on every backend (on GPUs it takes the library call, chol4)
        "chol4_unrolled": (jax.jit(functools.partial(triangular.small_cholesky, unroll=4)), (small,)),
        "trsm_4x4": (jax.jit(lambda L, B: jsl.solve_triangular(L, B, lower=True)), (jnp.linalg.cholesky(small), small)),
        "dispatch_model": (jax.jit(lambda m: m.count + 1), (model,)),
        "blocked_solves": (jax.jit(lambda c, i, r: triangular.solve_lower_transposed(c, i, triangular.solve_lower(c, i, r))),
                           (chol, model.block_inverses, rhs)),
        "whole_inverse_solves": (jax.jit(lambda c, i, r: triangular.solve_lower_transposed(
            c, i, triangular.solve_lower(c, i, r))), (chol, triangular.diagonal_inverses(chol, rows), rhs)),
    }
    print(jax.devices()[0].device_kind, jax.__version__, f"{n} contacts, {rows} rows, blocks {model.block_inverses.shape}")
    for name, (fn, args) in pieces.items():
        _, median, _ = T.time_call(fn, *args, repeats=20)
        print(f"{name}: {1e3 * median:.3f} ms", flush=True)


def device_events(fn, argsets):
    """Calls ``fn(*args)`` for each of ``argsets`` under ``jax.profiler`` (after one call
    outside it) and returns (host wall seconds per call, device events, host events), the
    events as (name, duration ns)."""
    T.block(fn(*argsets[0]))
    walls = []
    with tempfile.TemporaryDirectory() as folder:
        with jax.profiler.trace(folder):
            for args in argsets[1:]:
                t0 = time.perf_counter()
                T.block(fn(*args))
                walls.append(time.perf_counter() - t0)
        data = jax.profiler.ProfileData.from_file(glob.glob(f"{folder}/**/*.xplane.pb", recursive=True)[0])
    device, host = [], []
    for plane in data.planes:
        if plane.name.startswith("/device:"):  # the streams' kernels and copies, not XLA's derived lines
            device += [(e.name, e.duration_ns) for line in plane.lines if not line.name.startswith("XLA")
                       for e in line.events]
        elif plane.name == "/host:CPU":
            host += [(e.name, e.duration_ns) for line in plane.lines for e in line.events]
    return walls, device, host


def per_call(events, calls: int, top: int) -> list[tuple[str, float, float]]:
    """The ``top`` event names by summed duration: (name, ms a call, count a call)."""
    summed = collections.defaultdict(lambda: [0, 0.0])
    for name, duration in events:
        summed[name][0] += 1
        summed[name][1] += duration / 1e6
    ranked = sorted(summed.items(), key=lambda kv: -kv[1][1])[:top]
    return [(name, ms / calls, count / calls) for name, (count, ms) in ranked]


def report(label, fn, argsets, top=12):
    """Prints per call: the host's wall time, the device's kernels and their summed time,
    and the ``top`` kernels and host spans by summed time."""
    walls, device, host = device_events(fn, argsets)
    calls = len(walls)
    print(f"{label}: wall {1e3 * statistics.median(walls):.3f} ms, {len(device) / calls:.0f} kernels summing to "
          f"{sum(d for _, d in device) / 1e6 / calls:.3f} ms a call", flush=True)
    for name, ms, count in per_call(device, calls, top):
        print(f"    {ms:8.4f} ms  x{count:4.1f}  {name[:110]}", flush=True)
    print("  host spans a call (nested spans overlap):", flush=True)
    for name, ms, count in per_call(host, calls, top):
        print(f"    {ms:8.4f} ms  x{count:5.1f}  {name[:110]}", flush=True)


def trace(sizes, calls: int = 10, first_only: bool = False):
    """The donated add and a refit of each size: the add with XLA's panels, and unless
    ``first_only`` with the kernel solves of :mod:`gpjax_isp.panel_kernels` (two kernels
    a block), also at 4 and 16 blocks."""
    print(jax.devices()[0].device_kind, jax.__version__, flush=True)
    for n in sizes:
        pts, nrm = contacts(n + 1)
        kw = dict(width=0.03, bias=0.03, capacity=n + 1, solver="dense")
        model = GPISP.fit(pts[:n], nrm[:n], **kw)
        obs = pack_observations(jnp.asarray(pts[n:]), jnp.asarray(nrm[n:]), None, None, None,
                                model.default_point_noise, model.default_normal_noise, model.dtype)
        rows = model.cholesky.shape[0]
        panels = dict(PANELS_ON_GPU=True)
        variants = [("XLA panels", model, dict(PANELS_ON_GPU=False))]
        if not first_only:
            variants.append(("kernel solves", model, panels))
            for nb in (4, 16) if rows > triangular.SINGLE_BLOCK_ROWS else ():
                other = with_blocks(model, nb)
                variants.append((f"kernel solves, blocks of {other.block_inverses.shape[-1]}", other, panels))
        for label, m, values in variants:
            argsets = [(T.block(jax.tree.map(jnp.copy, m)), obs.points, obs.mask, obs.targets, obs.noise)
                       for _ in range(calls + 1)]  # each donated call its own copy
            with settings(**values):
                report(f"n {n} rows {rows} blocks {m.block_inverses.shape[0]}, add in place, {label}",
                       append_rows_in_place, argsets)
        full = GPISP.fit(pts, nrm, **kw)
        report(f"n {n + 1} refit", GPISP.refit, [(full,)] * (calls + 1))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--trace"]:
        sizes = [int(a) for a in sys.argv[2:] if a != "--first"]
        trace(sizes or [16, 2048], first_only="--first" in sys.argv)
    else:
        main()
