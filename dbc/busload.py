"""Worst-case CAN bus load of the frames in a DBC, classic CAN and CAN FD (DESIGN.md §5).

One job: from a cantools database and the bus's bit rates (and optionally a control rate),
compute per frame the worst-case frame length and the share of the bus it takes, and their
sum. Cycle times come from each frame's ``GenMsgCycleTime``. A ``rate_hz`` override
reschedules the frames sent every control cycle (those at the DBC's fastest cycle time) to
that rate; slower frames such as the 10 ms heartbeat keep their own cycle time. 11-bit
identifiers only.

Classic frame (can-utils ``canbusload``): 55 + 10·n bits for n data bytes at the nominal
rate — 47 fixed bits plus the worst-case stuff bits ⌊(34 + 8n − 1)/4⌋ over the 34 + 8n bits
from SOF to the end of the CRC (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", Real-Time Systems 35, 2007, §3).

CAN FD frame (ISO 11898-1:2015 frame format, FD base format; stuffing rules as in Vector's
CAN FD e-learning, "CAN FD: more data, longer CRC"), n a CAN FD length:

- arbitration phase, nominal rate: SOF, 11-bit ID, RRS, IDE, FDF, res, BRS = 17 bits with at
  most ⌊(17 − 1)/4⌋ = 4 dynamic stuff bits;
- data phase, data rate (with bit-rate switch): ESI, DLC (4) and the 8n data bits, dynamically
  stuffed like the arbitration field before them: of the ⌊(22 + 8n − 1)/4⌋ stuff bits from SOF
  to the end of the data, those not already in the arbitration phase, 1 + 2n; then the stuff
  count (4 bits: 3 Gray-coded + parity), the CRC — 17 bits for n ≤ 16, 21 bits for n > 16 —
  and the fixed stuff bits of that field, one before it and one after every 4 bits: 6 for
  CRC-17 (21 bits), 7 for CRC-21 (25 bits). Data phase: 33 + 10n bits (CRC-17) or 38 + 10n
  (CRC-21);
- back at the nominal rate: CRC delimiter (the rate switches back at its sample point: counted
  whole at the slower nominal rate, an upper bound), ACK slot and delimiter, EOF (7), IFS (3):
  13 bits. Nominal phase: 34 bits;
- time = 34 / nominal rate + data-phase bits / data rate. Without bit-rate switch the whole
  frame runs at the nominal rate.

Putting the 4 worst-case arbitration stuff bits at the slower rate makes this the longest
time any frame of n bytes can take. Pure: no I/O, no clock; imports nothing of the project
outside ``dbc`` (DESIGN.md §2).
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
BITS_PER_BYTE = 8
# One dynamic stuff bit at most every 4 bits after the first 5 equal ones.
STUFF_RUN_BITS = 4

# CAN FD, 11-bit ID (module docstring): SOF 1 + ID 11 + RRS 1 + IDE 1 + FDF 1 + res 1 + BRS 1.
FD_ARBITRATION_BITS = 17
# ESI 1 + DLC 4: stuffed like the data, sent at the data rate.
FD_CONTROL_DATA_BITS = 5
FD_STUFF_COUNT_BITS = 4
FD_CRC17_BITS = 17
FD_CRC21_BITS = 21
# Payloads up to this many bytes carry CRC-17, longer ones CRC-21.
FD_CRC17_MAX_DLC = 16
# CRC delimiter 1 + ACK slot 1 + ACK delimiter 1 + EOF 7 + IFS 3, at the nominal rate.
FD_TRAILER_BITS = 13


class MissingDataBitrate(ValueError):
    """An FD frame with bit-rate switch and no data bitrate to send its data phase at."""


@dataclass(frozen=True, slots=True)
class FrameLoad:
    """One frame's row of the bus-load table (``bits`` = nominal + data phase bits)."""

    name: str
    frame_id: int
    dlc: int
    bits: int
    cycle_time_s: float
    load: float  # fraction of the bus, 0..1
    fd: bool = False
    brs: bool = False
    bits_nominal: int = 0   # bits at the nominal rate (all of a classic frame's)
    bits_data: int = 0      # bits at the data rate (CAN FD with bit-rate switch)
    time_s: float = 0.0     # worst-case time on the wire


@dataclass(frozen=True, slots=True)
class BusLoad:
    """Worst-case bus load of a set of frames at one bitrate (and, for CAN FD, one data rate)."""

    bitrate_bps: int
    frames: tuple[FrameLoad, ...]
    data_bitrate_bps: int | None = None

    @property
    def fd(self) -> bool:
        """True if any frame is CAN FD."""
        return any(f.fd for f in self.frames)

    @property
    def load_worst_case(self) -> float:
        """Sum of the frames' worst-case loads (fraction; > 1 means overloaded)."""
        return sum(f.load for f in self.frames)


def frame_bits_worst_case(dlc: int) -> int:
    """Worst-case length in bits of a classic CAN frame with an 11-bit ID and ``dlc`` bytes."""
    return WORST_CASE_FIXED_BITS_11BIT + WORST_CASE_BITS_PER_BYTE * dlc


