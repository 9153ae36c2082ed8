"""The exchange between the RT loop and the UDS server: two single-slot mailboxes in one shared
anonymous mapping, lock-free (seqlock), usable from a thread or a forked child process.

One job: let the loop publish what the server reports (ECU state per corner, fault counters
per input, timing figures) and pick up what the server asks (a calibration set, an ECU
re-initialisation) without ever waiting on the server or growing a container.

- Snapshot (loop -> server): ``SnapshotWriter.publish`` writes every field into a preallocated
  int64 and float64 view, bracketed by a sequence number that is odd while writing
  (seqlock). ``SnapshotReader.read`` copies the slot and retries when the sequence changed
  under it or was odd; the writer never waits. Counters are cumulative, so a reader that
  samples slower than the writer publishes loses no event (``dtc`` compares two snapshots).
- Command (server -> loop): the server writes the request's kind and values, then bumps
  ``request_seq``; the loop applies it at a cycle boundary and publishes ``request_seq`` as
  ``ack`` in the next snapshot. One request at a time (the server waits for its ack).

Layout: int64 slots first, then float64 slots; names below. ``mmap.mmap(-1, n)`` is
MAP_SHARED | MAP_ANONYMOUS on Linux: a child forked after it sees the same pages.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

SLOT_BYTES = 8
HEADER_INTS = ("seq", "cycles", "overruns", "internal_faults", "clock_faults", "ack", "drive_fault_cycles")
HEADER_FLOATS = ("wake_late_p99_us", "wake_late_max_us", "sensor_to_cmd_p99_us", "exo_angle_deg")
CORNER_INTS = ("state", "degraded_cycles", "safe_cycles", "drive_fault", "transitions")
INPUT_INTS = ("valid", "timed_out", "latched", "accepted", "timeouts", "crc", "counter", "range", "format", "time")
COMMAND_INTS = ("request_seq", "kind")
COMMAND_FLOATS = ("exo_angle_deg", "safe_after_cycles", "degraded_recover_cycles", "recover_debounce_cycles",
                  "init_debounce_cycles")
READ_RETRIES = 1000


class CommandKind:
    """What a command asks the loop to do."""

    CALIBRATE = 1       # apply the calibration set in the command's float slots
    REINIT = 2          # every corner back to INIT (ECUReset hardReset)


class CornerSnapshot(NamedTuple):
    state: int
    degraded_cycles: int
    safe_cycles: int
    drive_fault: int
    transitions: int


class InputSnapshot(NamedTuple):
    valid: int
    timed_out: int
    latched: int
    accepted: int
    timeouts: int
    crc: int
    counter: int
    range: int
    format: int
    time: int


@dataclass(frozen=True)
class Snapshot:
    """One consistent copy of the loop's published state."""

    seq: int
    header: dict[str, int]
    timing: dict[str, float]
    corners: tuple[CornerSnapshot, ...]
    inputs: tuple[InputSnapshot, ...]


@dataclass(frozen=True)
class Layout:
    """Slot offsets for ``n_corners`` corners and ``n_inputs`` input frames."""

    n_corners: int
    n_inputs: int

    @property
    def snapshot_ints(self) -> int:
        return len(HEADER_INTS) + self.n_corners * len(CORNER_INTS) + self.n_inputs * len(INPUT_INTS)

    @property
    def snapshot_floats(self) -> int:
        return len(HEADER_FLOATS)

    @property
    def snapshot_bytes(self) -> int:
        return SLOT_BYTES * (self.snapshot_ints + self.snapshot_floats)

    @property
    def command_bytes(self) -> int:
        return SLOT_BYTES * (len(COMMAND_INTS) + len(COMMAND_FLOATS))

    @property
    def total_bytes(self) -> int:
        return self.snapshot_bytes + self.command_bytes

    def corner_base(self, k: int) -> int:
        return len(HEADER_INTS) + k * len(CORNER_INTS)

    def input_base(self, i: int) -> int:
        return len(HEADER_INTS) + self.n_corners * len(CORNER_INTS) + i * len(INPUT_INTS)


class SharedRegion:
    """The shared mapping and its typed views (snapshot ints/floats, command ints/floats)."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self._map = mmap.mmap(-1, layout.total_bytes)
        whole = memoryview(self._map)
        snap_int_end = SLOT_BYTES * layout.snapshot_ints
        self.snap_q = whole[:snap_int_end].cast("q")
        self.snap_d = whole[snap_int_end:layout.snapshot_bytes].cast("d")
        cmd_int_end = layout.snapshot_bytes + SLOT_BYTES * len(COMMAND_INTS)
        self.cmd_q = whole[layout.snapshot_bytes:cmd_int_end].cast("q")
        self.cmd_d = whole[cmd_int_end:layout.total_bytes].cast("d")
        self._whole = whole

    def snapshot_bytes(self) -> bytes:
        return bytes(self._whole[:self.layout.snapshot_bytes])


class SnapshotReader:
    """Server side: consistent snapshot copies (module docstring)."""

    def __init__(self, region: SharedRegion) -> None:
        self._region = region
        lay = region.layout
        self._ints = struct.Struct(f"={lay.snapshot_ints}q")
        self._floats = struct.Struct(f"={lay.snapshot_floats}d")

    def read(self) -> Snapshot | None:
        """The latest complete snapshot, or None before the first publish."""
        region, lay = self._region, self._region.layout
        for _ in range(READ_RETRIES):
            seq = region.snap_q[0]
            if seq % 2:
                continue
            raw = region.snapshot_bytes()
            if region.snap_q[0] != seq:
                continue
            if seq == 0:
                return None
            ints = self._ints.unpack_from(raw, 0)
            floats = self._floats.unpack_from(raw, SLOT_BYTES * lay.snapshot_ints)
            corners = tuple(CornerSnapshot(*ints[lay.corner_base(k):lay.corner_base(k) + len(CORNER_INTS)])
                            for k in range(lay.n_corners))
            inputs = tuple(InputSnapshot(*ints[lay.input_base(i):lay.input_base(i) + len(INPUT_INTS)])
                           for i in range(lay.n_inputs))
            return Snapshot(seq, dict(zip(HEADER_INTS, ints[:len(HEADER_INTS)], strict=True)),
                            dict(zip(HEADER_FLOATS, floats, strict=True)), corners, inputs)
        return None


class CommandWriter:
    """Server side: hand one command to the loop; ``acked`` tells when the loop applied it."""

    def __init__(self, region: SharedRegion) -> None:
        self._region = region
        self.last_seq = 0

    def send(self, kind: int, values: Sequence[float] = ()) -> int:
        region = self._region
        region.cmd_q[1] = kind
        for i, v in enumerate(values):
            region.cmd_d[i] = float(v)
        self.last_seq += 1
        region.cmd_q[0] = self.last_seq          # published last: the loop reads a complete command
        return self.last_seq
