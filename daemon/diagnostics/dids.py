"""Data identifiers the server reads (ReadDataByIdentifier) and writes (WriteDataByIdentifier):
their byte layouts, big-endian as ISO 14229-1 sends numbers, and the codecs of both ends.

One job: turn the ECU's identity and a loop snapshot (handoff.py) into DID payloads, and
payloads back into values (the tester's side: tests, ``savgs uds``). DID numbers come from
config (``diagnostics.dids``).

DID (shipped number): payload
- 0xF187 part number, 0xF189 software version (the installed package's), 0xF18C serial number: ASCII.
- controller_sha256: 32 bytes per corner (network order), sha256 of its controller artifact file.
- config_sha256: 4 x 32 bytes, sha256 of the daemon YAML, network YAML, DBC and bus YAML.
- ecu_state: u32 cycles, then per corner: 2 ASCII (its name), u8 state (INIT 0, ACTIVE 1,
  DEGRADED 2, SAFE 3), u32 state transitions.
- timing_p99: u16 wake-up lateness p99 us, u16 its max us, u16 sensor-to-command p99 us (the
  last 1 s window, as SAVGS_STATUS carries them), u32 overruns.
- fault_counters: u32 internal faults, u32 clock faults, u32 drive-fault cycles, then per input
  frame (ECU input order) u32 timeouts, CRC, counter, range, format and time faults.
- cal_exo_angle: u16, 0.01 deg per bit: θ_SL^(e). cal_*_cycles: u16 cycles (N, R, M, I).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass
from pathlib import Path

from daemon.diagnostics.handoff import Snapshot

SHA256_BYTES = 32
CORNER_NAME_BYTES = 2
U16_MAX = 0xFFFF
U32_MAX = 0xFFFFFFFF
EXO_ANGLE_DEG_PER_BIT = 0.01
STATE_HEADER = struct.Struct(">I")
STATE_CORNER = struct.Struct(">2sBI")
TIMING = struct.Struct(">HHHI")
FAULT_HEADER = struct.Struct(">III")
FAULT_INPUT = struct.Struct(">6I")
CAL_U16 = struct.Struct(">H")
INPUT_FAULT_FIELDS = ("timeouts", "crc", "counter", "range", "format", "time")


def file_sha256(path: str | Path | None) -> bytes:
    """sha256 of a file's bytes; 32 zero bytes when there is no such file."""
    if path is None or not Path(path).is_file():
        return bytes(SHA256_BYTES)
    return hashlib.sha256(Path(path).read_bytes()).digest()


@dataclass(frozen=True)
class Identity:
    """What the ECU says about itself; fixed for a run (computed before the loop starts)."""

    part_number: str
    software_version: str
    serial_number: str
    corner_names: tuple[str, ...]
    controller_sha256: tuple[bytes, ...]      # per corner
    config_sha256: tuple[bytes, ...]          # daemon YAML, network YAML, DBC, bus YAML


def _u16(x: float) -> int:
    return max(0, min(U16_MAX, round(x)))


def _u32(x: int) -> int:
    return max(0, min(U32_MAX, int(x)))


def ecu_state(identity: Identity, snap: Snapshot) -> bytes:
    out = [STATE_HEADER.pack(_u32(snap.header["cycles"]))]
    for name, c in zip(identity.corner_names, snap.corners, strict=True):
        out.append(STATE_CORNER.pack(name.encode("ascii"), c.state, _u32(c.transitions)))
    return b"".join(out)


def timing_p99(snap: Snapshot) -> bytes:
    t = snap.timing
    return TIMING.pack(_u16(t["wake_late_p99_us"]), _u16(t["wake_late_max_us"]), _u16(t["sensor_to_cmd_p99_us"]),
                       _u32(snap.header["overruns"]))


def fault_counters(snap: Snapshot) -> bytes:
    h = snap.header
    out = [FAULT_HEADER.pack(_u32(h["internal_faults"]), _u32(h["clock_faults"]), _u32(h["drive_fault_cycles"]))]
    out += [FAULT_INPUT.pack(*(_u32(getattr(s, f)) for f in INPUT_FAULT_FIELDS)) for s in snap.inputs]
    return b"".join(out)


def encode_exo_angle(deg: float) -> bytes:
    return CAL_U16.pack(_u16(deg / EXO_ANGLE_DEG_PER_BIT))


def decode_exo_angle(payload: bytes) -> float:
    return CAL_U16.unpack(payload)[0] * EXO_ANGLE_DEG_PER_BIT


def encode_cycles(n: int) -> bytes:
    return CAL_U16.pack(_u16(n))


def decode_cycles(payload: bytes) -> int:
    return CAL_U16.unpack(payload)[0]


# ----------------------------------------------------------------------------- tester side

def decode_ecu_state(payload: bytes) -> dict[str, object]:
    (cycles,) = STATE_HEADER.unpack_from(payload, 0)
    corners = {}
    for off in range(STATE_HEADER.size, len(payload), STATE_CORNER.size):
        name, state, transitions = STATE_CORNER.unpack_from(payload, off)
        corners[name.decode("ascii")] = {"state": state, "transitions": transitions}
    return {"cycles": cycles, "corners": corners}


def decode_timing_p99(payload: bytes) -> dict[str, int]:
    wake_p99, wake_max, s2c_p99, overruns = TIMING.unpack(payload)
    return {"wake_late_p99_us": wake_p99, "wake_late_max_us": wake_max, "sensor_to_cmd_p99_us": s2c_p99,
            "overruns": overruns}


def decode_fault_counters(payload: bytes, input_names: tuple[str, ...]) -> dict[str, object]:
    internal, clock, drive = FAULT_HEADER.unpack_from(payload, 0)
    inputs = {}
    for i, name in enumerate(input_names):
        values = FAULT_INPUT.unpack_from(payload, FAULT_HEADER.size + i * FAULT_INPUT.size)
        inputs[name] = dict(zip(INPUT_FAULT_FIELDS, values, strict=True))
    return {"internal_faults": internal, "clock_faults": clock, "drive_fault_cycles": drive, "inputs": inputs}
