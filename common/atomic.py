"""Atomic file output: write to a temporary name beside the target, then rename.

A reader never sees a half-written artifact, log or report, and a failed write leaves the
previous file untouched. Lives in the leaf package so every room can use it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO

_DEFAULT_MODE = 0o666


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path, permissions: int | None = None) -> Iterator[Path]:
    """A temporary path beside ``path`` with the same suffix (so a writer that picks its format
    by the suffix picks the same one); on clean exit fsync it and rename it over ``path``, on
    error remove it. ``permissions``: the file mode (None: 0666 less the umask)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=f".tmp{target.suffix}", dir=target.parent)
    os.close(fd)
    os.chmod(tmp, _DEFAULT_MODE & ~_current_umask() if permissions is None else permissions)  # mkstemp makes 0600
    try:
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", permissions: int | None = None) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on clean exit it replaces ``path`` (``atomic_path``)."""
    with atomic_path(path, permissions) as tmp, open(tmp, mode) as fh:
        yield fh


def write_text(path: str | Path, text: str, permissions: int | None = None) -> None:
    with atomic_open(path, "w", permissions) as fh:
        fh.write(text)


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_files(out_dir: str | Path, files: Mapping[str, str]) -> list[Path]:
    """Write each text file of ``files`` (name -> content) atomically into ``out_dir``; returns the
    paths in name order."""
    out = Path(out_dir)
    written = []
    for name in sorted(files):
        write_text(out / name, files[name])
        written.append(out / name)
    return written
