"""Same-process A/B (issue 15, item 4) of the donated add (append_rows_in_place) at N contacts: the tree at
7456655 (model.py and triangular.py loaded from .gpu/*_head2.py) against this one (the
inverses' new rows from L^-T V, one batched small solve), and this one with the small
(d + 1)-row Cholesky unrolled (its solves stay library calls)."""
from benchmarks import common as T  # noqa: F401  (x64)
import collections, dataclasses, importlib.util, re, sys, time
import jax, jax.numpy as jnp, numpy as np
from benchmarks import add_ab
from gpjax_isp import model as M, triangular as new


def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec); sys.modules[name] = mod; spec.loader.exec_module(mod)
    return mod


head_tri = load("head_triangular", ".gpu/tri_head2.py")
head_model = load("head_model", ".gpu/model_head2.py")
head_model.triangular = head_tri
n = int(sys.argv[1]) if len(sys.argv) > 1 else 2048
rounds = int(sys.argv[2]) if len(sys.argv) > 2 and not sys.argv[2].startswith("-") else 5
model, obs = add_ab.one(n)
args = (obs.points, obs.mask, obs.targets, obs.noise)
plain_chol, plain_solve = new.small_cholesky, new.small_solve
unrolled_chol = lambda m, unroll=None: plain_chol(m, unroll=8)  # noqa: E731
unrolled_solve = lambda f, r, transposed=False, unroll=None: plain_solve(f, r, transposed=transposed, unroll=8)  # noqa
VARIANTS = {  # name: (module of the add, module whose attributes to set, attributes)
    "before (7456655)": (head_model, head_tri, {}),
    "now": (M, new, {}),
    "now, small Cholesky unrolled": (M, new, dict(small_cholesky=unrolled_chol)),
    "now, small solves unrolled": (M, new, dict(small_solve=unrolled_solve)),
    "now, small pieces unrolled": (M, new, dict(small_cholesky=unrolled_chol, small_solve=unrolled_solve)),
}


def compile_variant(name):
    mod, target, flags = VARIANTS[name]
    saved = {k: getattr(target, k) for k in flags}
    for k, v in flags.items(): setattr(target, k, v)
    jax.clear_caches()
    fresh = jax.tree.map(jnp.copy, model)
    rest = dataclasses.replace(fresh, **dict.fromkeys(mod.DONATED))
    t0 = time.perf_counter()
    exe = mod._append_donated.lower(rest, tuple(getattr(fresh, k) for k in mod.DONATED), *args).compile()
    compile_s = time.perf_counter() - t0
    for k, v in saved.items(): setattr(target, k, v)
    run = lambda m: dataclasses.replace(m, **dict(zip(mod.APPENDED, exe(
        dataclasses.replace(m, **dict.fromkeys(mod.DONATED)), tuple(getattr(m, k) for k in mod.DONATED), *args))))
    text = exe.as_text()
    entry = text[text.index("\nENTRY"):]; entry = entry[:entry.index("\n}")]
    kinds, copies = collections.Counter(), []
    for line in entry.splitlines()[1:]:
        f = re.search(r" = (\S+) ([a-z][a-z0-9-]*)\((.*)", line)
        if f and f.group(2) not in ("parameter", "constant", "tuple", "get-tuple-element", "bitcast"):
            kind = f.group(2)
            if kind == "custom-call":
                tgt = re.search(r'custom_call_target="([^"]+)"', line)
                kind = f"custom-call {tgt.group(1) if tgt else '?'}"
            kinds[kind] += 1
            if f.group(2) == "copy": copies.append(f.group(1))
    print(f"{name}: compile {compile_s:.1f} s; {sum(kinds.values())} instructions {dict(kinds)}; copies {copies}",
          flush=True)
    return run


compiled = {name: compile_variant(name) for name in VARIANTS}
times, outs = collections.defaultdict(list), {}
for rnd in range(rounds):
    for name, run in compiled.items():
        ts = []
        for _ in range(10):
            fresh = T.block(jax.tree.map(jnp.copy, model))
            t0 = time.perf_counter(); out = T.block(run(fresh)); ts.append(time.perf_counter() - t0)
        outs[name] = out
        times[name].append(np.median(ts[1:]))
fresh_fit = T.block(jax.tree.map(jnp.copy, model))
refit_s = []
for _ in range(7):
    t0 = time.perf_counter(); T.block(outs["now"].refit()); refit_s.append(time.perf_counter() - t0)
refit = np.median(refit_s[1:])
ref = outs["before (7456655)"]
full = outs["now"].refit()
rel = lambda a, b: float(jnp.max(abs(a - b)) / jnp.max(abs(b)))
print(f"{jax.devices()[0].device_kind}, jax {jax.__version__}, {n} contacts, rows {model.cholesky.shape[0]}, "
      f"blocks {model.block_inverses.shape}; refit {1e3 * refit:.3f} ms", flush=True)
for name, t in times.items():
    o = outs[name]
    m = 1e3 * np.median(t)
    print(f"{name}: donated add {m:.3f} ms (rounds {', '.join(f'{1e3 * x:.3f}' for x in t)}), refit/add "
          f"{1e3 * refit / m:.1f}x; vs before alpha {rel(o.alpha, ref.alpha):.1e}, inverses "
          f"{rel(o.block_inverses, ref.block_inverses):.1e}; vs refit alpha {rel(o.alpha, full.alpha):.1e}, "
          f"inverses {rel(o.block_inverses, full.block_inverses):.1e}", flush=True)

if "--trace" in sys.argv:
    from benchmarks.profile_add import device_events, per_call
    for name in compiled:
        argsets = [(T.block(jax.tree.map(jnp.copy, model)),) for _ in range(11)]
        walls, device, host = device_events(compiled[name], argsets)
        calls = len(walls)
        print(f"{name} traced: wall {1e3 * np.median(walls):.3f} ms, {len(device) / calls:.0f} kernels summing to "
              f"{sum(d for _, d in device) / 1e6 / calls:.3f} ms a call", flush=True)
        for kname, ms, count in per_call(device, calls, 30):
            print(f"    {ms:8.4f} ms  x{count:4.1f}  {kname[:100]}", flush=True)
