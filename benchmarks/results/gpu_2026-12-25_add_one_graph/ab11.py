"""Issue 15 item 4 (ab11) on an H100: the donated add at 2048 contacts, chained and on fresh copies, this tree against
the one at 7456655 (.gpu/*_head2.py) interleaved over rounds in one process, and traces of the chain."""
from benchmarks import common as T  # noqa: F401  (x64)
import collections, dataclasses, importlib.util, os, sys, time
import jax, jax.numpy as jnp, numpy as np
from gpjax_isp import GPISP, model as M, triangular as new
from gpjax_isp.observations import pack_observations


def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec); sys.modules[name] = mod; spec.loader.exec_module(mod)
    return mod


tri2 = load("tri_7456655", ".gpu/tri_head2.py")
model2 = load("model_7456655", ".gpu/model_head2.py")
model2.triangular = tri2
n, spare = int(os.environ.get("AB_N", 2048)), 64
out_dir = os.environ.get("OUT", "/tmp") + "/r"
rng = np.random.default_rng(0)
u = rng.normal(size=(n + spare, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
kw = dict(width=0.02, bias=0.02, point_noise=1e-6, normal_noise=1e-2, capacity=n + spare, solver="dense")
base = T.block(GPISP.fit(u[:n] * 0.05, u[:n], **kw))
obs = [pack_observations(jnp.asarray(u[i:i + 1] * 0.05), jnp.asarray(u[i:i + 1]), None, 1e-6, 1e-2,
                         base.default_point_noise, base.default_normal_noise, base.dtype) for i in range(n, n + spare)]
VARIANTS = {"before (7456655)": (model2, {}), "this tree (f72f191)": (M, {}),
            "this tree, library small pieces": (M, dict(SMALL_KERNEL_ON_GPU=False))}


def compile_variant(name):
    mod, flags = VARIANTS[name]
    saved = {k: getattr(new, k) for k in flags}
    for k, v in flags.items(): setattr(new, k, v)
    jax.clear_caches()
    rest = dataclasses.replace(base, **dict.fromkeys(mod.DONATED))
    o = obs[0]
    t0 = time.perf_counter()
    exe = mod._append_donated.lower(rest, tuple(getattr(base, k) for k in mod.DONATED), o.points, o.mask, o.targets,
                                    o.noise).compile()
    compile_s = time.perf_counter() - t0
    for k, v in saved.items(): setattr(new, k, v)
    text = exe.as_text()
    print(f"{name}: compile {compile_s:.1f} s, custom-calls {text.count('custom-call(')}, "
          f"triangular-solves {text.count('triangular-solve(')}, command buffers {text.count('command_buffer')}",
          flush=True)

    def add(m, o):
        changed = exe(dataclasses.replace(m, **dict.fromkeys(mod.DONATED)), tuple(getattr(m, k) for k in mod.DONATED),
                      o.points, o.mask, o.targets, o.noise)
        return dataclasses.replace(m, **dict(zip(mod.APPENDED, changed)))
    return add


adds = {name: compile_variant(name) for name in VARIANTS}
chain_t, fresh_t, last = collections.defaultdict(list), collections.defaultdict(list), {}
for rnd in range(7):
    for name, add in adds.items():
        m = T.block(jax.tree.map(jnp.copy, base))
        ts = []
        for o in obs[:12]:
            t0 = time.perf_counter(); m = T.block(add(m, o)); ts.append(time.perf_counter() - t0)
        chain_t[name].append(np.median(ts[1:]))
        last[name] = m
        ts = []
        for _ in range(6):
            m = T.block(jax.tree.map(jnp.copy, base))
            t0 = time.perf_counter(); T.block(add(m, obs[0])); ts.append(time.perf_counter() - t0)
        fresh_t[name].append(np.median(ts[1:]))
refit_s = []
for _ in range(7):
    t0 = time.perf_counter(); T.block(base.refit()); refit_s.append(time.perf_counter() - t0)
refit = np.median(refit_s[1:])
full = GPISP.fit(u[:n + 12] * 0.05, u[:n + 12], **kw)
rel = lambda a, b: float(jnp.max(abs(a - b)) / jnp.max(abs(b)))  # noqa: E731
print(f"[ab11] {jax.devices()[0].device_kind}, jax {jax.__version__}, {n} contacts, capacity {n + spare} "
      f"({base.cholesky.shape[0]} rows, blocks {base.block_inverses.shape}); refit {1e3 * refit:.3f} ms", flush=True)
for name in adds:
    c, f = 1e3 * np.median(chain_t[name]), 1e3 * np.median(fresh_t[name])
    print(f"[ab11] {name}: chained add {c:.3f} ms (rounds {', '.join(f'{1e3 * x:.3f}' for x in chain_t[name])}), "
          f"refit/add {1e3 * refit / c:.1f}x; on a fresh copy {f:.3f} ms (rounds "
          f"{', '.join(f'{1e3 * x:.3f}' for x in fresh_t[name])}); 12 adds vs a fresh fit: alpha "
          f"{rel(last[name].alpha, full.alpha):.1e}, inverses {rel(last[name].block_inverses, full.block_inverses):.1e}",
          flush=True)

from benchmarks.profile_add import device_events, per_call
for name in ("before (7456655)", "this tree (f72f191)"):
    state = [T.block(jax.tree.map(jnp.copy, base))]
    step = iter(obs[:12])
    fn = lambda _: state.__setitem__(0, adds[name](state[0], next(step))) or state[0]  # noqa: E731
    walls, device, host = device_events(fn, [(None,)] * 11)
    calls = len(walls)
    print(f"[ab11] {name} chained, traced: wall {1e3 * np.median(walls):.3f} ms, {len(device) / calls:.0f} "
          f"device events summing to {sum(d for _, d in device) / 1e6 / calls:.3f} ms a call", flush=True)
    for kname, ms, count in per_call(device, calls, 14):
        print(f"    device {ms:8.4f} ms  x{count:4.1f}  {kname[:90]}", flush=True)
    host = [(k, d) for k, d in host if not k.startswith("$") and "profiler" not in k]
    for kname, ms, count in per_call(host, calls, 30):
        print(f"    host   {ms:8.4f} ms  x{count:4.1f}  {kname[:90]}", flush=True)
