"""Same-process A/B of the incremental add of one 3-D contact (issue 15, item 4).

Baseline: the add as it was at git 7055900 (library triangular solves with the factor,
a select over the whole factor for the past-capacity case), kept here as
``old_append``. Against it: ``append_rows`` (the blocked solves of
:mod:`gpjax_isp.triangular`), ``append_rows_in_place`` (buffers donated) and
``GPISP.add`` (host checks included), and a refit of the same n + 1 contacts; medians
after ``block_until_ready``, compile excluded.

On accelerators further lines per N say how far 64 successive adds drift from a fresh
fit, repeat the A/B with the small (d + 1)-row Cholesky and solves unrolled
(``UNROLL_ROWS_ON_GPU = 8``; the library calls by default there), time the donated add
with 1, 2 and 4 diagonal blocks (1: the whole inverse; ``--blocks``: only these after the
A/B line; ``--panel-drift``: only the drift and the donated add, with XLA's panels and
with the kernel solves; ``--blocks-ab``: 8 against 4 blocks, interleaved; ``--unrolled-ab``:
the small pieces as library calls against unrolled, with either panels, interleaved),
and time the two blocked solves with their panel products
from XLA (each panel copied out of the factor, then a matrix-vector product) against
:mod:`gpjax_isp.panel_kernels` (Pallas kernels reading the panels in place),
and their tilings (``--tilings``). The add before the kernel is this script
run from the tree of an earlier commit in the same call.

``--kernels-ab``: XLA's panels against the kernel solves (:mod:`gpjax_isp.panel_kernels`),
interleaved, with the compiled add's instructions by operation.

Run: ``python -m benchmarks.add_ab [N ...] [--tilings] [--blocks] [--panel-drift] [--blocks-ab] [--unrolled-ab]
[--kernels-ab]`` (default 1024 2048); prints
lines per N. ``benchmarks/results/add/`` holds its output.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import collections
import contextlib
import dataclasses
import math
import re
import sys

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.gp_throughput import in_place_add_seconds
from gpjax_isp import GPISP, triangular
from gpjax_isp.model import append_rows
from gpjax_isp.kernels import gram
from gpjax_isp.observations import noise_diagonal, pack_observations, residual_rows


@jax.jit
def old_append(model, new_points, new_mask, new_targets, new_noise):
    """The add at git 7055900, the baseline (equal results, other solves)."""
    c, d1 = model.mask.shape
    b = new_points.shape[0]
    start, zero = model.count.astype(jnp.int32), jnp.zeros((), jnp.int32)
    fits = start + b <= c
    cross = gram(model.kernel, model.points, model.mask, new_points, new_mask)
    v = jax.scipy.linalg.solve_triangular(model.cholesky, cross, lower=True)
    noise = jnp.diag(noise_diagonal(model.kernel, new_noise, new_mask, model.jitter))
    block = gram(model.kernel, new_points, new_mask) + noise
    l22 = jnp.linalg.cholesky(block - v.T @ v)
    y2 = residual_rows(model.prior, model.bias, new_points, new_targets, new_mask)
    alpha2 = jax.scipy.linalg.cho_solve((l22, True), y2 - cross.T @ model.alpha)
    alpha1 = model.alpha - jax.scipy.linalg.solve_triangular(model.cholesky.T, v @ alpha2, lower=False)
    alpha = jax.lax.dynamic_update_slice(alpha1, alpha2, (start * d1,))
    slab = jax.lax.dynamic_update_slice(v.T, l22, (zero, start * d1))
    chol = jax.lax.dynamic_update_slice(model.cholesky, slab, (start * d1, zero))
    return dataclasses.replace(model, cholesky=jnp.where(fits, chol, model.cholesky),
                               alpha=jnp.where(fits, alpha, model.alpha), count=jnp.where(fits, start + b, start))


def med(f, *a, reps=15):
    return 1e3 * T.time_call(f, *a, repeats=reps)[1]


TILINGS = ((32, 64, 1024, 4), (16, 64, 1024, 4), (64, 64, 1024, 8), (32, 128, 4096, 4))


def main(argv=None):
    args = list(sys.argv[1:] if argv is None else argv)
    flags = ("--tilings", "--blocks", "--panel-drift", "--blocks-ab", "--unrolled-ab", "--kernels-ab")
    tilings, blocks_only, panel_drift, blocks_ab, unrolled_ab, kernels_ab = (f in args for f in flags)
    sizes = [int(a) for a in args if a not in flags] or (1024, 2048)
    print(jax.devices()[0].device_kind, jax.__version__, flush=True)
    for n in sizes:
        model, obs = one(n)
        if jax.default_backend() == "cpu":
            continue
        if kernels_ab:
            kernels_against_xla(n, model, obs)
            continue
        if blocks_ab or unrolled_ab:
            interleaved(block_variants(model) if blocks_ab else unrolled_variants(model), obs)
            continue
        if blocks_only:
            whole(model, obs)
            continue
        if panel_drift:
            with settings(PANELS_ON_GPU=False):
                drift(n)
            with settings(PANELS_ON_GPU=True):
                drift(n)
                print(f"  add in place with the kernel solves: {1e3 * in_place_add_seconds(model, obs, 9):.3f} ms",
                      flush=True)
            continue
        drift(n)
        with settings(UNROLL_ROWS_ON_GPU=8):
            one(n)
        whole(model, obs)
        panels(model, obs, tilings)


def block_inverses_of(count: int):
    """A jitted ``cholesky -> (count, B, B)`` diagonal-block inverses, B = rows / count
    rounded up to a multiple of 8 (at most the rows: one block is the whole inverse)."""
    return jax.jit(lambda c: triangular.diagonal_inverses(c, 8 * math.ceil(c.shape[-1] / count / 8)))


def with_blocks(model, count: int):
    """``model`` with ``count`` diagonal blocks instead of :func:`~gpjax_isp.triangular.block_rows`' own."""
    return dataclasses.replace(model, block_inverses=block_inverses_of(count)(model.cholesky))


