"""Posterior variance (and its gradient) of 2000 queries at 2048 contacts: the solves with the
factor as solve_triangular(L, lower=True) / (L.T, lower=False), the form before, against
triangular.library_solve (both solves with L^T), in one process."""
from benchmarks import common as T  # noqa: F401  (x64)
import sys, time
import jax, jax.numpy as jnp, numpy as np
from gpjax_isp import GPISP, posterior, triangular
n = int(sys.argv[1]) if len(sys.argv) > 1 else 2048
u = np.random.default_rng(0).normal(size=(n, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
m = T.block(GPISP.fit(u * 0.05, u, width=0.03, bias=0.03, solver="dense"))
x = jnp.asarray(np.random.default_rng(2).normal(size=(2000, 3)) * 0.06)
new = posterior.library_solve
def old(c, r, transposed=False):
    return (jax.scipy.linalg.solve_triangular(c.T, r, lower=False) if transposed
            else jax.scipy.linalg.solve_triangular(c, r, lower=True))
res = {}
for rnd in range(3):
    for name, fn in (("before", old), ("library_solve", new)):
        posterior.library_solve = fn
        jax.clear_caches()
        f = jax.jit(posterior.variance_and_gradient)
        T.block(f(m, x)); ts = []
        for _ in range(7):
            t0 = time.perf_counter(); out = T.block(f(m, x)); ts.append(time.perf_counter() - t0)
        res.setdefault(name, []).append(1e3 * np.median(ts)); res[name + " out"] = out
posterior.library_solve = new
d = float(jnp.max(abs(res["before out"][0] - res["library_solve out"][0])))
print(f"{jax.devices()[0].device_kind}: variance+gradient of 2000 queries at {n} contacts: "
      + ", ".join(f"{k} {np.median(v):.3f} ms (rounds {', '.join(f'{t:.2f}' for t in v)})" for k, v in res.items()
                  if not k.endswith("out")) + f"; max |difference| {d:.1e}", flush=True)
