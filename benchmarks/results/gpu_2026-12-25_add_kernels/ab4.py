"""Same-process A/B of the donated add (append_rows_in_place) at 2048 contacts: the tree
before (15670c6: model.py and triangular.py loaded from .gpu/) against this one."""
from benchmarks import common as T  # noqa: F401  (x64)
import collections, importlib.util, re, sys, time
import jax, jax.numpy as jnp, numpy as np
from benchmarks import add_ab
from gpjax_isp import model as M, triangular as new


def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec); sys.modules[name] = mod; spec.loader.exec_module(mod)
    return mod


head_tri = load("head_triangular", ".gpu/tri_head.py")
head_model = load("head_model", ".gpu/model_head.py")
head_model.triangular = head_tri
n = int(sys.argv[1]) if len(sys.argv) > 1 else 2048
model, obs = add_ab.one(n)
args = (obs.points, obs.mask, obs.targets, obs.noise)
import functools, inspect
source = inspect.getsource(new.refresh_inverses)
assert "jnp.matmul(c, old, precision=HIGHEST)" in source
namespace = dict(vars(new))
exec(source.replace("jnp.matmul(c, old, precision=HIGHEST)", "jnp.sum(c[:, :, None] * old[None], axis=1)"), namespace)
reduce_refresh = namespace["refresh_inverses"]
VARIANTS = {  # name: (function, module whose flags to set, flags)
    "before, XLA panels": (head_model.append_rows_in_place, head_tri, dict(PANELS_ON_GPU=False)),
    "before, panel_times": (head_model.append_rows_in_place, head_tri, dict(PANELS_ON_GPU=True)),
    "now, XLA panels": (M.append_rows_in_place, new, dict(PANELS_ON_GPU=False)),
    "now, kernel solves": (M.append_rows_in_place, new, dict(PANELS_ON_GPU=True)),
    "now, kernel solves, refresh as a reduction": (M.append_rows_in_place, new, dict(PANELS_ON_GPU=True,
                                                                                      refresh_inverses=reduce_refresh)),
    "now, kernel solves, refresh as a reduction, split 2048": (
        M.append_rows_in_place, new, dict(
            PANELS_ON_GPU=True, refresh_inverses=reduce_refresh,
            solve_lower=functools.partial(new.solve_lower, tiling=(32, 64, 2048, 4)),
            solve_lower_transposed=functools.partial(new.solve_lower_transposed, tiling=(32, 64, 2048, 4)))),
}


def call(name):
    fn, mod, flags = VARIANTS[name]
    saved = {k: getattr(mod, k) for k in flags}
    for k, v in flags.items(): setattr(mod, k, v)
    fresh = T.block(jax.tree.map(jnp.copy, model))
    t0 = time.perf_counter()
    out = T.block(fn(fresh, *args))
    dt = time.perf_counter() - t0
    for k, v in saved.items(): setattr(mod, k, v)
    return dt, out


# each variant compiles once: the flags are read while tracing, and each variant's jit is traced once per
# flag setting only if the caches are cleared in between, so trace each under its own flags in turn
compiled = {}
for name in VARIANTS:
    jax.clear_caches()
    fn, mod, flags = VARIANTS[name]
    t0 = time.perf_counter(); call(name); compile_s = time.perf_counter() - t0
    # a private executable per variant: keep it by wrapping the now-cached jit in a compiled AOT object
    target = head_model._append_donated if fn is head_model.append_rows_in_place else M._append_donated
    saved = {k: getattr(mod, k) for k in flags}
    for k, v in flags.items(): setattr(mod, k, v)
    fresh = jax.tree.map(jnp.copy, model)
    if fn is head_model.append_rows_in_place:
        import dataclasses
        rest = dataclasses.replace(fresh, cholesky=None, block_inverses=None)
        exe = target.lower(rest, fresh.cholesky, fresh.block_inverses, *args).compile()
        run = lambda m, exe=exe: exe(dataclasses.replace(m, cholesky=None, block_inverses=None), m.cholesky,
                                     m.block_inverses, *args)
    else:
        import dataclasses
        rest = dataclasses.replace(fresh, **dict.fromkeys(M.DONATED))
        exe = target.lower(rest, tuple(getattr(fresh, k) for k in M.DONATED), *args).compile()
        run = lambda m, exe=exe: dataclasses.replace(m, **dict(zip(M.APPENDED, exe(
            dataclasses.replace(m, **dict.fromkeys(M.DONATED)), tuple(getattr(m, k) for k in M.DONATED), *args))))
    for k, v in saved.items(): setattr(mod, k, v)
    text = exe.as_text()
    entry = text[text.index("\nENTRY"):]; entry = entry[:entry.index("\n}")]
    kinds, copies = collections.Counter(), []
    for line in entry.splitlines()[1:]:
        f = re.search(r" = (\S+) ([a-z][a-z0-9-]*)\(", line)
        if f and f.group(2) not in ("parameter", "constant", "tuple", "get-tuple-element", "bitcast"):
            kinds[f.group(2)] += 1
            if f.group(2) == "copy": copies.append(f.group(1))
    compiled[name] = run
    print(f"{name}: first call {compile_s:.1f} s; {sum(kinds.values())} instructions {dict(kinds)}; copies {copies}",
          flush=True)

times, outs = collections.defaultdict(list), {}
for rnd in range(5):
    for name, run in compiled.items():
        ts = []
        for _ in range(10):
            fresh = T.block(jax.tree.map(jnp.copy, model))
            t0 = time.perf_counter(); out = T.block(run(fresh)); ts.append(time.perf_counter() - t0)
        outs[name] = out
        times[name].append(np.median(ts[1:]))
ref = outs["before, XLA panels"]
rel = lambda a, b: float(jnp.max(abs(a - b)) / jnp.max(abs(b)))
for name, t in times.items():
    o = outs[name]
    print(f"{name}: donated add {1e3 * np.median(t):.3f} ms (rounds {', '.join(f'{1e3 * x:.3f}' for x in t)}); "
          f"vs before alpha {rel(o.alpha, ref.alpha):.1e}, inverses {rel(o.block_inverses, ref.block_inverses):.1e}, "
          f"points {rel(o.points, ref.points):.0e}, count {int(o.count)}", flush=True)

if "--trace" in sys.argv:
    from benchmarks.profile_add import device_events, per_call
    for name in ("now, kernel solves", "now, kernel solves, refresh as a reduction"):
        argsets = [(T.block(jax.tree.map(jnp.copy, model)),) for _ in range(11)]
        walls, device, host = device_events(compiled[name], argsets)
        calls = len(walls)
        print(f"{name} traced: wall {1e3 * np.median(walls):.3f} ms, {len(device) / calls:.0f} kernels summing to "
              f"{sum(d for _, d in device) / 1e6 / calls:.3f} ms a call", flush=True)
        for kname, ms, count in per_call(device, calls, 25):
            print(f"    {ms:8.4f} ms  x{count:4.1f}  {kname[:100]}", flush=True)
