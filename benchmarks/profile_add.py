"""Profile of the pieces of ``GPISP.add`` at 2048 contacts (triangular solves, GEMM, update
copy, Cholesky), used to explain the add-vs-refit ratio on the GPU.

Run: ``python -m benchmarks.profile_add`` (prints medians in ms; writes nothing).
``python -m benchmarks.profile_add --trace N ...`` instead runs the donated add (and a
refit) of N contacts under ``jax.profiler`` and prints, per call, the device's kernels:
how many, their summed time, the program's span on the device against the host's wall
time, and the kernels that take longest, for the XLA panels and for
:func:`gpjax_isp.triangular.panel_times` (with and without the diagonal blocks).
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import collections
import dataclasses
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

from benchmarks.add_ab import settings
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
    outside it) and returns (host wall seconds per call, {line name: [(name, start_ns,
    duration_ns)]} of the device planes)."""
    T.block(fn(*argsets[0]))
    walls = []
    with tempfile.TemporaryDirectory() as folder:
        with jax.profiler.trace(folder):
            for args in argsets[1:]:
                t0 = time.perf_counter()
                T.block(fn(*args))
                walls.append(time.perf_counter() - t0)
        data = jax.profiler.ProfileData.from_file(glob.glob(f"{folder}/**/*.xplane.pb", recursive=True)[0])
    lines = collections.defaultdict(list)
    for plane in data.planes:
        if plane.name.startswith("/device:"):
            for line in plane.lines:
                lines[line.name] += [(e.name, e.start_ns, e.duration_ns) for e in line.events]
        elif plane.name == "/host:CPU":  # the host's spans, under one line name per plane
            for line in plane.lines:
                lines["host " + line.name] += [(e.name, e.start_ns, e.duration_ns) for e in line.events]
    return walls, lines


def report(label, fn, argsets, top=12):
    """Prints per call: kernels, their summed device time, the modules' device span, the
    host's wall time, and the ``top`` kernels by summed time."""
    walls, lines = device_events(fn, argsets)
    calls = len(walls)
    host = collections.defaultdict(lambda: [0, 0.0])
    for name in [k for k in lines if k.startswith("host ")]:
        for event, _, duration in lines.pop(name):
            host[event][0] += 1
            host[event][1] += duration / 1e6
    modules = lines.pop("XLA Modules", [])
    kernels = [e for name, evs in lines.items() if name.startswith("Stream") or "Memcpy" in name for e in evs]
    if not kernels:  # another naming: every line but the derived ones
        kernels = [e for name, evs in lines.items() if not name.startswith("XLA") for e in evs]
    span = statistics.median(e[2] for e in modules) / 1e6 if modules else float("nan")
    total = sum(e[2] for e in kernels) / 1e6 / calls
    print(f"{label}: wall {1e3 * statistics.median(walls):.3f} ms, device span {span:.3f} ms, "
          f"{len(kernels) / calls:.0f} kernels summing to {total:.3f} ms a call (lines: "
          f"{', '.join(f'{k} {len(v)}' for k, v in lines.items())})", flush=True)
    by_name = collections.defaultdict(lambda: [0, 0.0])
    for name, _, duration in kernels:
        by_name[name][0] += 1
        by_name[name][1] += duration / 1e6
    for name, (count, ms) in sorted(by_name.items(), key=lambda kv: -kv[1][1])[:top]:
        print(f"    {ms / calls:8.4f} ms  x{count / calls:4.1f}  {name[:110]}", flush=True)
    print("  host spans a call (nested spans overlap):", flush=True)
    for name, (count, ms) in sorted(host.items(), key=lambda kv: -kv[1][1])[:top]:
        print(f"    {ms / calls:8.4f} ms  x{count / calls:5.1f}  {name[:110]}", flush=True)


def trace(sizes, calls: int = 10):
    """The donated add and a refit of each size, under the panels' variants."""
    print(jax.devices()[0].device_kind, jax.__version__, flush=True)
    for n in sizes:
        pts, nrm = contacts(n + 1)
        kw = dict(width=0.03, bias=0.03, capacity=n + 1, solver="dense")
        model = GPISP.fit(pts[:n], nrm[:n], **kw)
        obs = pack_observations(jnp.asarray(pts[n:]), jnp.asarray(nrm[n:]), None, None, None,
                                model.default_point_noise, model.default_normal_noise, model.dtype)
        args = (obs.points, obs.mask, obs.targets, obs.noise)
        fresh = lambda: T.block(jax.tree.map(jnp.copy, model))  # noqa: E731  (each donated call its own)
        variants = (("XLA panels", {}), ("panel_times", dict(PANELS_ON_GPU=True, PANEL_DIAGONALS=False)),
                    ("panel_times + diagonals", dict(PANELS_ON_GPU=True, PANEL_DIAGONALS=True)))
        variants = variants[:1] if "--first" in sys.argv else variants
        for label, values in variants:
            with settings(**values):
                report(f"n {n} rows {model.cholesky.shape[0]} blocks {model.block_inverses.shape[0]}, add in place, "
                       f"{label}", append_rows_in_place, [(fresh(), *args) for _ in range(calls + 1)])
        rows = model.cholesky.shape[0]
        for nb in (4, 16) if rows > triangular.SINGLE_BLOCK_ROWS and "--first" not in sys.argv else ():
            block = 8 * -(-rows // (8 * nb))
            other = dataclasses.replace(model, block_inverses=triangular.diagonal_inverses(model.cholesky, block))
            again = lambda other=other: T.block(jax.tree.map(jnp.copy, other))  # noqa: E731
            with settings(PANELS_ON_GPU=True, PANEL_DIAGONALS=True):
                report(f"n {n} rows {rows} blocks {other.block_inverses.shape[0]} of {block}, add in place, "
                       "panel_times + diagonals", append_rows_in_place, [(again(), *args) for _ in range(calls + 1)])
        full = GPISP.fit(pts, nrm, **kw)
        report(f"n {n + 1} refit", GPISP.refit, [(full,)] * (calls + 1))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--trace"]:
        trace([int(a) for a in sys.argv[2:] if a != "--first"] or [16, 2048])
    else:
        main()
