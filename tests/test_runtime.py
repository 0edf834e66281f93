"""The entry-point helper: the compilation cache folder rules and the helper that turns
the cache on (the test process's own cache setting is restored afterwards)."""

from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from gpjax_isp import runtime
from gpjax_isp.io.compile_times import CACHE_HIT_EVENT, COMPILE_TIMES_FILE, compile_notice


def test_cache_directory_rules(monkeypatch, tmp_path):
    monkeypatch.delenv("GPJAX_ISP_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert runtime.cache_directory() == tmp_path / "xdg" / "gpjax_isp"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert runtime.cache_directory() == Path.home() / ".cache" / "gpjax_isp"
    monkeypatch.setenv("GPJAX_ISP_CACHE", str(tmp_path / "mine"))
    assert runtime.cache_directory() == tmp_path / "mine"
    monkeypatch.setenv("GPJAX_ISP_CACHE", "")
    assert runtime.cache_directory() is None and runtime.enable_compilation_cache() is None


def test_enable_compilation_cache(tmp_path):
    before = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    try:
        folder = runtime.enable_compilation_cache(tmp_path / "a" / "b", min_compile_seconds=2.0)
        assert folder.is_dir() and jax.config.jax_compilation_cache_dir == str(folder)
        assert jax.config.jax_persistent_cache_min_compile_time_secs == 2.0
        (tmp_path / "file").write_text("x")
        with pytest.raises(ValueError, match="directory"):
            runtime.enable_compilation_cache(tmp_path / "file" / "below")
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])


def test_cpu_flags_are_known_to_the_installed_jaxlib_and_never_overwrite_the_users(monkeypatch):
    """The flag helper's XLA_FLAGS start a JAX process with the installed jaxlib (an
    unknown flag aborts it); configure keeps a user's own XLA_FLAGS."""
    import os
    import subprocess
    import sys

    flags = runtime.cpu_xla_flags()
    assert (runtime.CPU_XLA_FLAGS in flags) == (runtime.jaxlib_version() <= runtime.FLAG_LAST_JAXLIB)
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    done = subprocess.run([sys.executable, "-c", "import jax.numpy as jnp; print(float(jnp.ones(2).sum()))"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "2.0", done.stderr[-500:]
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/nonexistent")
    runtime.configure(compilation_cache=False)
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/nonexistent"
    product = jax.jit(lambda a: a @ a).lower(jnp.ones((2, 2), jnp.float32)).as_text()
    assert "precision = [HIGHEST, HIGHEST]" in product  # float32 products in float32, not TF32 on GPUs


def test_deterministic_flag_is_added_once_keeps_the_users_flags_and_starts_jax(monkeypatch):
    """configure(deterministic=True) appends the GPU flag to a user's XLA_FLAGS once; a
    CPU process starts with the result (an unknown flag would abort it)."""
    import os
    import subprocess
    import sys

    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/nonexistent")
    runtime.configure(compilation_cache=False, deterministic=True)
    runtime.configure(compilation_cache=False, deterministic=True)
    assert os.environ["XLA_FLAGS"] == f"--xla_dump_to=/nonexistent {runtime.DETERMINISTIC_XLA_FLAG}"
    monkeypatch.delenv("XLA_FLAGS")
    flags = runtime.deterministic_gpu_ops()
    assert flags == runtime.DETERMINISTIC_XLA_FLAG
    env = dict(os.environ, XLA_FLAGS=f"{runtime.cpu_xla_flags()} {flags}", JAX_PLATFORMS="cpu")
    done = subprocess.run([sys.executable, "-c", "import jax.numpy as jnp; print(float(jnp.ones(2).sum()))"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "2.0", done.stderr[-500:]


def test_compile_notice_prints_one_line_and_keeps_the_time_as_the_next_estimate(tmp_path, capsys):
    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        with compile_notice("the widget (K=3)", typical_s=42.0) as notice:
            pass
        assert capsys.readouterr().err == "compiling the widget (K=3), about 42 s\n"
        assert notice.seconds >= 0
        times = (tmp_path / COMPILE_TIMES_FILE).read_text()
        assert f"{jax.default_backend()}:the widget (K=3)" in times
        with compile_notice("the widget (K=3)", typical_s=42.0):
            pass
        assert capsys.readouterr().err == "compiling the widget (K=3), about 1 s\n"  # measured, not typical
        (tmp_path / COMPILE_TIMES_FILE).write_text("{torn")
        with compile_notice("the widget (K=3)", typical_s=7.0):
            pass
        assert capsys.readouterr().err.endswith("about 7 s\n")
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_compile_notice_keeps_a_cached_call_apart_and_then_gives_both_estimates(tmp_path, capsys):
    """A call during which JAX reports a persistent-cache hit keeps its time as the cached
    estimate; the compile estimate stays, and the next line names both."""
    import json

    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        key = f"{jax.default_backend()}:the widget (K=5)"
        (tmp_path / COMPILE_TIMES_FILE).write_text(json.dumps({key: 30.0}))
        with compile_notice("the widget (K=5)", typical_s=42.0) as notice:
            jax.monitoring.record_event(CACHE_HIT_EVENT)
        assert notice.cache_hits == 1
        assert capsys.readouterr().err == "compiling the widget (K=5), about 30 s\n"
        times = json.loads((tmp_path / COMPILE_TIMES_FILE).read_text())
        assert times[key] == 30.0 and times[key + "|cached"] < 1
        with compile_notice("the widget (K=5)", typical_s=42.0) as notice:
            pass
        assert notice.cache_hits == 0
        assert capsys.readouterr().err == "compiling the widget (K=5), about 30 s, about 1 s from the compilation cache\n"
        assert json.loads((tmp_path / COMPILE_TIMES_FILE).read_text())[key] < 1  # a compile again: its own key
        jax.monitoring.record_event(CACHE_HIT_EVENT)  # outside a notice: nobody counts it
        assert notice.cache_hits == 0
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_abstract_signature_tells_a_new_compile():
    import jax.numpy as jnp

    a = runtime.abstract_signature(jnp.zeros(3), {"x": jnp.ones((2, 2))})
    assert a == runtime.abstract_signature(jnp.ones(3), {"x": jnp.zeros((2, 2))})
    assert a != runtime.abstract_signature(jnp.zeros(4), {"x": jnp.ones((2, 2))})
    assert a != runtime.abstract_signature(jnp.zeros(3, jnp.int32), {"x": jnp.ones((2, 2))})
    assert a != runtime.abstract_signature(jnp.zeros(3), {"y": jnp.ones((2, 2))})
