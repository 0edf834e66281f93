"""The one line before a compile the user would wait on (:class:`compile_notice`), with
an estimate measured on this machine: each notice keeps its time in
``gpjax_isp_compile_times.json`` beside JAX's persistent compilation cache (when one is
set, :func:`gpjax_isp.runtime.enable_compilation_cache`), per backend and name. A call
during which JAX loaded a program from that cache (its ``cache_hits`` monitoring event)
keeps its time as the estimate of a cached call instead, so a compile and a load from the
cache do not overwrite each other's estimate, and the line gives both once both were
measured."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import jax

from gpjax_isp.io.files import write_json

__all__ = ["COMPILE_TIMES_FILE", "compile_notice", "noted_call"]

COMPILE_TIMES_FILE = "gpjax_isp_compile_times.json"
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
CACHED_SUFFIX = "|cached"  # key suffix of the estimate of a call served by the persistent cache


def _compile_times_path():
    folder = jax.config.jax_compilation_cache_dir
    return Path(folder) / COMPILE_TIMES_FILE if folder else None


def _read_compile_times() -> dict:
    path = _compile_times_path()
    try:
        return json.loads(path.read_text()) if path is not None else {}
    except (OSError, ValueError):
        return {}


class compile_notice:
    """Context manager around a call that compiles: first prints one line to stderr,
    ``compiling the planner (K=8, T=16), about 25 s`` (with ``, about 6 s from the
    compilation cache`` once a cached call was timed too), then times the call and keeps
    the time (beside JAX's persistent compilation cache, when one is set) as the next
    estimate for ``name`` on this backend: of a compile, or of a cached call when JAX
    loaded a program from the cache meanwhile.

    Args:
        name: what compiles, as the user knows it (``"the planner (K=8, T=16)"``).
        typical_s: the estimate when none was measured here.
        stream: where the line goes (default ``sys.stderr``).
    """

    def __init__(self, name: str, typical_s: float, stream=None):
        self.name, self.typical_s, self.stream = name, float(typical_s), stream
        self.key = f"{jax.default_backend()}:{name}"
        self.seconds = None
        self.cache_hits = 0

    def _count(self, event: str, **_):
        if event == CACHE_HIT_EVENT:
            self.cache_hits += 1

    def __enter__(self):
        times = _read_compile_times()
        line = f"compiling {self.name}, about {max(1, round(times.get(self.key, self.typical_s)))} s"
        if self.key + CACHED_SUFFIX in times:
            line += f", about {max(1, round(times[self.key + CACHED_SUFFIX]))} s from the compilation cache"
        print(line, file=self.stream or sys.stderr, flush=True)
        jax.monitoring.register_event_listener(self._count)
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, kind, value, traceback):
        self.seconds = time.perf_counter() - self._t0
        jax.monitoring.unregister_event_listener(self._count)
        path = _compile_times_path()
        if kind is None and path is not None:
            key = self.key + (CACHED_SUFFIX if self.cache_hits else "")
            try:
                write_json(path, _read_compile_times() | {key: round(self.seconds, 1)})
            except OSError:
                pass  # the estimate is a courtesy; a read-only cache folder keeps the old one
        return False


def noted_call(seen: dict, key, name: str, typical_s: float, fn, *args):
    """``fn(*args)``, finished (``block_until_ready``); the first time ``key`` is seen in
    ``seen`` (e.g. ``Robot.compiled``, keyed by the function and
    :func:`gpjax_isp.runtime.abstract_signature` of the arguments, i.e. whenever it
    compiles) inside a :class:`compile_notice`, after which ``key`` is recorded."""
    if key in seen:
        return jax.block_until_ready(fn(*args))
    with compile_notice(name, typical_s):
        out = jax.block_until_ready(fn(*args))
    seen[key] = True
    return out
