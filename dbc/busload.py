"""Worst-case CAN bus load of the frames in a DBC (DESIGN.md §5).

One job: from a cantools database, a bitrate and optionally a control rate, compute per
frame the worst-case frame length and the share of the bus it takes, and their sum.
Worst case is the can-utils ``canbusload`` bound for an 11-bit identifier frame with n
data bytes, 55 + 10·n bits (header, CRC, ACK, EOF, IFS and the maximum stuff bits).
Cycle times come from each frame's ``GenMsgCycleTime``. A ``rate_hz`` override reschedules
the frames sent every control cycle (those at the DBC's fastest cycle time) to that rate;
slower frames such as the 10 ms heartbeat keep their own cycle time.

Pure: no I/O, no clock; imports nothing of the project outside ``dbc`` (DESIGN.md §2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cantools.database.can import Database

# can-utils canbusload worst case for a classic 11-bit ID frame: fixed bits incl. stuffing.
WORST_CASE_FIXED_BITS_11BIT = 55
# ... and bits per data byte incl. worst-case stuffing (8 data + 2 stuff).
WORST_CASE_BITS_PER_BYTE = 10
# Default bitrate: 1 Mbit/s keeps the default 1 ms cycle at ~46 % worst case (≤ 50 %,
# DESIGN.md §5); 500 kbit/s would be ~93 %.
DEFAULT_BITRATE_BPS = 1_000_000
# The design limit for the configured cycle (DESIGN.md §5).
LOAD_LIMIT = 0.5

MS_PER_S = 1000.0


@dataclass(frozen=True, slots=True)
class FrameLoad:
    """One frame's row of the bus-load table."""

    name: str
    frame_id: int
    dlc: int
    bits: int
    cycle_time_s: float
    load: float  # fraction of the bus, 0..1


@dataclass(frozen=True, slots=True)
class BusLoad:
    """Worst-case bus load of a set of frames at one bitrate."""

    bitrate_bps: int
    frames: tuple[FrameLoad, ...]

    @property
    def load_worst_case(self) -> float:
        """Sum of the frames' worst-case loads (fraction; > 1 means overloaded)."""
        return sum(f.load for f in self.frames)


def frame_bits_worst_case(dlc: int) -> int:
    """Worst-case length in bits of a classic CAN frame with an 11-bit ID and ``dlc`` bytes."""
    return WORST_CASE_FIXED_BITS_11BIT + WORST_CASE_BITS_PER_BYTE * dlc


def frame_load(bits: int, cycle_time_s: float, bitrate_bps: int) -> float:
    """Share of the bus taken by a ``bits``-long frame sent every ``cycle_time_s``."""
    return bits / cycle_time_s / bitrate_bps


def bus_load(database: Database, bitrate_bps: int = DEFAULT_BITRATE_BPS,
             rate_hz: float | None = None) -> BusLoad:
    """Worst-case load of every frame of ``database``.

    ``rate_hz``, if given, replaces the cycle time of the frames at the fastest
    ``GenMsgCycleTime`` by ``1 / rate_hz``. Raises ``ValueError`` naming the frame if a
    frame has no cycle time, uses a 29-bit ID or CAN FD (outside this formula), or if the
    bitrate or rate is not positive.
    """
    if bitrate_bps <= 0:
        raise ValueError(f"bitrate must be > 0 bit/s, got {bitrate_bps}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a finite number > 0 Hz, got {rate_hz}")
    cycles_s = {}
    for msg in database.messages:
        if msg.is_extended_frame or msg.is_fd:
            raise ValueError(f"frame {msg.name}: only classic 11-bit ID frames are covered")
        if not msg.cycle_time:
            raise ValueError(f"frame {msg.name}: no GenMsgCycleTime, worst-case load undefined")
        cycles_s[msg.name] = msg.cycle_time / MS_PER_S
    fastest_s = min(cycles_s.values(), default=0.0)
    rows = []
    for msg in database.messages:
        cycle_s = cycles_s[msg.name]
        if rate_hz is not None and cycle_s == fastest_s:
            cycle_s = 1.0 / rate_hz
        bits = frame_bits_worst_case(msg.length)
        rows.append(FrameLoad(name=msg.name, frame_id=msg.frame_id, dlc=msg.length, bits=bits,
                              cycle_time_s=cycle_s, load=frame_load(bits, cycle_s, bitrate_bps)))
    return BusLoad(bitrate_bps=bitrate_bps, frames=tuple(rows))
