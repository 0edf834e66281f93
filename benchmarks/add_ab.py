"""Same-process A/B of the incremental add of one 3-D contact (issue 15, item 4).

Baseline: the add as it was at git 7055900 (library triangular solves with the factor,
a select over the whole factor for the past-capacity case), kept here as
``old_append``. Against it: ``append_rows`` (the blocked solves of
:mod:`gpjax_isp.triangular`), ``append_rows_in_place`` (buffers donated) and
``GPISP.add`` (host checks included), and a refit of the same n + 1 contacts; medians
after ``block_until_ready``, compile excluded.

Run: ``python -m benchmarks.add_ab [N ...]`` (default 1024 2048); prints one line per N.
``benchmarks/results/add/add_ab_gpu.txt`` is its output on one H200.
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.gp_throughput import in_place_add_seconds
from gpjax_isp import GPISP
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


def main(argv=None):
    sizes = [int(a) for a in (sys.argv[1:] if argv is None else argv)] or (1024, 2048)
    print(jax.devices()[0].device_kind, jax.__version__, flush=True)
    for n in sizes:
        one(n)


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
    print(f"n {n} rows {mc.cholesky.shape[0]} blocks {mc.block_inverses.shape}: old add {old:.3f} ms, "
          f"blocked {blocked:.3f} ms, in place {in_place:.3f} ms, GPISP.add (host checks) {api:.3f} ms, "
          f"refit {refit:.3f} ms; speedup vs refit: old {refit / old:.1f}, blocked {refit / blocked:.1f}, "
          f"in place {refit / in_place:.1f}; alpha vs fresh fit {rel:.1e}", flush=True)


if __name__ == "__main__":
    main()
