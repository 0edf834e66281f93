"""Profile of the pieces of ``GPISP.add`` at 2048 contacts (triangular solves, GEMM, update
copy, Cholesky), used to explain the add-vs-refit ratio on the GPU.

Run: ``python -m benchmarks.profile_add`` (prints medians in ms; writes nothing).
"""

from benchmarks import common as T  # noqa: I001  (configures JAX first)

import functools

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from benchmarks.gp_throughput import contacts
from gpjax_isp import GPISP, triangular
from gpjax_isp.kernels import gram


def main(argv=None, n: int = 2048):
    pts, nrm = contacts(n + 1)
    model = GPISP.fit(pts[:n], nrm[:n], width=0.03, bias=0.03, capacity=n + 1)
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


if __name__ == "__main__":
    main()
