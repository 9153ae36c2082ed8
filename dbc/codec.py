"""Encode and decode the frames of a DBC of the wire contract with AUTOSAR E2E protection.

One job: turn physical signal values into CAN frames and back, exactly as the wire
contract (``savgs.dbc``, the quarter car on classic CAN; ``savgs_fd.dbc``, the full car on
CAN FD; DESIGN.md §5) says. Scaling and packing are cantools'. The E2E protection depends on
the frame's length (``dbc.e2e``): AUTOSAR profile 2 up to 8 bytes — CRC-8/H2F in byte 0 over
bytes 1..DLC-1 followed by ``DataIDList[counter]``, 4-bit alive counter in byte 1 bits 0-3, the
layout of ``cantools.autosar.end_to_end.compute_profile2_crc`` — and profile 5 beyond — CRC-16
in bytes 0-1 (low byte first) over bytes 2..DLC-1 and the 16-bit data ID, 8-bit counter in
byte 2, the layout of ``compute_profile5_crc``. The CRCs come from ``fastcrc`` (compiled)
instead of cantools' ``crccheck`` (bit-serial Python: 4.4 µs per frame here against 0.05 µs,
a third of a daemon cycle). Tests hold the two equal on random payloads and data IDs
(tests/test_dbc.py, tests/test_fd_wire.py).

Data IDs. Profile 2 does not transmit the data ID: sender and receiver share a 16-entry
``DataIDList`` per frame, indexed by the counter. The list is part of the contract and sits
in the DBC as the frame attribute ``E2EDataIdBase``: ``DataIDList[c] = base + c``. The
bases are 0x10 SAVGS_CMD, 0x20 BODY_ACC, 0x30 WHEEL_NODE, 0x40 ACT_DRIVE,
0x50 SAVGS_STATUS, so no two frames share a data ID for any counter value and a frame
received under the wrong ID fails its CRC. Profile 5 has one 16-bit data ID per frame, the
frame attribute ``E2EDataId``; ``FrameSpec.data_ids[c]`` is the data ID used with counter c
for both profiles. A DBC message is given to cantools by its data ID (an ``int``), not as a
``Message``: cantools only reads data IDs from ARXML.

CAN FD. A frame is CAN FD when the DBC says so (``VFrameFormat`` ``StandardCAN_FD``); its
length is one of the FD lengths (0..8, 12, 16, 20, 24, 32, 48, 64 bytes) and ``CANFD_BRS``
says whether it is sent with bit-rate switch. ``encode`` builds such frames as
``can.Message(is_fd=True, bitrate_switch=...)``. A frame may reserve bytes for a SecOC-style
authenticator (attributes ``SecOCReservedByte`` and ``SecOCReservedLength``): no signal may
use them and the encoder leaves them 0.

Encoding refuses rather than alters: a value outside the signal's physical range (the DBC
min/max), a NaN, a missing or unknown signal, or a counter outside the profile's range
raises ``EncodeError`` naming the frame and the signal; the sender clamps first. Inside the
range cantools rounds the raw value half to even (Python ``round``). Decoding never raises on
what arrives from a bus: unknown IDs, a wrong DLC, extended, remote or error frames, an FD
frame where the contract has a classic one or the reverse, come back as a ``Decoded`` with
``error`` set. A frame whose ``crc_ok`` is false, or that has ``error`` or ``out_of_range``
set, must not be used (DESIGN.md §5).

Imports nothing of the project (DESIGN.md §2).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from dbc.e2e import PROFILE2, E2EProfile, data_id_list, profile_for_dlc

# The wire contract shipped beside this module.
DEFAULT_DBC_PATH = Path(__file__).with_name("savgs.dbc")

# E2E signals (dbc.e2e has the layouts of profiles 2 and 5).
CRC_SIGNAL = "E2E_CRC"
COUNTER_SIGNAL = "E2E_Counter"
DATA_ID_MAX = PROFILE2.data_id_max
# Smallest frame profile 2 can protect: CRC byte + counter byte.
E2E_MIN_DLC = PROFILE2.min_dlc

# DBC frame attribute carrying DataIDList[0] of a profile 2 frame; DataIDList[c] = base + c.
DATA_ID_BASE_ATTRIBUTE = "E2EDataIdBase"
# DBC frame attribute carrying the 16-bit data ID of a profile 5 frame.
DATA_ID_ATTRIBUTE = "E2EDataId"
# DBC frame attributes of the bytes reserved for a SecOC authenticator (start byte, length).
SECOC_BYTE_ATTRIBUTE = "SecOCReservedByte"
SECOC_LENGTH_ATTRIBUTE = "SecOCReservedLength"
# DBC frame attribute: 1 = CAN FD frame sent with bit-rate switch (cantools' writer default).
BRS_ATTRIBUTE = "CANFD_BRS"

# 11-bit identifiers only (DESIGN.md §5); classic CAN up to 8 bytes, CAN FD the lengths of
# its DLC codes 0..15 (ISO 11898-1:2015).
CLASSIC_CAN_MAX_DLC = 8
FD_LENGTHS = frozenset((*range(CLASSIC_CAN_MAX_DLC + 1), 12, 16, 20, 24, 32, 48, 64))
STANDARD_ID_MAX = 0x7FF

MS_PER_S = 1000.0
# Half a quantisation step: the rounding margin of a raw value.
HALF = 0.5

SignalValues = Mapping[str, float]


class DbcError(ValueError):
    """The DBC is missing, unreadable or breaks the contract; names the file."""


class EncodeError(ValueError):
    """A frame cannot be encoded as asked; names the frame and, if any, the signal."""

    def __init__(self, frame: str, signal: str | None, message: str) -> None:
        self.frame, self.signal = frame, signal
        where = f"{frame}.{signal}" if signal else frame
        super().__init__(f"cannot encode {where}: {message}")


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """What the contract says about one frame (read once from the DBC)."""

    name: str
    frame_id: int
    dlc: int
    cycle_time_s: float | None
    senders: tuple[str, ...]
    data_ids: tuple[int, ...]  # the data ID used with each counter value (16 or 256 entries)
    ranges: Mapping[str, tuple[float, float]]  # physical [min, max] per payload signal
    fd: bool = False             # CAN FD frame
    brs: bool = False            # CAN FD with bit-rate switch
    e2e: E2EProfile = PROFILE2   # profile 2 up to 8 bytes, profile 5 beyond
    secoc_reserved: tuple[int, int] | None = None  # (first byte, length) kept for a SecOC authenticator

    @property
    def signal_names(self) -> tuple[str, ...]:
        """Payload signals in DBC order (the E2E CRC and counter excluded)."""
        return tuple(self.ranges)


class Decoded(NamedTuple):
    """Result of decoding one received frame.

    ``name`` is None for an unknown ID; ``signals`` holds physical values of the payload
    signals (E2E CRC and counter excluded) and is empty when ``error`` is set; it is filled
    even when ``crc_ok`` is false (for logs), but such values must not be used.
    """

    name: str | None
    signals: dict[str, float]
    counter: int | None
    crc_ok: bool
    error: str | None = None
    out_of_range: tuple[str, ...] = ()

    @property
    def usable(self) -> bool:
        """True if nothing is wrong with this frame on its own (counter and timeout
        checks across frames are the receiver's job)."""
        return self.error is None and self.crc_ok and not self.out_of_range


class _Frame:
    """Per-frame cache so encode/decode do no look-ups by name or attribute."""

    __slots__ = ("bounds", "counter_byte", "counter_mask", "crc", "crc_bytes", "data_ids", "decode", "decode_bounds",
                 "dlc", "e2e", "fd", "keys", "message", "name", "spec")

    def __init__(self, message: DbcMessage, spec: FrameSpec) -> None:
        self.message = message
        self.spec = spec
        self.name, self.dlc, self.fd, self.e2e = spec.name, spec.dlc, spec.fd, spec.e2e
        # the profile's layout as plain attributes: the decode path reads them for every frame
        self.counter_byte, self.counter_mask = spec.e2e.counter_byte, spec.e2e.counter_mask
        self.crc, self.crc_bytes = spec.e2e.crc, spec.e2e.crc_bytes
        self.decode = message.decode_simple
        self.data_ids = spec.data_ids
        self.keys = frozenset(spec.ranges)
        self.bounds = tuple((name, lo, hi) for name, (lo, hi) in spec.ranges.items())
        # A received raw value is in range if some in-range physical value rounds to it:
        # widen by half a quantisation step so raw*scale float noise at the ends is no fault.
        # Only signals whose raw field can encode a value outside that are checked (a 1-bit
        # flag of range [0, 1] cannot be out of range): the decode runs for every frame received.
        by_name = {sig.name: sig for sig in message.signals}
        bounds = []
        for name, lo, hi in self.bounds:
            sig = by_name[name]
            half = HALF * abs(sig.scale)
            reach_lo, reach_hi = _physical_reach(sig)
            if reach_lo < lo - half or reach_hi > hi + half:
                bounds.append((name, lo - half, hi + half))
        self.decode_bounds = tuple(bounds)


class Codec:
    """Encoder/decoder for one loaded DBC (normally ``savgs.dbc``)."""

    def __init__(self, database: Database, source: str = "<database>") -> None:
        self._database = database
        self._source = source
        by_name: dict[str, _Frame] = {}
        for message in database.messages:
            frame = _Frame(message, _frame_spec(message, source))
            by_name[message.name] = frame
        self._by_name = by_name
        self._by_id = {f.spec.frame_id: f for f in by_name.values()}
        self._specs = MappingProxyType({name: f.spec for name, f in by_name.items()})

    @property
    def database(self) -> Database:
        """The cantools database (read-only use: bus-load, dumps, choices)."""
        return self._database

    @property
    def source(self) -> str:
        """Where the DBC came from (a path, or ``<database>``)."""
        return self._source

    @property
    def frames(self) -> Mapping[str, FrameSpec]:
        """Every frame of the contract by name, in DBC order."""
        return self._specs

    def frame(self, name: str) -> FrameSpec:
        """The spec of frame ``name``; ``EncodeError`` if the contract has none."""
        return self._frame(name).spec

    def choices(self, frame: str, signal: str) -> dict[int, str]:
        """The value table (VAL_) of a signal, e.g. ``{0: 'INIT', 1: 'ACTIVE', ...}``."""
        try:
            sig = self._frame(frame).message.get_signal_by_name(signal)
        except KeyError:
            raise EncodeError(frame, signal, "no such signal") from None
        return {int(k): str(v) for k, v in (sig.choices or {}).items()}

    def encode_data(self, name: str, signals: SignalValues, counter: int) -> bytes:
        """Payload of frame ``name`` from physical ``signals`` and alive ``counter``,
        E2E CRC applied. Raises ``EncodeError`` instead of clamping."""
        return self._encode(self._frame(name), signals, counter)

    def encode(self, name: str, signals: SignalValues, counter: int,
               timestamp_s: float = 0.0) -> can.Message:
        """``encode_data`` wrapped in an 11-bit ``can.Message``: classic CAN, or CAN FD (with the
        frame's bit-rate switch) where the DBC says so."""
        frame = self._frame(name)
        spec = frame.spec
        return can.Message(timestamp=timestamp_s, arbitration_id=spec.frame_id, is_extended_id=False,
                           is_fd=spec.fd, bitrate_switch=spec.brs, data=self._encode(frame, signals, counter))

    def _encode(self, frame: _Frame, signals: SignalValues, counter: int) -> bytes:
        name = frame.spec.name
        if signals.keys() != frame.keys:
            raise _key_error(frame, signals)
        try:
            counter = operator.index(counter)
        except TypeError:
            raise EncodeError(name, COUNTER_SIGNAL, f"must be an integer, got {counter!r}") from None
        modulo = frame.e2e.counter_modulo
        if not 0 <= counter < modulo:
            raise EncodeError(name, COUNTER_SIGNAL, f"must be 0..{modulo - 1}, got {counter}")
        values: dict[str, Any] = {CRC_SIGNAL: 0, COUNTER_SIGNAL: counter}
        for sig, lo, hi in frame.bounds:
            value = signals[sig]
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise EncodeError(name, sig, f"must be a number, got {value!r}") from None
            if not lo <= value <= hi:  # also catches NaN
                raise EncodeError(name, sig, f"{value!r} outside the physical range [{lo}, {hi}]")
            values[sig] = value
        payload = frame.message.encode(values, scaling=True, padding=False, strict=False)
        # The DLC holds the profile's CRC and counter bytes (checked when the DBC is loaded).
        return frame.e2e.protect(payload, frame.data_ids[counter])

    def decode(self, msg: can.Message) -> Decoded:
        """Decode a received message; problems are reported in the result, never raised."""
        if msg.is_error_frame:
            return Decoded(None, {}, None, False, "error frame")
        frame = self._by_id.get(msg.arbitration_id)
        if frame is None or msg.is_extended_id:
            kind = "extended" if msg.is_extended_id else "standard"
            return Decoded(None, {}, None, False, f"unknown {kind} frame ID 0x{msg.arbitration_id:X}")
        if msg.is_remote_frame:
            return Decoded(frame.name, {}, None, False, "remote frame")
        if msg.is_fd != frame.fd:
            what = "CAN FD frame on a classic CAN contract" if msg.is_fd else "classic CAN frame on a CAN FD contract"
            return Decoded(frame.name, {}, None, False, what)
        data = msg.data
        if msg.dlc != frame.dlc or len(data) != frame.dlc:
            return Decoded(frame.name, {}, None, False,
                           f"DLC {msg.dlc} ({len(data)} data bytes), expected {frame.dlc}")
        return self._decode_checked(frame, bytes(data))

    def decode_data(self, frame_id: int, data: bytes) -> Decoded:
        """Decode a raw payload of standard frame ``frame_id`` (same reporting as ``decode``)."""
        frame = self._by_id.get(frame_id)
        if frame is None:
            return Decoded(None, {}, None, False, f"unknown standard frame ID 0x{frame_id:X}")
        if len(data) != frame.spec.dlc:
            return Decoded(frame.spec.name, {}, None, False,
                           f"DLC {len(data)}, expected {frame.spec.dlc}")
        return self._decode_checked(frame, bytes(data))

    def _decode_checked(self, frame: _Frame, data: bytes) -> Decoded:
        counter = data[frame.counter_byte] & frame.counter_mask
        stored = data[0] if frame.crc_bytes == 1 else int.from_bytes(data[:frame.crc_bytes], "little")
        crc_ok = stored == frame.crc(data, frame.data_ids[counter])
        signals = frame.decode(data, decode_choices=False, scaling=True)
        del signals[CRC_SIGNAL], signals[COUNTER_SIGNAL]
        bad: tuple[str, ...] = ()
        for sig, lo, hi in frame.decode_bounds:
            if not lo <= signals[sig] <= hi:
                bad += (sig,)
        return Decoded(frame.name, signals, counter, crc_ok, None, bad)

    def _frame(self, name: str) -> _Frame:
        try:
            return self._by_name[name]
        except KeyError:
            known = ", ".join(self._by_name)
            raise EncodeError(name, None, f"no such frame in {self._source} (known: {known})") from None


def _physical_reach(sig: Any) -> tuple[float, float]:
    """The physical values a signal's raw field can carry (its bit length, sign, scale, offset)."""
    if sig.is_signed:
        raw_lo, raw_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        raw_lo, raw_hi = 0, (1 << sig.length) - 1
    ends = (raw_lo * sig.scale + sig.offset, raw_hi * sig.scale + sig.offset)
    return min(ends), max(ends)


def load_database(path: str | Path = DEFAULT_DBC_PATH) -> Database:
    """Read a DBC file with cantools' strict checks; ``DbcError`` names the file."""
    p = Path(path)
    if not p.is_file():
        raise DbcError(f"{p}: DBC file not found")
    try:
        db = cantools.database.load_file(str(p), database_format="dbc", strict=True)
    except (OSError, UnicodeDecodeError) as exc:
        raise DbcError(f"{p}: cannot read DBC: {exc}") from None
    except cantools.Error as exc:  # base of every cantools parse / strict-check error
        raise DbcError(f"{p}: invalid DBC: {exc}") from None
    if not isinstance(db, Database) or not db.messages:
        raise DbcError(f"{p}: DBC defines no CAN frames")
    return db


def load_codec(path: str | Path = DEFAULT_DBC_PATH) -> Codec:
    """Load a DBC and build its codec; ``DbcError`` on anything wrong with the file."""
    return Codec(load_database(path), str(path))


def _frame_spec(message: DbcMessage, source: str) -> FrameSpec:
    """Check one DBC message against the contract rules and describe it."""
    where = f"{source}: frame {message.name}"
    if message.is_extended_frame or message.frame_id > STANDARD_ID_MAX:
        raise DbcError(f"{where}: not an 11-bit identifier")
    e2e = profile_for_dlc(message.length)
    if message.is_fd:
        if message.length not in FD_LENGTHS or message.length < e2e.min_dlc:
            raise DbcError(f"{where}: DLC {message.length} is not a CAN FD length with room for E2E "
                           f"(lengths: {', '.join(map(str, sorted(FD_LENGTHS)))})")
    elif not E2E_MIN_DLC <= message.length <= CLASSIC_CAN_MAX_DLC:
        raise DbcError(f"{where}: DLC {message.length} is not classic CAN with room for E2E")
    if message.is_multiplexed():
        raise DbcError(f"{where}: multiplexed frames are not part of the contract")
    _check_e2e_layout(message, e2e, where)
    data_ids = _data_ids(message, e2e, where)
    secoc = _secoc_reserved(message, where)
    ranges: dict[str, tuple[float, float]] = {}
    for sig in message.signals:
        if sig.name in (CRC_SIGNAL, COUNTER_SIGNAL):
            continue
        if sig.minimum is None or sig.maximum is None:
            raise DbcError(f"{where}: signal {sig.name} has no physical range")
        _check_range_encodable(sig, where)
        ranges[sig.name] = (float(sig.minimum), float(sig.maximum))
    cycle_ms = message.cycle_time
    return FrameSpec(name=message.name, frame_id=message.frame_id, dlc=message.length,
                     cycle_time_s=cycle_ms / MS_PER_S if cycle_ms else None,
                     senders=tuple(message.senders), data_ids=data_ids,
                     ranges=MappingProxyType(ranges), fd=bool(message.is_fd),
                     brs=bool(message.is_fd) and _attribute(message, BRS_ATTRIBUTE) != 0,
                     e2e=e2e, secoc_reserved=secoc)


def _data_ids(message: DbcMessage, e2e: E2EProfile, where: str) -> tuple[int, ...]:
    """Profile 2: DataIDList from ``E2EDataIdBase``; profile 5: the one ``E2EDataId``."""
    if e2e is PROFILE2:
        base = _attribute(message, DATA_ID_BASE_ATTRIBUTE)
        base_max = DATA_ID_MAX - (e2e.counter_modulo - 1)
        if base is None or not 0 <= base <= base_max:
            raise DbcError(f"{where}: needs attribute {DATA_ID_BASE_ATTRIBUTE} in 0..{base_max}")
        return data_id_list(base)
    data_id = _attribute(message, DATA_ID_ATTRIBUTE)
    if data_id is None or not 0 <= data_id <= e2e.data_id_max:
        raise DbcError(f"{where}: E2E profile {e2e.number} needs attribute {DATA_ID_ATTRIBUTE} "
                       f"in 0..{e2e.data_id_max}")
    return (data_id,) * e2e.counter_modulo


def _secoc_reserved(message: DbcMessage, where: str) -> tuple[int, int] | None:
    """The bytes kept for a SecOC authenticator: inside the frame, used by no signal."""
    length = _attribute(message, SECOC_LENGTH_ATTRIBUTE)
    if not length:
        return None
    first = _attribute(message, SECOC_BYTE_ATTRIBUTE) or 0
    if first + length > message.length:
        raise DbcError(f"{where}: SecOC bytes {first}..{first + length - 1} outside DLC {message.length}")
    lo, hi = 8 * first, 8 * (first + length)
    for sig in message.signals:
        if sig.byte_order != "little_endian":
            raise DbcError(f"{where}: signal {sig.name}: only Intel byte order is part of the contract")
        if sig.start < hi and lo < sig.start + sig.length:
            raise DbcError(f"{where}: signal {sig.name} uses the SecOC bytes {first}..{first + length - 1}")
    return first, length


def _check_e2e_layout(message: DbcMessage, e2e: E2EProfile, where: str) -> None:
    """The CRC must be all of bytes 0..crc_bytes-1 and the counter the low bits of its byte."""
    expected = {CRC_SIGNAL: (0, 8 * e2e.crc_bytes), COUNTER_SIGNAL: (8 * e2e.counter_byte, e2e.counter_bits)}
    for name, (start, length) in expected.items():
        try:
            sig = message.get_signal_by_name(name)
        except KeyError:
            raise DbcError(f"{where}: E2E profile {e2e.number} needs signal {name}") from None
        if (sig.start, sig.length, sig.byte_order, sig.is_signed) != (start, length, "little_endian", False):
            raise DbcError(f"{where}: {name} must be unsigned {start}|{length}@1+")
        if (sig.scale, sig.offset) != (1, 0):
            raise DbcError(f"{where}: {name} must be unscaled")


def _check_range_encodable(sig: Any, where: str) -> None:
    """The physical [min, max] must map into the raw integer range of the signal."""
    lo_raw = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi_raw = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    for value in (sig.minimum, sig.maximum):
        raw = sig.conversion.numeric_scaled_to_raw(value)
        if not (math.isfinite(raw) and lo_raw <= raw <= hi_raw):
            raise DbcError(f"{where}: signal {sig.name} range [{sig.minimum}, {sig.maximum}] "
                           f"does not fit its {sig.length}-bit raw value")


def _attribute(message: DbcMessage, name: str) -> int | None:
    attrs = message.dbc.attributes if message.dbc is not None else {}
    attr = attrs.get(name)
    return None if attr is None else int(attr.value)


def _key_error(frame: _Frame, signals: SignalValues) -> EncodeError:
    missing = sorted(frame.keys - signals.keys())
    unknown = sorted(signals.keys() - frame.keys)
    name = frame.spec.name
    if missing:
        return EncodeError(name, missing[0], f"missing (needs {', '.join(frame.spec.signal_names)})")
    return EncodeError(name, unknown[0], f"unknown signal (known: {', '.join(frame.spec.signal_names)})")
