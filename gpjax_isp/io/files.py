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

__all__ = ["append_jsonl", "atomic_path", "read_jsonl", "save_figure", "write_bytes", "write_json", "write_text"]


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