def whole(model, obs, counts=(1, 2, 4)):
    """Prints the donated add with fewer, larger diagonal blocks than
    :func:`gpjax_isp.triangular.block_rows`' (``counts`` blocks; 1: the whole inverse,
    B = R), with XLA's panels and with the kernel solves, and the inverses' cost in a fit."""
    print(f"  the blocks of block_rows: computing them {med(triangular.diagonal_inverses, model.cholesky):.3f} ms",
          flush=True)
    for count in counts:
        fewer = with_blocks(model, count)
        with settings(PANELS_ON_GPU=False):
            xla = 1e3 * in_place_add_seconds(fewer, obs, 9)
        with settings(PANELS_ON_GPU=True):
            kernel = 1e3 * in_place_add_seconds(fewer, obs, 9)
        print(f"  {fewer.block_inverses.shape[0]} blocks of {fewer.block_inverses.shape[-1]} rows: add in place "
              f"{xla:.3f} ms (XLA panels), {kernel:.3f} ms (kernel solves); computing them "
              f"{med(block_inverses_of(count), model.cholesky):.3f} ms", flush=True)


def block_variants(model, counts=(8, 4)) -> dict:
    """:func:`interleaved` variants: ``count`` diagonal blocks, with XLA's panels and with the kernel solves."""
    out = {}
    for count in counts:
        m = with_blocks(model, count)
        out[f"{count} blocks, XLA panels"] = (m, {"PANELS_ON_GPU": False})
        out[f"{count} blocks, kernel solves"] = (m, {"PANELS_ON_GPU": True})
    return out


def unrolled_variants(model) -> dict:
    """:func:`interleaved` variants: the add's small (d + 1)-row Cholesky and solves as
    library calls (the GPU default) or unrolled, with either panels."""
    return {f"{small}, {panels}": (model, {**unroll, **kernel})
            for small, unroll in (("library calls", {}), ("unrolled", {"UNROLL_ROWS_ON_GPU": 8}))
            for panels, kernel in (("XLA panels", {"PANELS_ON_GPU": False}),
                                   ("kernel solves", {"PANELS_ON_GPU": True}))}


def interleaved(variants: dict, obs, rounds=3):
    """Prints the donated add's median over ``rounds`` interleaved rounds of every variant
    (a name -> (model, :func:`settings` values)), every variant measured in every round so
    a drift of the card's clocks over the process reaches all alike, and each variant's
    compiled instructions (:func:`kernel_counts`: library calls split XLA's command buffers)."""
    times = collections.defaultdict(list)
    for r in range(rounds):
        for name, (model, values) in variants.items():
            with settings(**values):
                times[name].append(in_place_add_seconds(model, obs, 9))
                if r == 0:
                    print(f"  {name}: {kernel_counts(model, obs)}", flush=True)
    for name, t in times.items():
        print(f"  {name}: donated add {1e3 * np.median(t):.3f} ms (rounds {', '.join(f'{1e3 * x:.3f}' for x in t)})",
              flush=True)


