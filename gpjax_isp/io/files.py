"""The one way this project writes a file: through a temporary name in the destination's
folder, renamed over the destination when complete, so an interrupted run never leaves a
half-written file (a reader sees the old file or the new one).

    with atomic_path("out/belief.png") as tmp:   # tmp: a path beside it, same suffix
        fig.savefig(tmp)
    write_json("out/summary.json", summary)
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

__all__ = ["append_jsonl", "atomic_path", "changed_settings", "read_jsonl", "save_animation", "save_figure",
           "save_image", "write_bytes", "write_json", "write_text"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path):
    """Yields a temporary path beside ``path`` (same suffix); renames it onto ``path`` when
    the block ends without an exception, else removes it."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=path.suffix, dir=path.parent.resolve())
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would make results unreadable to others
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


def write_text(path, text: str) -> Path:
    """Writes ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path, data, *, indent: int = 2) -> Path:
    """Writes ``data`` as JSON atomically (NumPy scalars become floats); returns the path."""
    return write_text(path, json.dumps(data, indent=indent, default=float) + "\n")


def changed_settings(path, settings: dict) -> dict:
    """{name: (saved, given)} for each of ``settings`` that differs from the JSON object
    saved at ``path`` (a run's settings; a name missing there counts as None): empty when a
    run saved there may be resumed with ``settings``."""
    saved = json.loads(Path(path).read_text())
    return {k: (saved.get(k), v) for k, v in settings.items() if saved.get(k) != v}


def append_jsonl(path, record: dict) -> None:
    """Appends one JSON line (a record of a long job, written as it goes: a kill loses at
    most this line, which :func:`read_jsonl` then skips)."""
    with Path(path).open("a") as f:
        f.write(json.dumps(record, default=float) + "\n")


def read_jsonl(path) -> list:
    """The records of a JSON-lines file, [] when it does not exist; a line that does not
    parse (a write cut by a kill) is skipped."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def save_figure(fig, path, **savefig_kwargs) -> Path:
    """Saves a Matplotlib figure atomically (format from the suffix, PNG if none)."""
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **savefig_kwargs)
    return path


def _check_frames(frames, name: str):
    import numpy as np

    arr = np.asarray(frames)
    if arr.dtype != np.uint8 or arr.ndim != 4 or arr.shape[-1] not in (3, 4) or len(arr) == 0:
        raise ValueError(f"{name} must be uint8 of shape (N, H, W, 3 or 4) with N >= 1, got {arr.dtype} {arr.shape}")
    return arr


def save_image(path, image) -> Path:
    """Writes a uint8 (H, W, 3 or 4) picture atomically (format from the suffix, e.g. PNG)."""
    import imageio.v3 as iio

    arr = _check_frames([image] if getattr(image, "ndim", 0) == 3 else image, "image")
    if len(arr) != 1:
        raise ValueError(f"image must be one (H, W, 3 or 4) picture, got {len(arr)}")
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, arr[0])
    return Path(path)


def save_animation(path, frames, fps: float = 10.0) -> Path:
    """Writes uint8 frames (N, H, W, 3 or 4) as a looping animation atomically (GIF by the
    suffix; imageio's Pillow plugin). Raises ValueError for bad frames or fps."""
    import imageio.v3 as iio

    arr = _check_frames(frames, "frames")
    if not 0 < fps <= 100:
        raise ValueError(f"fps must be in (0, 100], got {fps}")
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, arr, duration=1000.0 / fps, loop=0)
    return Path(path)
