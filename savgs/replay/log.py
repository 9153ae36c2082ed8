"""A recorded CAN log as the replay sees it (candump ``.log``, Vector ``.asc``, ``.blf``, ASAM MDF 4 ``.mf4``).

One job: read a log through python-can's ``LogReader``, refuse a truncated, corrupt or foreign
one with one line naming the file and the line (``.log``) or frame (``.asc``, ``.blf``), name
each frame by the DBC (ID and DLC) and compute each frame's arrival: the running maximum of the
log's timestamps in log order [s] (a socket queue is FIFO: a frame stamped earlier on another CPU
but queued later was not there before the ones logged ahead of it).
"""

from __future__ import annotations

import contextlib
import gc
import math
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from itertools import accumulate
from pathlib import Path
from typing import Any

import can

from dbc import logs as dbc_logs
from dbc.codec import Codec
from dbc.e2e import COUNTER_MODULO, message_counter
from savgs.replay.contract import CMD_FRAME, STATUS_FRAME

SUPPORTED_SUFFIXES = dbc_logs.LOG_SUFFIXES
TEXT_SUFFIXES = (".log", ".asc")
ASC_END_MARK = "End TriggerBlock"


class ReplayError(ValueError):
    """The log cannot be replayed: one line naming the file, the problem and where in the file."""


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off inside the block (restored after), as the daemon runs
    (config/daemon.yaml ``gc_disable``): reading and replaying make no reference cycles, but every full
    collection walks the whole log (measured on a 60 s log: ~0.13 s of its read, ~0.3 s of its replay)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()



@dataclass(frozen=True)
class RecordedLog:
    """A log as the replay sees it: every frame (log order) with its position in the file."""

    path: Path
    messages: tuple[can.Message, ...]
    positions: tuple[int, ...]          # line number (.log) or frame number (.asc, .blf), 1-based
    position_kind: str                  # "line" or "frame"
    names: tuple[str | None, ...]       # DBC frame name by ID and DLC (None: not of the contract)
    arrival_s: tuple[float, ...]        # running maximum of the timestamps (rule 1)
    # per contract frame: (CAN FD, E2E counter modulo), from the DBC the log was read against
    formats: Mapping[str, tuple[bool, int]] = field(default_factory=dict)

    def counter(self, index: int) -> int | None:
        """The E2E alive counter of frame ``index`` as its contract frame carries it (None: not a
        contract frame, or of the other CAN format, or of another length)."""
        name = self.names[index]
        if name is None:
            return None
        return message_counter(self.messages[index], fd_contract=self.formats.get(name, (False, 0))[0])

    def modulo(self, name: str) -> int:
        """The alive counter's modulo of contract frame ``name`` (16 for profile 2, 256 for 5)."""
        return self.formats[name][1] if name in self.formats else COUNTER_MODULO

    @property
    def start_s(self) -> float:
        return self.messages[0].timestamp

    @property
    def duration_s(self) -> float:
        return self.arrival_s[-1] - self.start_s

    def where(self, index: int) -> str:
        return f"{self.position_kind} {self.positions[index]}"

    def count(self) -> dict[str, int]:
        c = Counter(n or "other" for n in self.names)
        return dict(sorted(c.items()))


def _suffix(path: Path) -> str:
    try:
        return dbc_logs.check_log_suffix(path)
    except dbc_logs.LogFormatError as exc:
        raise ReplayError(str(exc)) from None


def check_log_suffix(path: str | Path) -> str:
    """The log format of ``path`` by its suffix; ``ReplayError`` for any other suffix."""
    return _suffix(Path(path))


def _nonblank_line_numbers(path: Path) -> list[int]:
    with path.open("r", errors="replace") as fh:
        return [i for i, line in enumerate(fh, 1) if line.strip()]


