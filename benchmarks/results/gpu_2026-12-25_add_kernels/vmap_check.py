"""Device check: the add vmapped over 3 models (1024 contacts each, 4 blocks) through the
kernel solves equals the XLA panels' add, and a 2-D model's add too."""
from benchmarks import common as T  # noqa: F401  (x64)
import jax, jax.numpy as jnp, numpy as np
from gpjax_isp import GPISP, triangular
from gpjax_isp.model import append_rows
from gpjax_isp.observations import pack_observations

def models(n, dim, seeds):
    out, obs = [], []
    for s in seeds:
        u = np.random.default_rng(s).normal(size=(n + 1, dim)); u /= np.linalg.norm(u, axis=1, keepdims=True)
        m = GPISP.fit(u[:n] * 0.05, u[:n], width=0.02, bias=0.02, capacity=n + 1, solver="dense")
        out.append(m)
        obs.append(pack_observations(jnp.asarray(u[n:] * 0.05), jnp.asarray(u[n:]), None, 1e-6, 1e-2,
                                     m.default_point_noise, m.default_normal_noise, m.dtype))
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)
    return stack(out), stack(obs)

for n, dim in ((1024, 3), (2000, 2)):
    m, o = models(n, dim, (1, 2, 3))
    res = {}
    for flag in (False, True):
        triangular.PANELS_ON_GPU = flag
        jax.clear_caches()
        f = jax.jit(jax.vmap(append_rows))
        res[flag] = f(m, o.points, o.mask, o.targets, o.noise)
    rel = lambda a, b: float(jnp.max(abs(a - b)) / jnp.max(abs(b)))
    print(f"vmap x3, n {n}, dim {dim}, blocks {m.block_inverses.shape}: kernels vs XLA alpha {rel(res[True].alpha, res[False].alpha):.1e}, "
          f"inverses {rel(res[True].block_inverses, res[False].block_inverses):.1e}, ok {bool(jnp.all(res[True].ok))}", flush=True)
triangular.PANELS_ON_GPU = False
