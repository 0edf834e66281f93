"""The one atomic write: results get the usual permissions (not mkstemp's 0600), a failed
write leaves the old file and no temporary behind; JSON lines written as a job goes."""

import os
import stat

import numpy as np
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


def test_jsonl_appends_and_skips_a_torn_last_line(tmp_path):
    from gpjax_isp.io.files import append_jsonl, read_jsonl

    path = tmp_path / "records.jsonl"
    assert read_jsonl(path) == []
    append_jsonl(path, {"a": 1, "x": np.float32(0.5)})
    append_jsonl(path, {"a": 2, "x": float("nan")})
    with path.open("a") as f:
        f.write('{"a": 3, "x"')               # a write cut by a kill
    records = read_jsonl(path)
    assert [r["a"] for r in records] == [1, 2] and records[0]["x"] == 0.5 and np.isnan(records[1]["x"])