@contextlib.contextmanager
def settings(**values):
    """:mod:`gpjax_isp.triangular`'s module settings changed for a block, printed, with
    every jitted program traced again inside and after it."""
    old = {k: getattr(triangular, k) for k in values}
    print("  with", ", ".join(f"{k} = {v}" for k, v in values.items()), flush=True)
    for k, v in values.items():
        setattr(triangular, k, v)
    jax.clear_caches()
    try:
        yield
    finally:
        for k, v in old.items():
            setattr(triangular, k, v)
        jax.clear_caches()


def compiled_instructions(model, obs):
    """(kind, line) of each top-level instruction of the compiled add that launches work:
    every fusion and library call (custom call) is at least one kernel launch, which bounds
    how fast a small add can be. The whole model is donated here, so unchanged fields are
    forwarded as ``append_rows_in_place`` (which donates only what the add rewrites)
    forwards them by not returning them."""
    donated = jax.jit(lambda m, *a: append_rows(m, *a), donate_argnums=0)
    text = donated.lower(model, obs.points, obs.mask, obs.targets, obs.noise).compile().as_text()
    entry = text[text.index("\nENTRY"):]
    for line in entry[:entry.index("\n}")].splitlines()[1:]:
        found = re.search(r" = .*?\s([a-z][a-z0-9-]*)\(", line)
        if found and found.group(1) not in ("parameter", "constant", "tuple", "get-tuple-element", "bitcast"):
            yield found.group(1), line


def kernel_counts(model, obs) -> str:
    """The compiled add's top-level instructions by kind (:func:`compiled_instructions`)."""
    kinds = collections.Counter()
    for kind, line in compiled_instructions(model, obs):
        target = re.search(r'custom_call_target="([^"]+)"', line)
        kinds[kind + (f" {target.group(1)}" if target else "")] += 1
    return ", ".join(f"{k} {v}" for k, v in kinds.most_common())


def kernels_against_xla(n, model, obs, rounds=5):
    """``--kernels-ab``: the donated add with XLA's panels against the kernel solves of
    :mod:`gpjax_isp.panel_kernels` (two kernels a block), and the latter with the (d + 1)-row
    Cholesky and solves unrolled, interleaved over ``rounds``; the first two's drift from a
    fresh fit and compiled instructions by operation (the A/B line before it has the refit
    of the same process)."""
    variants = {"XLA panels": (model, {"PANELS_ON_GPU": False}), "kernel solves": (model, {"PANELS_ON_GPU": True}),
                "kernel solves, small pieces unrolled": (model, {"PANELS_ON_GPU": True, "UNROLL_ROWS_ON_GPU": 8})}
    for name, (_, values) in list(variants.items())[:2]:
        with settings(**values):
            drift(n)
            print(f"  {name}, compiled add by operation:\n{thunk_sources(model, obs)}", flush=True)
    interleaved(variants, obs, rounds)


def thunk_sources(model, obs) -> str:
    """The compiled add's top-level instructions (:func:`compiled_instructions`), counted by
    kind and by the operation that made them (its JAX name path)."""
    found = collections.Counter()
    for kind, line in compiled_instructions(model, obs):
        where = re.search(r'op_name="([^"]*)"', line)  # the compiled text keeps op names, not source lines
        found[kind, "/".join(where.group(1).split("/")[2:]) if where else "?"] += 1
    return "\n".join(f"    {v:3d} {k} {p}" for (k, p), v in sorted(found.items(), key=lambda kv: -kv[1]))


