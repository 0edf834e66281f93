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


def test_images_and_animations_round_trip_and_bad_frames_write_nothing(tmp_path):
    import imageio.v3 as iio

    from gpjax_isp.io.files import save_animation, save_image

    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
    np.testing.assert_array_equal(iio.imread(save_image(tmp_path / "a.png", image)), image)  # PNG: lossless
    frames = np.stack([np.full((12, 16, 3), v, np.uint8) for v in (0, 128, 255)])
    back = iio.imread(save_animation(tmp_path / "a.gif", frames, fps=5.0), index=None)
    assert back.shape[:3] == (3, 12, 16)
    np.testing.assert_allclose(back[..., :3].reshape(3, -1).mean(axis=1), [0, 128, 255], atol=2)
    for bad, match in ((image.astype(float), "uint8"), (image[..., 0], "uint8 of shape")):
        with pytest.raises(ValueError, match=match):
            save_image(tmp_path / "b.png", bad)
    with pytest.raises(ValueError, match="one"):
        save_image(tmp_path / "b.png", frames)
    with pytest.raises(ValueError, match="fps"):
        save_animation(tmp_path / "b.gif", frames, fps=0.0)
    with pytest.raises(ValueError, match="N >= 1"):
        save_animation(tmp_path / "b.gif", frames[:0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "a.png"]


def test_changed_settings_names_what_differs_from_the_saved_run(tmp_path):
    from gpjax_isp.io.files import changed_settings, write_json

    path = write_json(tmp_path / "run.json", {"seed": 3, "prior": "support", "refit_free": ["width"]})
    assert changed_settings(path, {"seed": 3, "prior": "support", "refit_free": ["width"]}) == {}
    assert changed_settings(path, {"seed": 4, "prior": "support", "noise": 0.05}) == {"seed": (3, 4),
                                                                                        "noise": (None, 0.05)}
