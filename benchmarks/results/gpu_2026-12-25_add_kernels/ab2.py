"""Same-process A/B of the donated add at 2048 contacts: the tree before (15670c6, loaded
from /tmp/head) against this one, with the refresh of either, and diagonal tilings."""
from benchmarks import common as T  # noqa: F401  (x64)
import collections, dataclasses, importlib.util, re, sys, time
import jax, jax.numpy as jnp, numpy as np
from benchmarks import add_ab
from gpjax_isp import model as M, triangular as new

spec = importlib.util.spec_from_file_location("head_triangular", "/tmp/head/gpjax_isp/triangular.py")
head = importlib.util.module_from_spec(spec); spec.loader.exec_module(head)
n = int(sys.argv[1]) if len(sys.argv) > 1 else 2048
model, obs = add_ab.one(n)
args = (obs.points, obs.mask, obs.targets, obs.noise)
new_refresh = new.refresh_inverses
VARIANTS = {
    "before: XLA panels": (head, dict(PANELS_ON_GPU=False), None, None),
    "before: panel_times": (head, dict(PANELS_ON_GPU=True), None, None),
    "XLA panels, new refresh": (new, dict(PANELS_ON_GPU=False), new_refresh, None),
    "kernels, new refresh": (new, dict(PANELS_ON_GPU=True), new_refresh, None),
    "kernels, old refresh": (new, dict(PANELS_ON_GPU=True), head.refresh_inverses, None),
    "kernels, old refresh, diag 16x128": (new, dict(PANELS_ON_GPU=True), head.refresh_inverses, (16, 128, 1024, 4)),
    "kernels, old refresh, diag 32x128": (new, dict(PANELS_ON_GPU=True), head.refresh_inverses, (32, 128, 1024, 4)),
    "kernels, old refresh, diag 16x64": (new, dict(PANELS_ON_GPU=True), head.refresh_inverses, (16, 64, 1024, 4)),
}
compiled, outs = {}, {}
rest = dataclasses.replace(model, cholesky=None, block_inverses=None)
for name, (mod, flags, refresh, diag) in VARIANTS.items():
    saved = (M.triangular, {k: getattr(mod, k) for k in flags}, new.refresh_inverses, new.DIAGONAL_TILING)
    M.triangular = mod
    for k, v in flags.items(): setattr(mod, k, v)
    if refresh is not None: new.refresh_inverses = refresh
    if diag is not None: new.DIAGONAL_TILING = diag
    fn = jax.jit(lambda r, c, i, *a: M._append_arrays(dataclasses.replace(r, cholesky=c, block_inverses=i), *a),
                 donate_argnums=(1, 2))
    t0 = time.perf_counter()
    compiled[name] = fn.lower(rest, model.cholesky, model.block_inverses, *args).compile()
    text = compiled[name].as_text()
    entry = text[text.index("\nENTRY"):]; entry = entry[:entry.index("\n}")]
    kinds = collections.Counter()
    copies = []
    for line in entry.splitlines()[1:]:
        f = re.search(r" = (\S+) ([a-z][a-z0-9-]*)\(", line)
        if f and f.group(2) not in ("parameter", "constant", "tuple", "get-tuple-element", "bitcast"):
            kinds[f.group(2)] += 1
            if f.group(2) == "copy": copies.append(f.group(1))
    print(f"{name}: compile {time.perf_counter() - t0:.1f} s; {sum(kinds.values())} instructions {dict(kinds)}; copies {copies}", flush=True)
    M.triangular = saved[0]
    for k, v in saved[1].items(): setattr(mod, k, v)
    new.refresh_inverses, new.DIAGONAL_TILING = saved[2], saved[3]

def once(name):
    fresh = T.block(jax.tree.map(jnp.copy, model))
    r = dataclasses.replace(fresh, cholesky=None, block_inverses=None)
    t0 = time.perf_counter()
    out = T.block(compiled[name](r, fresh.cholesky, fresh.block_inverses, *args))
    return time.perf_counter() - t0, out

times = collections.defaultdict(list)
for rnd in range(5):
    for name in VARIANTS:
        ts = []
        for k in range(10):
            t, out = once(name)
            ts.append(t)
        outs[name] = out
        times[name].append(np.median(ts[1:]))
ref = outs["before: XLA panels"]
rel = lambda a, b: float(jnp.max(abs(a - b)) / jnp.max(abs(b)))
for name, t in times.items():
    o = outs[name]
    print(f"{name}: donated add {1e3 * np.median(t):.3f} ms (rounds {', '.join(f'{1e3 * x:.3f}' for x in t)}); "
          f"vs before alpha {rel(o.alpha, ref.alpha):.1e}, inverses {rel(o.block_inverses, ref.block_inverses):.1e}", flush=True)

if "--trace" in sys.argv:
    from benchmarks.profile_add import device_events, per_call
    for name in ("before: panel_times", "kernels, old refresh", "kernels, new refresh"):
        argsets = []
        for _ in range(11):
            fresh = T.block(jax.tree.map(jnp.copy, model))
            argsets.append((dataclasses.replace(fresh, cholesky=None, block_inverses=None), fresh.cholesky,
                            fresh.block_inverses, *args))
        walls, device, host = device_events(compiled[name], argsets)
        calls = len(walls)
        print(f"{name} traced: wall {1e3 * np.median(walls):.3f} ms, {len(device) / calls:.0f} kernels summing to "
              f"{sum(d for _, d in device) / 1e6 / calls:.3f} ms a call", flush=True)
        for kname, ms, count in per_call(device, calls, 40):
            print(f"    {ms:8.4f} ms  x{count:4.1f}  {kname[:100]}", flush=True)
