"""ASAM MDF 4 bus logs (``.mf4``) through python-can's MF4 writer: batched, on an exact time origin, DBC attached.

One job: the ``.mf4`` writer behind ``dbc.logs.open_writer``. It is python-can's ``MF4Writer``
(asammdf underneath): python-can's channel groups and record layout (``CAN_DataFrame``, ...), read
back by ``can.LogReader`` (``MF4Reader``) and by asammdf's own bus-logging tools, with the DBC
embedded as an attachment of the bus channel groups (python-can's ``database``: the file's bytes,
name and MD5). Two things differ from python-can's writer, both so that every frame comes back
exactly as it went in:

- Batched appends: python-can calls asammdf's ``extend`` once per frame (measured here: ~360 µs a
  frame, 6 s for the 4 s reference SIL log). Data frames are appended ``BATCH_FRAMES`` at a time
  with the same records; error and remote frames go through python-can's own path, in order.
- The time origin: python-can measures timestamps from ``datetime.now()`` at open and stores that
  start as naive local time, so a SIL log's virtual times (0 s onwards) come back off by up to
  ~1e-7 s (float64 cancellation against ~1.7e9 s) and a file read in another time zone shifts.
  Here the origin is the first frame's whole second, stored as an aware UTC start time: for wall
  clock and virtual times alike ``t - origin`` and ``origin + (t - origin)`` are exact in float64.

``add_channels`` appends decoded measurement channels (``Channel``: name, unit, comment, absolute
timestamps [s], samples, optional value names) as one more channel group on the same time origin;
python-can's reader skips such groups (they are no bus events), asammdf shows them by name and unit.
``failed_open_quiet`` keeps asammdf's clean-up of a file it could not open (a truncated one) from
printing a traceback after the reader's one-line error.
"""

from __future__ import annotations

import contextlib
import gc
import math
import sys
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
import numpy as np
from asammdf import Signal
from can.io.mf4 import STD_DTYPE, MF4Writer
from can.util import channel2int, len2dlc

BATCH_FRAMES = 10_000        # data frames per asammdf append (~3 MB of records held at most)
DATA_BYTES = STD_DTYPE["CAN_DataFrame.DataBytes"].shape[0]   # python-can's record holds 64 data bytes


@contextlib.contextmanager
def failed_open_quiet() -> Iterator[None]:
    """Inside: asammdf's ``MDF4.__del__`` of an object whose open failed (it raises AttributeError: no
    ``_file``) is collected without a traceback; any other unraisable error is reported as usual."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if not (isinstance(unraisable.exc_value, AttributeError)
                and getattr(unraisable.object, "__qualname__", "") == "MDF4.__del__"):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        gc.collect()          # the failed object sits in a reference cycle with its traceback
        sys.unraisablehook = previous


@dataclass(frozen=True)
class Channel:
    """One decoded measurement channel: samples at absolute times [s] (the log's timebase)."""

    name: str
    unit: str
    comment: str
    timestamps_s: np.ndarray
    samples: np.ndarray
    value_names: Mapping[int, str] = field(default_factory=dict)   # value -> text (a state's name)

    def signal(self, origin_s: float) -> Signal:
        conversion = None
        if self.value_names:
            conversion = {}
            for i, (value, text) in enumerate(sorted(self.value_names.items())):
                conversion[f"val_{i}"], conversion[f"text_{i}"] = value, text
        return Signal(self.samples, self.timestamps_s - origin_s, name=self.name, unit=self.unit,
                      comment=self.comment, conversion=conversion)


class Mf4LogWriter(MF4Writer):
    """python-can's MF4 writer with batched appends and an exact UTC time origin (module docstring)."""

    def __init__(self, file: str | Path, database: str | Path | None = None, **kwargs: Any) -> None:
        super().__init__(file, database=database, **kwargs)
        self._pending: list[can.Message] = []
        self._origin_s: float | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if self._origin_s is None:
            self._origin_s = float(math.floor(msg.timestamp)) if math.isfinite(msg.timestamp) else 0.0
            # python-can's own path (error and remote frames below) measures from these two
            self._start_time = self.last_timestamp = self._origin_s
        if msg.is_error_frame or msg.is_remote_frame:
            self._flush()
            super().on_message_received(msg)
            return
        self._pending.append(msg)
        if len(self._pending) >= BATCH_FRAMES:
            self._flush()

    def _flush(self) -> None:
        rows = self._pending
        if not rows:
            return
        n = len(rows)
        rec = np.zeros(n, dtype=STD_DTYPE)
        rec["CAN_DataFrame.BusChannel"] = [channel2int(m.channel) or 0 for m in rows]
        rec["CAN_DataFrame.ID"] = [m.arbitration_id for m in rows]
        rec["CAN_DataFrame.IDE"] = [m.is_extended_id for m in rows]
        rec["CAN_DataFrame.Dir"] = [0 if m.is_rx else 1 for m in rows]
        rec["CAN_DataFrame.DataLength"] = [len(m.data) for m in rows]
        rec["CAN_DataFrame.DLC"] = [len2dlc(m.dlc) if m.is_fd else m.dlc for m in rows]
        rec["CAN_DataFrame.EDL"] = [m.is_fd for m in rows]
        rec["CAN_DataFrame.BRS"] = [m.is_fd and m.bitrate_switch for m in rows]
        rec["CAN_DataFrame.ESI"] = [m.is_fd and m.error_state_indicator for m in rows]
        payload = b"".join(bytes(m.data).ljust(DATA_BYTES, b"\0") for m in rows)
        rec["CAN_DataFrame.DataBytes"] = np.frombuffer(payload, dtype=np.uint8).reshape(n, DATA_BYTES)
        origin = self._origin_s or 0.0
        times = np.fromiter((m.timestamp for m in rows), dtype="<f8", count=n) - origin
        self._mdf.extend(0, [(times, None), (rec, None)])
        self._pending = []

    def add_channels(self, channels: Sequence[Channel], comment: str) -> None:
        """One channel group of ``channels`` (one time base), after every frame was received."""
        if channels:
            self._flush()
            self._mdf.append([c.signal(self._origin_s or 0.0) for c in channels], comment=comment)

    def stop(self) -> None:
        self._flush()
        self._mdf.header.start_time = datetime.fromtimestamp(self._origin_s or 0.0, UTC)
        super().stop()
