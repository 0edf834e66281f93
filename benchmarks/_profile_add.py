"""Profile of the pieces of GPISP.add at 2048 contacts (triangular solves, GEMM, update copy,
Cholesky), used to explain the add-vs-refit ratio on the GPU. Run: python benchmarks/_profile_add.py"""
import sys; sys.path.insert(0, "benchmarks"); sys.path.insert(0, ".")
import _timing as T
import jax, jax.numpy as jnp, numpy as np
from gpjax_isp import GPISP
from gpjax_isp import model as M
from kernels import gram
from gp_throughput import contacts
n = 2048
pts, nrm = contacts(n + 1)
mc = GPISP.fit(pts[:n], nrm[:n], width=0.03, bias=0.03, capacity=n + 1)
L = mc.cholesky
R = L.shape[0]
B = jnp.asarray(np.random.default_rng(0).normal(size=(R, 4)))
vec = B[:, 0]
f = {
 "trsm4": jax.jit(lambda L, B: jax.scipy.linalg.solve_triangular(L, B, lower=True)),
 "trsm4_T": jax.jit(lambda L, B: jax.scipy.linalg.solve_triangular(L.T, B, lower=False)),
 "trsv": jax.jit(lambda L, v: jax.scipy.linalg.solve_triangular(L, v, lower=True)),
 "gemm4": jax.jit(lambda L, B: L @ B),
 "dus": jax.jit(lambda L, B: jax.lax.dynamic_update_slice(L, B.T, (jnp.int32(R - 4), jnp.int32(0)))),
 "gram_cross": jax.jit(lambda m: gram(m.kernel, m.points, m.mask, m.points[:1], m.mask[:1])),
 "chol": jax.jit(jnp.linalg.cholesky),
}
args = {"trsm4": (L, B), "trsm4_T": (L, B), "trsv": (L, vec), "gemm4": (L, B), "dus": (L, B), "gram_cross": (mc,), "chol": (L @ L.T,)}
for k, fn in f.items():
    first, med, _ = T.time_call(fn, *args[k], repeats=10)
    print(f"{k}: {1e3*med:.3f} ms")
G = L @ L.T
for k, fn in {"inv_trsm": jax.jit(lambda L: jax.scipy.linalg.solve_triangular(L, jnp.eye(L.shape[0]), lower=True)),
              "gemm_full": jax.jit(lambda L: L @ B[:, :1] )}.items():
    first, med, _ = T.time_call(fn, L, repeats=5)
    print(f"{k}: {1e3*med:.3f} ms")
