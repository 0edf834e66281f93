"""The one atomic write: results get the usual permissions (not mkstemp's 0600), a failed
write leaves the old file and no temporary behind."""

import os
import stat

import pytest

from gpjax_isp.io.files import atomic_path, write_json, write_text


def test_written_files_have_umask_permissions(tmp_path):
    mask = os.umask(0o022)
    try:
        for path in (write_json(tmp_path / "a.json", {"x": 1}), write_text(tmp_path / "b.txt", "x")):
            assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
    finally:
        os.umask(mask)


def test_failed_write_keeps_the_old_file(tmp_path):
    path = write_text(tmp_path / "c.txt", "old")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            open(tmp, "w").write("half")
            raise RuntimeError("killed")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["c.txt"]