def drift(n, adds=64):
    """Prints how far ``adds`` (at most n / 2) successive one-contact adds (the default
    inverses) leave the weights, the factor and the stored inverses from a fresh fit."""
    adds = min(adds, n // 2)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    kw = dict(width=0.02, bias=0.02, point_noise=1e-6, normal_noise=1e-2, capacity=n, solver="dense")
    model = GPISP.fit(u[:n - adds] * 0.05, u[:n - adds], **kw)
    for i in range(n - adds, n):
        obs = pack_observations(jnp.asarray(u[i:i + 1] * 0.05), jnp.asarray(u[i:i + 1]), None, 1e-6, 1e-2,
                                model.default_point_noise, model.default_normal_noise, model.dtype)
        model = append_rows(model, obs.points, obs.mask, obs.targets, obs.noise)
    full = GPISP.fit(u * 0.05, u, **kw)
    rel = lambda a, b: float(jnp.max(abs(a - b)) / jnp.max(abs(b)))  # noqa: E731
    print(f"  {adds} adds to {n} contacts, blocks {model.block_inverses.shape}, relative to a fresh fit: "
          f"alpha {rel(model.alpha, full.alpha):.1e}, factor {rel(model.cholesky, full.cholesky):.1e}, "
          f"inverses {rel(model.block_inverses, full.block_inverses):.1e}", flush=True)


def panels(model, obs, tilings: bool):
    """Prints the solves with XLA's panels against the kernel solves', the add with
    the kernel solves (:data:`gpjax_isp.triangular.PANELS_ON_GPU` set for it) and
    (``tilings``) the two solves under each of :data:`TILINGS`."""
    chol, inv = model.cholesky, model.block_inverses
    rhs = jnp.asarray(np.random.default_rng(1).normal(size=(chol.shape[0], 4)))
    times = {}
    for name, fn in (("lower", triangular.solve_lower), ("upper", triangular.solve_lower_transposed)):
        for use in (False, True):
            times[name, use] = med(jax.jit(lambda c, i, r, fn=fn, use=use: fn(c, i, r, panels=use)), chol, inv, rhs)
    ref = jax.scipy.linalg.solve_triangular(chol, rhs, lower=True)
    err = float(jnp.max(abs(triangular.solve_lower(chol, inv, rhs) - ref)) / jnp.max(abs(ref)))
    with settings(PANELS_ON_GPU=True):  # the add itself with the kernel's panels
        blocked = med(append_rows, model, obs.points, obs.mask, obs.targets, obs.noise)
        in_place = 1e3 * in_place_add_seconds(model, obs, 9)
    with settings(PANELS_ON_GPU=True, UNROLL_ROWS_ON_GPU=8):
        print(f"  add with the kernel solves, in place, small blocks unrolled: "
              f"{1e3 * in_place_add_seconds(model, obs, 9):.3f} ms", flush=True)
    print(f"  solves, XLA panels -> kernel solves: L {times['lower', False]:.3f} -> {times['lower', True]:.3f} ms, "
          f"L^T {times['upper', False]:.3f} -> {times['upper', True]:.3f} ms (relative error {err:.1e}); "
          f"add with the kernel solves {blocked:.3f} ms, in place {in_place:.3f} ms", flush=True)
    if not tilings:
        return
    for tiling in TILINGS:
        both = jax.jit(lambda c, i, r, t=tiling: triangular.solve_lower_transposed(
            c, i, triangular.solve_lower(c, i, r, panels=True, tiling=t), panels=True, tiling=t))
        print(f"  tiling {tiling}: both solves {med(both, chol, inv, rhs):.3f} ms", flush=True)


def one(n):
    """Prints the A/B line for a model of n contacts (capacity n + 1) and one more."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(n + 1, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    kw = dict(width=0.02, bias=0.02, point_noise=1e-6, normal_noise=1e-2, capacity=n + 1, solver="dense")
    mc = GPISP.fit(u[:n] * 0.05, u[:n], **kw)
    full = GPISP.fit(u * 0.05, u, **kw)
    obs = pack_observations(jnp.asarray(u[n:] * 0.05), jnp.asarray(u[n:]), None, 1e-6, 1e-2,
                            mc.default_point_noise, mc.default_normal_noise, mc.dtype)
    a = (obs.points, obs.mask, obs.targets, obs.noise)
    new = append_rows(mc, *a)
    rel = float(jnp.max(abs(new.alpha - full.alpha)) / jnp.max(abs(full.alpha)))
    old, blocked, refit = med(old_append, mc, *a), med(append_rows, mc, *a), med(GPISP.refit, full, reps=7)
    in_place = 1e3 * in_place_add_seconds(mc, obs, 9)
    api = med(lambda m: m.add(u[n:] * 0.05, u[n:], point_noise=1e-6, normal_noise=1e-2), mc)
    print(f"  compiled add, top-level instructions: {kernel_counts(mc, obs)}", flush=True)
    print(f"n {n} rows {mc.cholesky.shape[0]} blocks {mc.block_inverses.shape}: old add {old:.3f} ms, "
          f"blocked {blocked:.3f} ms, in place {in_place:.3f} ms, GPISP.add (host checks) {api:.3f} ms, "
          f"refit {refit:.3f} ms; speedup vs refit: old {refit / old:.1f}, blocked {refit / blocked:.1f}, "
          f"in place {refit / in_place:.1f}; alpha vs fresh fit {rel:.1e}", flush=True)
    return mc, obs


if __name__ == "__main__":
    main()
