"""AUTOSAR E2E protection of the wire: profile 2 and 5 CRCs and alive counters, sender and checker.

One job: the E2E layouts and the E2E state a node keeps (AUTOSAR PRS E2E protocol), in the byte
layout of ``cantools.autosar.end_to_end``, with the CRCs from ``fastcrc`` (compiled; cantools'
``crccheck`` is bit-serial Python, ~90x slower). Tests hold the two equal on random payloads and
data IDs (tests/test_dbc.py, tests/test_fd_wire.py).

- Profile 2 (frames of up to 8 bytes): CRC-8/H2F in byte 0 over bytes 1..DLC-1 followed by
  ``DataIDList[counter]`` (8 bit), a 4-bit alive counter in the low nibble of byte 1
  (``compute_profile2_crc``).
- Profile 5 (frames over 8 bytes, CAN FD): CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; the
  AUTOSAR CRC16) in bytes 0-1, low byte first, over bytes 2..DLC-1 followed by the 16-bit data
  ID low byte then high byte; an 8-bit alive counter in byte 2, covered by the CRC
  (``compute_profile5_crc`` with offset 0, the only one cantools implements). The data ID is
  the same for every counter value.
- ``E2ESender``: owns one alive counter per frame it sends; ``encode`` builds the frame with
  the current counter and advances it modulo the frame's profile (16 or 256); given a
  ``dbc.secoc.AuthSender``, it also authenticates the frames the network's SecOC covers.
- ``AliveCounterCheck``: the receiver's counter state for one frame. After a sync, the step
  ``(counter - last) mod M`` (M = 16 or 256) must be 1..``max_delta``; 0 is a repeated (frozen)
  frame, a larger jump a wrong sequence (resynchronises on it). Whether the first frame after
  a sync may be used is the receiver's policy (``use_first``).
- ``FrameRateCheck``: the receiver's rate budget for one frame ID, a token bucket on the frames'
  bus timestamps. It refills one frame per ``GenMsgCycleTime`` up to ``burst_frames``; a frame
  that finds the bucket empty is more than the cycle time allows (a second sender of the ID, a
  flood). E2E cannot see such a sender when its CRC and own counter are valid (DESIGN.md §5).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING

import can
from fastcrc import crc8, crc16

if TYPE_CHECKING:
    from collections.abc import Mapping

    from dbc.codec import Codec
    from dbc.secoc import AuthSender

# Profile 2 layout (the names the quarter car's code uses).
CRC_BYTE = 0
COUNTER_BYTE = 1
COUNTER_MASK = 0x0F
COUNTER_MODULO = 16
DATA_ID_MAX = 0xFF

# Profile 5 layout: CRC in bytes 0-1 (low byte first), 8-bit counter in byte 2, 16-bit data ID.
P5_CRC_BYTES = 2
P5_COUNTER_BYTE = 2
P5_COUNTER_MASK = 0xFF
P5_DATA_ID_MAX = 0xFFFF
BYTE_MASK = 0xFF
BITS_PER_BYTE = 8
# Largest payload profile 2 protects here (classic CAN); longer frames use profile 5.
PROFILE2_MAX_DLC = 8


def next_counter(counter: int, modulo: int = COUNTER_MODULO) -> int:
    """The alive counter after ``counter``: 0..modulo-1, wrapping (profile 2: 15 -> 0)."""
    return (counter + 1) % modulo


def profile2_crc(payload: bytes, data_id: int) -> int:
    """Profile 2 CRC of a payload (its byte 0 not covered) under ``data_id``: the same value as
    ``cantools.autosar.end_to_end.compute_profile2_crc(payload, data_id)``."""
    return crc8.autosar(payload[1:] + bytes((data_id,)))


def profile5_crc(payload: bytes, data_id: int) -> int:
    """Profile 5 CRC of a payload (its bytes 0-1 not covered) under the 16-bit ``data_id``: the
    same value as ``cantools.autosar.end_to_end.compute_profile5_crc(payload, data_id)``."""
    return crc16.autosar(payload[P5_CRC_BYTES:] + bytes((data_id & BYTE_MASK, (data_id >> BITS_PER_BYTE) & BYTE_MASK)))


@dataclass(frozen=True, slots=True)
class E2EProfile:
    """Where one AUTOSAR E2E profile puts its CRC and counter, and how it computes the CRC."""

    number: int
    crc_bytes: int          # bytes 0..crc_bytes-1 hold the CRC, low byte first
    counter_byte: int
    counter_bits: int       # the counter is the low counter_bits of counter_byte
    data_id_max: int
    min_dlc: int            # the CRC and counter bytes themselves
    crc: Callable[[bytes, int], int]
    # derived from counter_bits; plain fields, not properties: read for every frame sent or received
    counter_mask: int = field(init=False)
    counter_modulo: int = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "counter_modulo", 1 << self.counter_bits)
        object.__setattr__(self, "counter_mask", (1 << self.counter_bits) - 1)

    def protect(self, payload: bytes, data_id: int) -> bytes:
        """``payload`` with its CRC bytes set for ``data_id`` (cantools' ``apply_profileN_crc``)."""
        crc = self.crc(payload, data_id)
        return crc.to_bytes(self.crc_bytes, "little") + payload[self.crc_bytes:]

    def crc_ok(self, data: bytes, data_id: int) -> bool:
        """True if the CRC bytes of ``data`` match its content under ``data_id``."""
        return int.from_bytes(data[:self.crc_bytes], "little") == self.crc(data, data_id)

    def counter(self, data: bytes | bytearray) -> int:
        return data[self.counter_byte] & self.counter_mask

    def same_but_e2e(self, a: bytes | bytearray, b: bytes | bytearray) -> bool:
        """Equal payloads apart from the CRC bytes and the counter bits (every other signal
        decodes equal)."""
        k = self.counter_byte
        keep = BYTE_MASK & ~self.counter_mask
        return a == b or (len(a) == len(b) and a[k + 1:] == b[k + 1:] and a[self.crc_bytes:k] == b[self.crc_bytes:k]
                          and (a[k] & keep) == (b[k] & keep))


PROFILE2 = E2EProfile(2, 1, COUNTER_BYTE, 4, DATA_ID_MAX, COUNTER_BYTE + 1, profile2_crc)
PROFILE5 = E2EProfile(5, P5_CRC_BYTES, P5_COUNTER_BYTE, 8, P5_DATA_ID_MAX, P5_COUNTER_BYTE + 1, profile5_crc)


def profile_for_dlc(dlc: int) -> E2EProfile:
    """The profile of a frame of ``dlc`` bytes: 2 up to 8 bytes, 5 beyond (DESIGN.md §5)."""
    return PROFILE2 if dlc <= PROFILE2_MAX_DLC else PROFILE5


def data_id_list(base: int) -> tuple[int, ...]:
    """Profile 2 ``DataIDList`` of a frame from its ``E2EDataIdBase`` attribute: base + c."""
    return tuple(base + c for c in range(COUNTER_MODULO))


def alive_counter(data: bytes | bytearray, profile: E2EProfile = PROFILE2) -> int | None:
    """The alive counter of a payload without decoding it (None if too short)."""
    return profile.counter(data) if len(data) > profile.counter_byte else None


def message_counter(msg: can.Message, fd_contract: bool = False) -> int | None:
    """The alive counter of a frame as ``Codec.decode`` reports it, without decoding its signals
    (profile by length: 2 up to 8 bytes, 5 beyond); None for a frame of the other CAN format than
    the contract's, or with data of another length than the DLC."""
    data = msg.data
    if msg.is_fd != fd_contract or len(data) != msg.dlc:
        return None
    return alive_counter(data, profile_for_dlc(len(data)))


def lost_between(previous: int, counter: int, modulo: int = COUNTER_MODULO) -> int:
    """Frames missing between two consecutive received counters (0 when ``counter`` follows
    ``previous``; more than ``modulo - 1`` lost alias)."""
    return (counter - previous - 1) % modulo


class E2ESender:
    """Alive counters of the frames one node sends (all start at 0); with ``auth``, the SecOC
    freshness values and authenticators of the frames ``auth`` covers."""

    __slots__ = ("_auth_frames", "_codec", "_counters", "_modulo", "auth")

    def __init__(self, codec: Codec, auth: AuthSender | None = None) -> None:
        self._codec = codec
        self._counters: dict[str, int] = {}
        self._modulo = {name: spec.e2e.counter_modulo for name, spec in codec.frames.items()}
        self.auth = auth
        self._auth_frames = frozenset(name for name, spec in codec.frames.items()
                                      if auth is not None and auth.covers(spec.frame_id))

    def encode(self, frame: str, signals: Mapping[str, float], timestamp_s: float) -> can.Message:
        """Frame ``frame`` with the next counter (``codec.encode``'s errors pass through; the
        counter advances only when the frame was built, modulo the frame's profile)."""
        counter = self._counters.get(frame, 0)
        msg = self._codec.encode(frame, signals, counter, timestamp_s)
        auth = self.auth
        if auth is not None and frame in self._auth_frames:
            msg.data = bytearray(auth.protect(msg.arbitration_id, bytes(msg.data), timestamp_s))
        self._counters[frame] = (counter + 1) % self._modulo[frame]
        return msg

    def counter(self, frame: str) -> int:
        """The counter the next ``encode`` of ``frame`` will use."""
        return self._counters.get(frame, 0)


class CounterVerdict(IntEnum):
    """What the alive counter says about one received frame."""

    IN_SEQUENCE = 0     # step 1
    LOST = 1            # step 2..max_delta: used, but frames were lost in between
    SYNC = 2            # first frame after (re)start: synchronises only, unless use_first
    REPEATED = 3        # step 0: frozen or replayed counter
    WRONG_SEQUENCE = 4  # step > max_delta: resynchronises on this frame


class AliveCounterCheck:
    """Receiver-side counter state of one frame (module docstring)."""

    __slots__ = ("last", "max_delta", "modulo", "synced")

    def __init__(self, max_delta: int, modulo: int = COUNTER_MODULO) -> None:
        if modulo not in (PROFILE2.counter_modulo, PROFILE5.counter_modulo):
            raise ValueError(f"counter modulo {modulo}: must be {PROFILE2.counter_modulo} (profile 2) or "
                             f"{PROFILE5.counter_modulo} (profile 5)")
        if not 1 <= max_delta < modulo:
            raise ValueError(f"max_delta {max_delta}: must be 1..{modulo - 1}")
        self.max_delta = max_delta
        self.modulo = modulo
        self.last = 0
        self.synced = False

    def reset(self) -> None:
        """Forget the sequence (after a timeout): the next frame only synchronises."""
        self.synced = False

    def check(self, counter: int) -> CounterVerdict:
        if not self.synced:
            self.synced = True
            self.last = counter
            return CounterVerdict.SYNC
        delta = (counter - self.last) % self.modulo
        if delta == 0:
            return CounterVerdict.REPEATED
        self.last = counter
        if delta > self.max_delta:
            return CounterVerdict.WRONG_SEQUENCE
        return CounterVerdict.IN_SEQUENCE if delta == 1 else CounterVerdict.LOST


class FrameRateCheck:
    """Token bucket of one frame ID on bus timestamps (module docstring). ``take`` once per received
    frame, oldest first; False when the frame is over the ID's budget."""

    __slots__ = ("burst", "cycle_s", "last_s", "tokens")

    def __init__(self, cycle_s: float, burst_frames: float) -> None:
        if not cycle_s > 0:
            raise ValueError(f"cycle time {cycle_s!r} s: must be > 0")
        if not burst_frames >= 1:
            raise ValueError(f"burst_frames {burst_frames!r}: must be >= 1")
        self.cycle_s = cycle_s
        self.burst = float(burst_frames)
        self.tokens = self.burst
        self.last_s = -math.inf

    def reset(self) -> None:
        """A full bucket (after a silence or a restart)."""
        self.tokens = self.burst
        self.last_s = -math.inf

    def take(self, timestamp_s: float) -> bool:
        elapsed_s = timestamp_s - self.last_s
        if elapsed_s > 0.0:
            tokens = self.tokens + elapsed_s / self.cycle_s
            self.tokens = tokens if tokens < self.burst else self.burst
            self.last_s = timestamp_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False
