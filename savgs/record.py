"""Recording bus traffic with the run's metadata beside it (DESIGN.md §5, §8).

One job: write a log of CAN frames through python-can's writers — ``dbc.logs.open_writer`` picks
candump ``.log``, Vector ``.asc``, ``.blf`` or ASAM MDF 4 ``.mf4`` (the DBC embedded) by the
suffix — from a live bus (any interface of
config/bus.yaml), from a HIL run (savgs/hil.py records the isolated or vcan0 bus as it goes)
or from a SIL run (every frame put on the virtual bus), with ``<log>.meta.json`` beside it
(the schema: ``dbc.logs``). Both files are written atomically: on any error nothing
is left at the target paths.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from common.atomic import write_bytes, write_text
from dbc.logs import MF4_SUFFIX, atomic_log, open_writer, read_meta, write_log, write_meta
from savgs.replay import HIL_CYCLE_LATENCY_S

DAEMON_LOG_SUFFIX = ".daemon.log"   # the daemon-side log a HIL recording keeps beside OUT
POLL_S = 0.05
SIL_CYCLE_LATENCY_S = 0.0                # SIL stamps each command with its cycle's instant


class RecordError(RuntimeError):
    """A recording could not be made (one line)."""


class _Counting(can.Listener):
    def __init__(self, inner: can.Listener) -> None:
        self.inner = inner
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        self.inner.on_message_received(msg)
        self.frames += 1

    def stop(self) -> None:
        self.inner.stop()


def record_bus(bus: can.BusABC, target: str | Path, *, duration_s: float | None = None,
               max_frames: int | None = None, stop: Callable[[], bool] = lambda: False,
               on_ready: Callable[[], None] | None = None) -> int:
    """Record ``bus`` into ``target`` until ``duration_s``, ``max_frames`` or ``stop()``; returns the
    frame count. The log appears only when the recording ends without error. ``on_ready`` is called
    once the listener is attached (from then on no frame is missed). An ``.mf4`` is recorded as
    candump text and converted at the end: its batch appends (~0.1 s per 10 000 frames) in the
    receiving thread would let a live bus overrun the socket's queue."""
    if Path(target).suffix.lower() == MF4_SUFFIX:
        with tempfile.TemporaryDirectory(prefix=".savgs-record-", dir=Path(target).parent) as work:
            text = Path(work) / (Path(target).stem + ".log")
            frames = record_bus(bus, text, duration_s=duration_s, max_frames=max_frames, stop=stop,
                                on_ready=on_ready)
            convert_log(text, target)
        return frames
    t_end = None if duration_s is None else time.monotonic() + duration_s
    with atomic_log(target) as tmp:
        listener = _Counting(open_writer(tmp))
        notifier = can.Notifier(bus, [listener], timeout=POLL_S)
        if on_ready is not None:
            on_ready()
        try:
            while not stop() and (t_end is None or time.monotonic() < t_end) and (
                    max_frames is None or listener.frames < max_frames):
                time.sleep(POLL_S)
        finally:
            notifier.stop()
            listener.stop()
    return listener.frames


def daemon_log_path(log_path: str | Path) -> Path:
    """Where ``savgs record --hil OUT`` keeps the daemon's own log: ``OUT``'s stem + ``.daemon.log``."""
    p = Path(log_path)
    return p.with_name(p.stem + DAEMON_LOG_SUFFIX)


def keep_daemon_log(src: Path, log_path: str | Path) -> Path:
    """Copy a HIL run's daemon-side log (consumption order, savgs/hil.py) and its metadata
    beside the recording, atomically; returns the kept log's path."""
    dest = daemon_log_path(log_path)
    write_bytes(dest, src.read_bytes())
    meta = read_meta(src)
    if meta is not None:
        write_meta(dest, {**meta, "log": dest.name})
    return dest


def convert_log(source: str | Path, target: str | Path) -> int:
    """Copy a recorded log into ``target``'s format (atomic)."""
    src, dst = Path(source), Path(target)
    if src.suffix.lower() == dst.suffix.lower():
        with atomic_log(dst) as tmp:
            shutil.copyfile(src, tmp)
        return sum(1 for line in src.read_text().splitlines() if line.strip()) if src.suffix == ".log" else -1
    reader = can.LogReader(str(src))
    try:
        return write_log(dst, reader)
    finally:
        reader.stop()


COMMAND_COLUMNS = ("time_s", "counter", "Mode", "SlSpeedCmd_radps", "SlAngleCmd_rad")


def write_commands_csv(log_path: str | Path, csv_path: str | Path, codec: Any) -> int:
    """The SAVGS_CMD frames of a log, decoded, as CSV (the expected commands beside a reference log)."""
    rows = [",".join(COMMAND_COLUMNS)]
    reader = can.LogReader(str(log_path))
    try:
        for msg in reader:
            d = codec.decode(msg)
            if d.name == "SAVGS_CMD" and d.usable:
                sig = d.signals
                rows.append(f"{msg.timestamp:.6f},{d.counter},{int(sig['Mode'])},{sig['SlSpeedCmd_radps']!r},"
                            f"{sig['SlAngleCmd_rad']!r}")
    finally:
        reader.stop()
    write_text(csv_path, "\n".join(rows) + "\n")
    return len(rows) - 1


HIL_RECORD_NAME = "bus.log"   # savgs/hil.py records here, in candump format
__all__ = ["HIL_CYCLE_LATENCY_S", "HIL_RECORD_NAME", "SIL_CYCLE_LATENCY_S", "RecordError", "convert_log",
           "daemon_log_path", "keep_daemon_log", "record_bus", "write_commands_csv"]
