"""The campaign's results table: one JSON object per line (JSON lines), appended as runs finish.

One job: durable, resumable streaming of run records. Only the client writes, one record at a
time: each record is one ``os.write`` of a complete line (``\\n``-terminated) on an ``O_APPEND``
descriptor, followed by ``fsync``. A killed client leaves whole lines; a torn line can only be the
last one (power loss or a full disk inside that write), and it has no newline: ``open`` cuts the
file back to its last newline before appending, so the torn run is simply run again and the file
stays valid JSON lines. ``finished`` answers the keys of the records whose status is ``ok``;
failed runs are run again on a re-run. ``fresh`` starts an empty file (atomically replacing the old).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from common.atomic import write_text


class ResultStore:
    """Append-only JSON lines file of run records keyed by ``key`` (module docstring)."""

    def __init__(self, path: str | Path, *, fresh: bool = False) -> None:
        self.path = Path(path)
        if fresh or not self.path.exists():
            write_text(self.path, "")
        self.torn_bytes = self._cut_torn_tail()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def _cut_torn_tail(self) -> int:
        """Truncate a last line without its newline; answers how many bytes were cut."""
        size = self.path.stat().st_size
        if size == 0:
            return 0
        with open(self.path, "rb+") as fh:
            fh.seek(max(0, size - 1))
            if fh.read(1) == b"\n":
                return 0
            fh.seek(0)
            data = fh.read()
            keep = data.rfind(b"\n") + 1
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
            return size - keep

    def records(self) -> list[dict[str, Any]]:
        """Every record in file order."""
        with open(self.path, encoding="utf-8") as fh:
            return [json.loads(line) for line in fh if line.strip()]

    def finished(self) -> dict[str, dict[str, Any]]:
        """key -> record of every run that finished ``ok`` (the last one, were a key written twice)."""
        return {r["key"]: r for r in self.records() if r.get("status") == "ok"}

    def append(self, record: dict[str, Any]) -> None:
        data = (json.dumps(record, separators=(",", ":")) + "\n").encode()
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]
        os.fsync(self._fd)

    def close(self) -> None:
        os.close(self._fd)

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