def read_log(path: str | Path, codec: Codec) -> RecordedLog:
    """Read and check a log; ``ReplayError`` (one line, with the position) on anything wrong."""
    p = Path(path)
    suffix = _suffix(p)
    if not p.is_file():
        raise ReplayError(f"{p}: no such log file")
    size = p.stat().st_size
    if size == 0:
        raise ReplayError(f"{p}: empty log (0 bytes)")
    lines = _nonblank_line_numbers(p) if suffix == ".log" else None
    kind = "line" if suffix == ".log" else "frame"
    messages: list[can.Message] = []
    reader = None
    try:
        reader = _open_reader(p, suffix)
        with gc_paused():
            messages.extend(reader)
    except Exception as exc:  # python-can raises ValueError, IndexError, struct/zlib errors on bad input
        n = len(messages)
        pos = lines[n] if lines is not None and n < len(lines) else n + 1
        raise ReplayError(f"{p}: {kind} {pos}: corrupt or truncated log ({type(exc).__name__}: {exc})") from None
    finally:
        if reader is not None:
            reader.stop()
    _check_complete(p, suffix, messages, reader, lines)
    if not messages:
        raise ReplayError(f"{p}: no CAN frames in the log")
    positions = tuple(lines[: len(messages)]) if lines is not None else tuple(range(1, len(messages) + 1))
    timestamps = [msg.timestamp for msg in messages]
    if not all(map(math.isfinite, timestamps)):
        i = next(i for i, t in enumerate(timestamps) if not math.isfinite(t))
        raise ReplayError(f"{p}: {kind} {positions[i]}: non-finite timestamp")
    names = _frame_names(messages, codec)
    if not any(names):
        first = messages[0]
        raise ReplayError(f"{p}: log from another DBC: none of its {len(messages)} frames matches {codec.source} "
                          f"by ID and DLC ({kind} {positions[0]}: ID 0x{first.arbitration_id:X} DLC {first.dlc})")
    outputs = (CMD_FRAME, STATUS_FRAME)   # the ECU's frames; every other contract frame is an input
    if not any(n is not None and n not in outputs for n in names):
        inputs = [n for n in codec.frames if n not in outputs]
        raise ReplayError(f"{p}: no sensor frames ({', '.join(inputs)}) in its {len(messages)} frames "
                          f"({kind}s {positions[0]}-{positions[-1]}): nothing to replay")
    formats = {name: (spec.fd, spec.e2e.counter_modulo) for name, spec in codec.frames.items()}
    return RecordedLog(p, tuple(messages), positions, kind, names, tuple(accumulate(timestamps, max)), formats)


def _open_reader(p: Path, suffix: str) -> Any:
    if suffix != dbc_logs.MF4_SUFFIX:
        return can.LogReader(str(p))
    from dbc.mf4 import failed_open_quiet  # asammdf only for an .mf4

    with failed_open_quiet():
        try:
            return can.LogReader(str(p))
        except Exception as exc:   # kept as text: the traceback would keep asammdf's half-open file alive
            failure = f"{exc}" if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
    raise ValueError(failure)


def _frame_names(messages: Sequence[can.Message], codec: Codec) -> tuple[str | None, ...]:
    """The DBC frame name of each message by ID and DLC (None: extended, error, remote or not of the contract)."""
    by_id = {spec.frame_id: (spec.name, spec.dlc) for spec in codec.frames.values()}
    names: list[str | None] = []
    append = names.append
    for msg in messages:
        known = by_id.get(msg.arbitration_id)
        ok = (known is not None and msg.dlc == known[1] and not msg.is_extended_id and not msg.is_error_frame
              and not msg.is_remote_frame)
        append(known[0] if ok else None)
    return tuple(names)



def _check_complete(p: Path, suffix: str, messages: list[can.Message], reader: Any, lines: list[int] | None) -> None:
    """Truncation the readers let through: a text log cut inside a line, an ASC without its
    end mark, a BLF shorter than its header says."""
    if suffix in TEXT_SUFFIXES:
        with p.open("rb") as fh:
            fh.seek(-1, 2)
            last = fh.read(1)
        if last != b"\n":
            pos = f"line {lines[-1]}" if lines else f"after frame {len(messages)}"
            raise ReplayError(f"{p}: {pos}: truncated log (the last line has no line end)")
        if suffix == ".asc":
            tail = p.read_bytes()[-256:].decode(errors="replace")
            if ASC_END_MARK not in tail:
                raise ReplayError(f"{p}: after frame {len(messages)}: truncated ASC log (no '{ASC_END_MARK}')")
    elif suffix == ".blf":
        size = p.stat().st_size
        declared = getattr(reader, "file_size", size)
        if declared != size:
            raise ReplayError(f"{p}: after frame {len(messages)}: truncated BLF log ({size} bytes, the header "
                              f"says {declared})")
        declared_count = getattr(reader, "object_count", len(messages))
        if declared_count and len(messages) < declared_count:
            raise ReplayError(f"{p}: after frame {len(messages)}: truncated BLF log (the header declares "
                              f"{declared_count} objects)")

