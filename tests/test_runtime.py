"""The entry-point helper: the compilation cache folder rules and the helper that turns
the cache on (the test process's own cache setting is restored afterwards)."""

from pathlib import Path

import jax
import pytest

from gpjax_isp import runtime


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
