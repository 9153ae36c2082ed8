"""The wire contract: savgs.dbc and the codec (DESIGN.md §5, AUTOSAR E2E profile 2)."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc, compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc.codec import DEFAULT_DBC_PATH, Codec, DbcError, EncodeError, load_codec, load_database
from dbc.e2e import COUNTER_MODULO, AliveCounterCheck, CounterVerdict, E2ESender, next_counter, profile2_crc

# A typical in-range value set per frame (physical units as in the signal names).
EXAMPLES: dict[str, dict[str, float]] = {
    "SAVGS_CMD": {"Mode": 1, "SlSpeedCmd_radps": -3.2107, "SlAngleCmd_rad": 1.5708},
    "BODY_ACC": {"SprungAccZ_mps2": -7.4031},
    "WHEEL_NODE": {"UnsprungAccZ_mps2": 123.457, "SuspDeflection_m": -0.0312347},
    "ACT_DRIVE": {"SlAngle_rad": 2.0944, "SlSpeed_radps": 12.3456, "DriveEnabled": 1,
                  "TorqueLimited": 0, "PowerLimited": 1, "SpeedLimited": 0, "OverTemp": 0,
                  "DriveFault": 0},
    "SAVGS_STATUS": {"State": 2, "TimeoutBodyAcc": 0, "TimeoutWheel": 1, "TimeoutActDrive": 0,
                     "CrcFailBodyAcc": 1, "CrcFailWheel": 0, "CrcFailActDrive": 0,
                     "CounterFailBodyAcc": 0, "CounterFailWheel": 0, "CounterFailActDrive": 1,
                     "RangeFailBodyAcc": 0, "RangeFailWheel": 0, "RangeFailActDrive": 0,
                     "CmdClamped": 1, "WakeLateP99_us": 70, "WakeLateMax_us": 9400,
                     "SensorToCmdP99_us": 150, "OverrunCount": 201},
    "SAVGS_DIAG": {"DriveFault": 1, "Masquerade": 0, "Overrun": 1, "OwnStall": 0, "FormatFailBodyAcc": 0,
                   "FormatFailWheel": 1, "FormatFailActDrive": 0, "RateFailBodyAcc": 1, "RateFailWheel": 0,
                   "RateFailActDrive": 0, "PlausFailBodyAcc": 0, "PlausFailWheel": 0, "PlausFailActDrive": 1},
}
EXPECTED_IDS = {"SAVGS_CMD": 0x080, "BODY_ACC": 0x100, "WHEEL_NODE": 0x110, "ACT_DRIVE": 0x120,
                "SAVGS_STATUS": 0x300, "SAVGS_DIAG": 0x301}
# AUTOSAR SWS CRC library check values of CRC8H2F (the profile 2 CRC): data -> CRC.
CRC8H2F_CHECK = {"00000000": 0x12, "F20183": 0xC2, "0FAA0055": 0xC6, "00FF5511": 0x77,
                 "3322 55AABBCCDDEEFF": 0x11, "926B55": 0x33, "FFFFFFFF": 0x6C}


@pytest.fixture(scope="module")
def codec() -> Codec:
    return load_codec()


def _scale(codec: Codec, frame: str, signal: str) -> float:
    return codec.database.get_message_by_name(frame).get_signal_by_name(signal).scale


def _raw(codec: Codec, frame: str, data: bytes, signal: str) -> int:
    return codec.database.get_message_by_name(frame).decode(data, scaling=False)[signal]


# --- the DBC itself --------------------------------------------------------------------

def test_cantools_dump_reads_the_dbc() -> None:
    exe = Path(sys.executable).with_name("cantools")
    cmd = [str(exe)] if exe.exists() else [shutil.which("cantools") or "cantools"]
    out = subprocess.run([*cmd, "dump", str(DEFAULT_DBC_PATH)], capture_output=True, text=True,
                         timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    for name in EXPECTED_IDS:
        assert name in out.stdout


def test_contract_frames_ids_and_smallest_dlc(codec: Codec) -> None:
    specs = codec.frames
    assert {n: s.frame_id for n, s in specs.items()} == EXPECTED_IDS
    for name, spec in specs.items():
        msg = codec.database.get_message_by_name(name)
        assert not msg.is_extended_frame and not msg.is_fd
        used_bits = max(s.start + s.length for s in msg.signals)
        assert spec.dlc == math.ceil(used_bits / 8), f"{name}: DLC is not the smallest that fits"
        assert spec.cycle_time_s is not None
        assert all(s.comment for s in msg.signals), f"{name}: every signal needs a comment"
    assert specs["SAVGS_STATUS"].cycle_time_s == pytest.approx(0.010)
    assert specs["SAVGS_DIAG"].cycle_time_s == pytest.approx(0.010)
    assert {s.cycle_time_s for n, s in specs.items() if n not in ("SAVGS_STATUS", "SAVGS_DIAG")} == {0.001}
    nodes = {n.name for n in codec.database.nodes}
    assert {"SAVGS_ECU", "BODY_ACC_NODE", "WHEEL_NODE", "ACT_DRIVE_NODE"} <= nodes


def test_data_id_lists_are_disjoint(codec: Codec) -> None:
    seen: set[int] = set()
    for spec in codec.frames.values():
        assert len(spec.data_ids) == COUNTER_MODULO
        assert all(0 <= d <= 0xFF for d in spec.data_ids)
        assert seen.isdisjoint(spec.data_ids)
        seen.update(spec.data_ids)


def test_mode_value_table(codec: Codec) -> None:
    expected = {0: "INIT", 1: "ACTIVE", 2: "DEGRADED", 3: "SAFE"}
    assert codec.choices("SAVGS_CMD", "Mode") == expected
    assert codec.choices("SAVGS_STATUS", "State") == expected


def test_cantools_crc_is_autosar_crc8h2f() -> None:
    # compute_profile2_crc(p, id) covers p[1:] + [id]: feed a check vector through it.
    for hexdata, crc in CRC8H2F_CHECK.items():
        data = bytes.fromhex(hexdata.replace(" ", ""))
        assert compute_profile2_crc(b"\x00" + data[:-1], data[-1]) == crc


@settings(max_examples=500, deadline=None)
@given(payload=st.binary(min_size=2, max_size=8), data_id=st.integers(0, 255))
def test_codec_crc_is_cantools_profile2_crc(payload: bytes, data_id: int) -> None:
    # The codec's compiled CRC must be cantools' E2E profile 2 CRC, bit for bit.
    assert profile2_crc(payload, data_id) == compute_profile2_crc(payload, data_id)


def test_codec_frames_pass_cantools_e2e_check(codec: Codec) -> None:
    for name, signals in EXAMPLES.items():
        for counter in range(COUNTER_MODULO):
            data = codec.encode_data(name, signals, counter)
            assert check_profile2_crc(data, codec.frame(name).data_ids[counter])


# --- round trips and quantisation --------------------------------------------------------

def test_examples_cover_every_frame(codec: Codec) -> None:
    assert set(EXAMPLES) == set(codec.frames)
    for name, values in EXAMPLES.items():
        assert set(values) == set(codec.frame(name).signal_names)


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_round_trip_every_frame(codec: Codec, name: str) -> None:
    values = EXAMPLES[name]
    msg = codec.encode(name, values, counter=7, timestamp_s=12.5)
    assert isinstance(msg, can.Message)
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc) == (EXPECTED_IDS[name], False,
                                                                 codec.frame(name).dlc)
    assert msg.timestamp == 12.5
    out = codec.decode(msg)
    assert (out.name, out.counter, out.crc_ok, out.error, out.out_of_range) == (name, 7, True, None, ())
    assert out.usable
    assert set(out.signals) == set(values)
    for sig, value in values.items():
        step = _scale(codec, name, sig)
        assert out.signals[sig] == pytest.approx(round(value / step) * step, abs=1e-12)
        assert abs(out.signals[sig] - value) <= step / 2 + 1e-12


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_range_ends_round_trip_without_range_fault(codec: Codec, name: str) -> None:
    for end in (0, 1):
        values = {s: r[end] for s, r in codec.frame(name).ranges.items()}
        out = codec.decode(codec.encode(name, values, 0))
        assert out.usable, out
        for sig, value in values.items():
            assert out.signals[sig] == pytest.approx(value, abs=_scale(codec, name, sig))


def test_quantisation_rounds_half_to_even(codec: Codec) -> None:
    # Values exactly half-way between two raw steps (v / scale == n + 0.5 in floating
    # point, as cantools computes it) go to the even raw value, both up and down.
    cases = [("BODY_ACC", "SprungAccZ_mps2"), ("WHEEL_NODE", "UnsprungAccZ_mps2"),
             ("WHEEL_NODE", "SuspDeflection_m"), ("ACT_DRIVE", "SlSpeed_radps"),
             ("SAVGS_CMD", "SlSpeedCmd_radps")]
    checked_up = checked_down = 0
    for frame, sig in cases:
        step = _scale(codec, frame, sig)
        for n in range(-40, 40):
            value = (n + 0.5) * step
            if value / step != n + 0.5:
                continue  # not an exact half step in binary floating point
            values = {**EXAMPLES[frame], sig: value}
            raw = _raw(codec, frame, codec.encode_data(frame, values, 0), sig)
            assert raw % 2 == 0 and raw in (n, n + 1), (frame, sig, n, raw)
            checked_up += raw == n + 1
            checked_down += raw == n
    assert checked_up > 10 and checked_down > 10
    # Exact decimal case: 0.001 m/s^2 is half of the 0.002 step -> raw 0, not 1.
    data = codec.encode_data("BODY_ACC", {"SprungAccZ_mps2": 0.001}, 0)
    assert _raw(codec, "BODY_ACC", data, "SprungAccZ_mps2") == 0
    # Integer-scaled status figure: 15 us and 25 us at 10 us/bit both give raw 2.
    for us in (15, 25):
        values = {**EXAMPLES["SAVGS_STATUS"], "WakeLateP99_us": us}
        data = codec.encode_data("SAVGS_STATUS", values, 0)
        assert _raw(codec, "SAVGS_STATUS", data, "WakeLateP99_us") == 2


# --- E2E profile 2 ------------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_any_flipped_bit_fails_the_crc(codec: Codec, name: str) -> None:
    data = codec.encode_data(name, EXAMPLES[name], 5)
    frame_id = codec.frame(name).frame_id
    for bit in range(8 * len(data)):
        bad = bytearray(data)
        bad[bit // 8] ^= 1 << (bit % 8)
        out = codec.decode(can.Message(arbitration_id=frame_id, is_extended_id=False, data=bad))
        assert out.name == name and out.error is None
        assert not out.crc_ok and not out.usable, f"bit {bit} flip not detected"


def test_wrong_data_id_fails_the_crc(codec: Codec) -> None:
    data = codec.encode_data("WHEEL_NODE", EXAMPLES["WHEEL_NODE"], 3)
    # Masquerade: SAVGS_CMD has the same DLC; its data IDs differ, so the CRC fails.
    assert codec.frame("SAVGS_CMD").dlc == codec.frame("WHEEL_NODE").dlc
    out = codec.decode_data(codec.frame("SAVGS_CMD").frame_id, data)
    assert out.name == "SAVGS_CMD" and out.error is None and not out.crc_ok
    # Same payload, CRC applied with any data ID other than DataIDList[3]: rejected.
    good_id = codec.frame("WHEEL_NODE").data_ids[3]
    for data_id in (good_id ^ 0x01, good_id + 1, 0x00, 0xFF):
        forged = bytes(apply_profile2_crc(data, data_id))
        assert not codec.decode_data(0x110, forged).crc_ok


def test_receiver_with_other_data_ids_rejects(codec: Codec, tmp_path: Path) -> None:
    text = DEFAULT_DBC_PATH.read_text().replace('BA_ "E2EDataIdBase" BO_ 256 32;',
                                                'BA_ "E2EDataIdBase" BO_ 256 33;')
    path = tmp_path / "other_ids.dbc"
    path.write_text(text)
    other = load_codec(path)
    msg = codec.encode("BODY_ACC", EXAMPLES["BODY_ACC"], 9)
    assert codec.decode(msg).crc_ok
    assert not other.decode(msg).crc_ok


def test_counter_wraps_at_15(codec: Codec) -> None:
    counters = [0]
    for _ in range(2 * COUNTER_MODULO):
        counters.append(next_counter(counters[-1]))
    assert counters[15:18] == [15, 0, 1]
    assert max(counters) == 15
    payloads = set()
    for c in range(COUNTER_MODULO):
        data = codec.encode_data("BODY_ACC", EXAMPLES["BODY_ACC"], c)
        out = codec.decode_data(0x100, data)
        assert (out.counter, out.crc_ok) == (c, True)
        assert data[1] & 0x0F == c
        payloads.add(data)
    assert len(payloads) == COUNTER_MODULO
    for bad in (16, -1):
        with pytest.raises(EncodeError, match="E2E_Counter"):
            codec.encode_data("BODY_ACC", EXAMPLES["BODY_ACC"], bad)


# --- encode refuses, decode reports ----------------------------------------------------

@pytest.mark.parametrize(("frame", "signal", "value"), [
    ("BODY_ACC", "SprungAccZ_mps2", 50.0001),
    ("WHEEL_NODE", "SuspDeflection_m", -0.1501),
    ("ACT_DRIVE", "SlAngle_rad", -1e-6),
    ("SAVGS_CMD", "SlSpeedCmd_radps", 15.5),
    ("SAVGS_CMD", "SlAngleCmd_rad", math.nan),
    ("SAVGS_CMD", "Mode", 4),
    ("SAVGS_STATUS", "OverrunCount", 256),
])
def test_encode_out_of_range_raises_naming_frame_and_signal(codec: Codec, frame: str, signal: str,
                                                            value: float) -> None:
    values = {**EXAMPLES[frame], signal: value}
    with pytest.raises(EncodeError) as err:
        codec.encode(frame, values, 0)
    assert isinstance(err.value, ValueError)
    assert (err.value.frame, err.value.signal) == (frame, signal)
    assert frame in str(err.value) and signal in str(err.value)


def test_encode_rejects_bad_input(codec: Codec) -> None:
    with pytest.raises(EncodeError, match=r"SprungAccZ_mps2.*missing"):
        codec.encode("BODY_ACC", {}, 0)
    with pytest.raises(EncodeError, match="Typo"):
        codec.encode("BODY_ACC", {"SprungAccZ_mps2": 0.0, "Typo": 1.0}, 0)
    with pytest.raises(EncodeError, match="must be a number"):
        codec.encode("BODY_ACC", {"SprungAccZ_mps2": "1.0x"}, 0)
    with pytest.raises(EncodeError, match="NO_SUCH"):
        codec.encode("NO_SUCH", {}, 0)


def test_decode_reports_wrong_dlc_and_unknown_ids(codec: Codec) -> None:
    data = codec.encode_data("WHEEL_NODE", EXAMPLES["WHEEL_NODE"], 1)
    short = codec.decode(can.Message(arbitration_id=0x110, is_extended_id=False, data=data[:-1]))
    assert (short.name, short.signals, short.crc_ok) == ("WHEEL_NODE", {}, False)
    assert "DLC 5" in short.error and "expected 6" in short.error
    long_ = codec.decode(can.Message(arbitration_id=0x110, is_extended_id=False, data=data + b"\0"))
    assert long_.error is not None and not long_.usable
    unknown = codec.decode(can.Message(arbitration_id=0x555, is_extended_id=False, data=data))
    assert unknown.name is None and "0x555" in unknown.error and not unknown.usable
    extended = codec.decode(can.Message(arbitration_id=0x110, is_extended_id=True, data=data))
    assert extended.name is None and "extended" in extended.error
    remote = codec.decode(can.Message(arbitration_id=0x110, is_extended_id=False,
                                      is_remote_frame=True, dlc=6))
    assert remote.error == "remote frame"
    error_frame = codec.decode(can.Message(is_error_frame=True))
    assert error_frame.error == "error frame"
    assert codec.decode_data(0x110, data[:2]).error == "DLC 2, expected 6"


def test_decode_reports_out_of_range_raw_value(codec: Codec) -> None:
    # raw 30000 * 0.002 = 60 m/s^2 > 50: representable on the wire, outside the contract.
    msg_def = codec.database.get_message_by_name("BODY_ACC")
    raw = msg_def.encode({"E2E_CRC": 0, "E2E_Counter": 4, "SprungAccZ_mps2": 30000},
                         scaling=False, strict=False)
    data = bytes(apply_profile2_crc(raw, codec.frame("BODY_ACC").data_ids[4]))
    out = codec.decode_data(0x100, data)
    assert out.crc_ok and out.error is None
    assert out.out_of_range == ("SprungAccZ_mps2",) and not out.usable
    assert out.signals["SprungAccZ_mps2"] == pytest.approx(60.0)


# --- loading ---------------------------------------------------------------------------

def test_missing_dbc_names_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.dbc"
    with pytest.raises(DbcError, match=r"nope\.dbc"):
        load_codec(missing)
    assert issubclass(DbcError, ValueError)


@pytest.mark.parametrize(("old", "new", "match"), [
    ("BO_ 256 BODY_ACC: 4", "BO_ 256 BODY_ACC: x", "invalid DBC"),
    ("SG_ Mode : 12|2", "SG_ Mode : 10|2", "overlapping"),
    ('BA_ "E2EDataIdBase" BO_ 288 64;', "", "E2EDataIdBase"),
    (" SG_ E2E_CRC : 0|8@1+ (1,0) [0|255] \"\" SAVGS_ECU\n SG_ E2E_Counter : 8|4@1+ (1,0) [0|15] "
     "\"\" SAVGS_ECU\n SG_ SprungAccZ", " SG_ E2E_Counter : 8|4@1+ (1,0) [0|15] \"\" SAVGS_ECU\n"
     " SG_ SprungAccZ", "E2E_CRC"),
    ("[-50|50]", "[-70|70]", "does not fit"),
])
def test_invalid_dbc_names_the_file(tmp_path: Path, old: str, new: str, match: str) -> None:
    text = DEFAULT_DBC_PATH.read_text()
    assert old in text
    path = tmp_path / "broken.dbc"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(DbcError, match=match) as err:
        load_codec(path)
    assert "broken.dbc" in str(err.value)


def test_load_database_is_cantools(codec: Codec) -> None:
    db = load_database()
    assert [m.name for m in db.messages] == list(codec.frames)


def test_sender_owns_one_counter_per_frame(codec: Codec) -> None:
    sender = E2ESender(codec)
    name = next(iter(EXAMPLES))
    other = list(EXAMPLES)[1]
    counters = [codec.decode(sender.encode(name, EXAMPLES[name], 0.0)).counter for _ in range(COUNTER_MODULO + 2)]
    assert counters == [*range(COUNTER_MODULO), 0, 1]
    assert codec.decode(sender.encode(other, EXAMPLES[other], 0.0)).counter == 0


def test_alive_counter_check_classifies_every_step() -> None:
    check = AliveCounterCheck(max_delta=2)
    assert check.check(15) is CounterVerdict.SYNC
    assert check.check(0) is CounterVerdict.IN_SEQUENCE       # wraps 15 -> 0
    assert check.check(0) is CounterVerdict.REPEATED
    assert check.check(2) is CounterVerdict.LOST               # one lost frame
    assert check.check(9) is CounterVerdict.WRONG_SEQUENCE     # resynchronises on 9 ...
    assert check.check(10) is CounterVerdict.IN_SEQUENCE       # ... so 10 is in sequence
    check.reset()
    assert check.check(3) is CounterVerdict.SYNC