def _stuff_bits_worst_case(bits: int) -> int:
    """Most dynamic stuff bits in ``bits`` stuffed bits from SOF on: ⌊(bits − 1)/4⌋."""
    return (bits - 1) // STUFF_RUN_BITS


def fd_frame_bits_worst_case(dlc: int) -> tuple[int, int]:
    """Worst-case (nominal-rate bits, data-rate bits) of a CAN FD frame with an 11-bit ID and
    ``dlc`` data bytes sent with bit-rate switch (module docstring)."""
    arb_stuff = _stuff_bits_worst_case(FD_ARBITRATION_BITS)
    stuffed = FD_ARBITRATION_BITS + FD_CONTROL_DATA_BITS + BITS_PER_BYTE * dlc
    data_stuff = _stuff_bits_worst_case(stuffed) - arb_stuff
    crc_bits = FD_CRC17_BITS if dlc <= FD_CRC17_MAX_DLC else FD_CRC21_BITS
    crc_field = FD_STUFF_COUNT_BITS + crc_bits
    fixed_stuff = 1 + crc_field // STUFF_RUN_BITS
    nominal = FD_ARBITRATION_BITS + arb_stuff + FD_TRAILER_BITS
    data = FD_CONTROL_DATA_BITS + BITS_PER_BYTE * dlc + data_stuff + crc_field + fixed_stuff
    return nominal, data


def frame_load(bits: int, cycle_time_s: float, bitrate_bps: int) -> float:
    """Share of the bus taken by a ``bits``-long frame sent every ``cycle_time_s``."""
    return bits / cycle_time_s / bitrate_bps


def bus_load(database: Database, bitrate_bps: int = DEFAULT_BITRATE_BPS,
             rate_hz: float | None = None, data_bitrate_bps: int | None = None) -> BusLoad:
    """Worst-case load of every frame of ``database``.

    ``rate_hz``, if given, replaces the cycle time of the frames at the fastest
    ``GenMsgCycleTime`` by ``1 / rate_hz``. CAN FD frames with bit-rate switch (DBC attribute
    ``CANFD_BRS``, default 1) send their data phase at ``data_bitrate_bps``. Raises
    ``ValueError`` naming the frame if a frame has no cycle time or uses a 29-bit ID, if an FD
    frame with bit-rate switch meets no data rate (``MissingDataBitrate``), or if a rate is not positive.
    """
    if bitrate_bps <= 0:
        raise ValueError(f"bitrate must be > 0 bit/s, got {bitrate_bps}")
    if data_bitrate_bps is not None and data_bitrate_bps < bitrate_bps:
        raise ValueError(f"data bitrate must be >= the bitrate {bitrate_bps} bit/s, got {data_bitrate_bps}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a finite number > 0 Hz, got {rate_hz}")
    cycles_s = {}
    for msg in database.messages:
        if msg.is_extended_frame:
            raise ValueError(f"frame {msg.name}: only 11-bit ID frames are covered")
        if not msg.cycle_time:
            raise ValueError(f"frame {msg.name}: no GenMsgCycleTime, worst-case load undefined")
        if msg.is_fd and _brs(msg) and data_bitrate_bps is None:
            raise MissingDataBitrate(f"frame {msg.name}: CAN FD with bit-rate switch needs a data bitrate")
        cycles_s[msg.name] = msg.cycle_time / MS_PER_S
    fastest_s = min(cycles_s.values(), default=0.0)
    rows = []
    for msg in database.messages:
        cycle_s = cycles_s[msg.name]
        if rate_hz is not None and cycle_s == fastest_s:
            cycle_s = 1.0 / rate_hz
        fd, brs = bool(msg.is_fd), bool(msg.is_fd) and _brs(msg)
        if not fd:
            nominal, data = frame_bits_worst_case(msg.length), 0
        else:
            nominal, data = fd_frame_bits_worst_case(msg.length)
            if not brs:
                nominal, data = nominal + data, 0
        time_s = nominal / bitrate_bps + (data / data_bitrate_bps if data else 0.0)
        load = time_s / cycle_s if data else frame_load(nominal, cycle_s, bitrate_bps)
        rows.append(FrameLoad(name=msg.name, frame_id=msg.frame_id, dlc=msg.length, bits=nominal + data,
                              cycle_time_s=cycle_s, load=load, fd=fd, brs=brs,
                              bits_nominal=nominal, bits_data=data, time_s=time_s))
    return BusLoad(bitrate_bps=bitrate_bps, frames=tuple(rows),
                   data_bitrate_bps=data_bitrate_bps if any(r.fd for r in rows) else None)


def _brs(msg: object) -> bool:
    """The frame's ``CANFD_BRS`` attribute (1, bit-rate switch, unless the DBC says 0)."""
    dbc = getattr(msg, "dbc", None)
    attr = dbc.attributes.get("CANFD_BRS") if dbc is not None else None
    return attr is None or int(attr.value) != 0
