"""Per-input validity (daemon/inputs.py): counter hysteresis, timeouts, CRC, range, DLC/ID
whitelist — with a fake clock (frame timestamps and cycle times are plain numbers)."""

from __future__ import annotations

import functools
import math

import can
import pytest
from cantools.autosar.end_to_end import apply_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import ConfigError, build
from daemon.inputs import InputConfig, InputValidity, ValidityConfig
from dbc.codec import Codec, load_codec
from dbc.e2e import next_counter
from tests.conftest import nominal_input_signals

PERIOD_S = 0.001     # GenMsgCycleTime of the three input frames
TIMEOUT_PERIODS = 3.0
ERROR_LIMIT = 5
T0 = 1000.0          # any epoch: the logic only uses differences

NOMINAL = nominal_input_signals(1.5)


@functools.cache
def shared_codec() -> Codec:
    return load_codec()


@pytest.fixture(scope="module")
def codec() -> Codec:
    return shared_codec()


def make_validity(codec: Codec, **overrides: float) -> InputValidity:
    params = {"error_limit": ERROR_LIMIT, "error_recover_level": 0, "max_delta_counter": 1,
              "future_tolerance_s": 0.0005, **overrides}
    inputs = {name: InputConfig(TIMEOUT_PERIODS) for name in NOMINAL}
    return InputValidity(codec, inputs, ValidityConfig(**params))


def frame(codec: Codec, name: str, counter: int, ts: float, **values: float) -> can.Message:
    return codec.encode(name, {**NOMINAL[name], **values}, counter, ts)


def raw_frame(codec: Codec, name: str, counter: int, ts: float, **values: float) -> can.Message:
    """A frame with a correct CRC whose values may be outside the DBC range (the codec refuses
    to encode those, a faulty sensor node would not)."""
    msg = codec.database.get_message_by_name(name)
    payload = msg.encode({"E2E_CRC": 0, "E2E_Counter": counter, **NOMINAL[name], **values},
                         scaling=True, padding=False, strict=False)
    data = bytes(apply_profile2_crc(payload, codec.frame(name).data_ids[counter]))
    return can.Message(timestamp=ts, arbitration_id=msg.frame_id, is_extended_id=False, data=data)


def feed(v: InputValidity, codec: Codec, name: str, n: int, start_counter: int = 0, t0: float = T0,
         **values: float) -> tuple[int, float]:
    """``n`` in-sequence frames, one per period and cycle; returns the next counter and time."""
    c, t = start_counter, t0
    for _ in range(n):
        v.ingest(frame(codec, name, c, t, **values), t)
        v.update(t)
        c, t = next_counter(c), t + PERIOD_S
    return c, t


def test_first_frame_only_synchronises_then_in_sequence_frames_are_used(codec: Codec) -> None:
    v = make_validity(codec)
    body = v.by_name["BODY_ACC"]
    assert not v.ingest(frame(codec, "BODY_ACC", 7, T0, SprungAccZ_mps2=1.0), T0)
    assert body.signals is None and not v.update(T0)
    assert v.ingest(frame(codec, "BODY_ACC", 8, T0 + PERIOD_S, SprungAccZ_mps2=2.0), T0 + PERIOD_S)
    assert body.signals is None            # taken by the cycle's update, not by ingest
    v.update(T0 + PERIOD_S)
    assert body.signals["SprungAccZ_mps2"] == pytest.approx(2.0)
    assert body.timestamp_s == T0 + PERIOD_S
    assert body.valid
    assert not v.all_valid  # the other two inputs have never been received
    assert v.by_name["WHEEL_NODE"].window_timeout


def test_counter_wraps_15_to_0(codec: Codec) -> None:
    v = make_validity(codec)
    feed(v, codec, "WHEEL_NODE", 40, start_counter=13)
    w = v.by_name["WHEEL_NODE"]
    assert w.counter_faults == 0 and w.frames_accepted == 39


def test_crc_failure_is_never_used_and_keeps_the_last_values(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "BODY_ACC", 3, SprungAccZ_mps2=0.5)
    bad = frame(codec, "BODY_ACC", c, t, SprungAccZ_mps2=40.0)
    data = bytearray(bad.data)
    data[2] ^= 0x01          # payload bit flip, CRC byte untouched
    bad.data = data
    assert not v.ingest(bad, t)
    v.update(t)
    body = v.by_name["BODY_ACC"]
    assert body.signals["SprungAccZ_mps2"] == pytest.approx(0.5)
    assert body.crc_faults == 1 and body.window_crc and body.error_count == 1
    # the counter state was not touched by the bad frame: the same counter value is next
    assert v.ingest(frame(codec, "BODY_ACC", c, t + PERIOD_S, SprungAccZ_mps2=0.7), t + PERIOD_S)


def test_frozen_counter_is_never_used_latches_and_times_out(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "WHEEL_NODE", 3, SuspDeflection_m=0.01)
    frozen = (c - 1) % 16
    w = v.by_name["WHEEL_NODE"]
    for i in range(50):   # the node keeps sending new values under a frozen counter
        assert not v.ingest(frame(codec, "WHEEL_NODE", frozen, t, SuspDeflection_m=0.02 + 0.001 * i), t)
        v.update(t)
        assert w.latched == (i >= ERROR_LIMIT - 1), i
        t += PERIOD_S
    assert w.signals["SuspDeflection_m"] == pytest.approx(0.01)
    assert w.counter_faults == 50 and w.latched and w.window_counter
    v.update(t)
    assert not w.valid and w.timed_out


def test_counter_jump_is_a_fault_and_resynchronises(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "ACT_DRIVE", 3)
    a = v.by_name["ACT_DRIVE"]
    jumped = (c + 3) % 16
    assert not v.ingest(frame(codec, "ACT_DRIVE", jumped, t, SlAngle_rad=3.0), t)
    v.update(t)
    assert a.counter_faults == 1 and a.signals["SlAngle_rad"] == pytest.approx(1.5)
    assert v.ingest(frame(codec, "ACT_DRIVE", next_counter(jumped), t + PERIOD_S, SlAngle_rad=2.0), t + PERIOD_S)
    v.update(t + PERIOD_S)
    assert a.signals["SlAngle_rad"] == pytest.approx(2.0)


def test_lost_frame_tolerated_when_max_delta_allows_but_counted(codec: Codec) -> None:
    v = make_validity(codec, max_delta_counter=2)
    c, t = feed(v, codec, "ACT_DRIVE", 3)
    a = v.by_name["ACT_DRIVE"]
    assert v.ingest(frame(codec, "ACT_DRIVE", (c + 1) % 16, t, SlAngle_rad=2.5), t)
    assert a.error_count == 1
    v.update(t)   # used: the clean cycle pays the health fault back
    assert a.signals["SlAngle_rad"] == pytest.approx(2.5) and a.error_count == 0 and a.counter_faults == 0


def test_out_of_range_value_is_never_used(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "BODY_ACC", 3, SprungAccZ_mps2=0.5)
    bad = raw_frame(codec, "BODY_ACC", c, t, SprungAccZ_mps2=60.0)   # DBC range is ±50 m/s²
    assert codec.decode(bad).crc_ok and codec.decode(bad).out_of_range == ("SprungAccZ_mps2",)
    assert not v.ingest(bad, t)
    v.update(t)
    body = v.by_name["BODY_ACC"]
    assert body.signals["SprungAccZ_mps2"] == pytest.approx(0.5)
    assert body.range_faults == 1 and body.window_range
    # the range-faulty frame carried a good counter: the sequence continues from it
    assert v.ingest(frame(codec, "BODY_ACC", next_counter(c), t + PERIOD_S), t + PERIOD_S)


def test_wrong_dlc_unknown_and_own_ids(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "BODY_ACC", 3)
    good = frame(codec, "BODY_ACC", c, t)
    long = can.Message(timestamp=t, arbitration_id=good.arbitration_id, is_extended_id=False,
                       data=bytes(good.data) + b"\x00")
    assert not v.ingest(long, t)
    assert v.by_name["BODY_ACC"].format_faults == 1
    ext = can.Message(timestamp=t, arbitration_id=good.arbitration_id, is_extended_id=True, data=good.data)
    assert not v.ingest(ext, t)
    assert v.by_name["BODY_ACC"].format_faults == 2
    before = v.counts()
    assert not v.ingest(can.Message(timestamp=t, arbitration_id=0x555, is_extended_id=False, data=b"\x00"), t)
    assert not v.ingest(codec.encode("SAVGS_CMD", {"Mode": 1, "SlSpeedCmd_radps": 1.0, "SlAngleCmd_rad": 1.0},
                                     0, t), t)
    after = v.counts()
    assert after["foreign_frames"] == before["foreign_frames"] + 2
    assert after["inputs"] == before["inputs"]


def test_timeout_boundary_from_the_frame_timestamp(codec: Codec) -> None:
    v = make_validity(codec)
    for k in range(2):   # every input once per cycle
        t = T0 + k * PERIOD_S
        for name in NOMINAL:
            v.ingest(frame(codec, name, k, t), t)
        v.update(t)
    last_ts = T0 + PERIOD_S
    timeout_s = TIMEOUT_PERIODS * PERIOD_S
    assert v.update(last_ts + timeout_s - 1e-9)
    assert not v.update(last_ts + timeout_s + 1e-6)
    assert all(s.timed_out and s.window_timeout for s in v.inputs)
    assert not v.update(last_ts + 2 * timeout_s)
    assert all(s.timeout_events == 1 for s in v.inputs)   # counted once per episode


def test_a_timeout_in_the_ecus_own_stall_is_the_stall_until_the_stall_is_over(codec: Codec) -> None:
    """The ECU did not run for 10 periods; the frames kept coming (its backlog), but BODY_ACC's node
    fell silent meanwhile: a stall while the ECU is stalled, its own timeout once the ECU runs again."""
    v = make_validity(codec)
    silent_from = 4

    def cycle(k: int, first: int, stall: bool) -> None:
        t = T0 + k * PERIOD_S
        for j in range(first, k + 1):
            for name in NOMINAL:
                if name != "BODY_ACC" or j < silent_from:
                    v.ingest(frame(codec, name, j % 16, T0 + j * PERIOD_S), t)
        v.own_stall = stall
        v.update(t)

    cycle(0, 0, False)
    cycle(1, 1, False)
    v.clear_window()                            # the start-up cycle's (the first frames only synchronise)
    cycle(12, 2, True)                          # the backlog of 10 periods drained at once
    body = v.by_name["BODY_ACC"]
    assert body.timed_out and body.stall_events == 1 and body.timeout_events == 0 and not body.window_timeout
    assert all(not s.timed_out for s in v.inputs if s is not body)
    cycle(13, 13, False)                        # the ECU runs again, BODY_ACC still silent
    assert body.timed_out and body.timeout_events == 1 and body.window_timeout
    cycle(14, 14, False)
    assert body.timeout_events == 1 and body.stall_events == 1   # once per episode
    assert all(s.timeout_events == 0 and s.stall_events == 0 and not s.timed_out for s in v.inputs if s is not body)


def test_error_hysteresis_latches_at_limit_and_recovers_at_level(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "BODY_ACC", 2)
    body = v.by_name["BODY_ACC"]
    # faults below the limit never latch; clean frames pay them back
    for _ in range(ERROR_LIMIT - 1):
        v.ingest(frame(codec, "BODY_ACC", (c - 1) % 16, t), t)   # repeated counter
        v.update(t)
        t += PERIOD_S
    assert not body.latched and body.error_count == ERROR_LIMIT - 1
    c, t = feed(v, codec, "BODY_ACC", ERROR_LIMIT - 1, start_counter=c, t0=t)
    assert body.error_count == 0
    # the limit latches; the input stays invalid until the count is back at the recover level
    for _ in range(ERROR_LIMIT):
        v.ingest(frame(codec, "BODY_ACC", (c - 1) % 16, t), t)
        v.update(t)
        t += PERIOD_S
    assert body.latched
    for i in range(ERROR_LIMIT):
        v.ingest(frame(codec, "BODY_ACC", c, t), t)
        v.update(t)
        assert body.valid == (i == ERROR_LIMIT - 1), i
        c, t = next_counter(c), t + PERIOD_S


def test_future_and_out_of_order_timestamps_are_faults(codec: Codec) -> None:
    v = make_validity(codec)
    c, t = feed(v, codec, "BODY_ACC", 3)
    body = v.by_name["BODY_ACC"]
    assert not v.ingest(frame(codec, "BODY_ACC", c, t + 0.01), t)          # 10 ms in the future
    assert not v.ingest(frame(codec, "BODY_ACC", c, t - 0.01), t)          # older than the last one
    assert not v.ingest(frame(codec, "BODY_ACC", c, math.nan), t)
    assert body.time_faults == 3
    assert v.ingest(frame(codec, "BODY_ACC", c, t), t)


def test_clock_step_back_makes_old_values_stale(codec: Codec) -> None:
    v = make_validity(codec)
    for name in NOMINAL:
        feed(v, codec, name, 3)
    assert v.update(T0 + 3 * PERIOD_S)
    assert not v.update(T0 - 1.0)   # wall clock stepped back 1 s: the values are not "fresh"


def test_config_errors_name_the_field(codec: Codec) -> None:
    with pytest.raises(ConfigError, match=r"ecu\.inputs\.NO_SUCH_FRAME.*no such frame"):
        InputValidity(codec, {"NO_SUCH_FRAME": InputConfig(3.0)}, ValidityConfig(5, 0, 1, 0.0))
    with pytest.raises(ConfigError, match="error_recover_level"):
        build(ValidityConfig, {"error_limit": 3, "error_recover_level": 3, "max_delta_counter": 1,
                               "future_tolerance_s": 0.0}, "daemon.yaml", "ecu.validity")


FRAME_IDS = [0x100, 0x110, 0x120, 0x080, 0x300, 0x7FF, 0x000]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(FRAME_IDS), st.binary(min_size=0, max_size=8),
                          st.booleans(), st.floats(allow_nan=True, allow_infinity=True, width=64)),
                max_size=40))
def test_ingest_never_raises_and_accepts_only_usable_frames(frames: list) -> None:
    codec = shared_codec()
    v = make_validity(codec)
    now = T0
    for frame_id, data, extended, dt in frames:
        now += PERIOD_S
        ts = now - abs(dt) % 0.002 if math.isfinite(dt) else dt
        msg = can.Message(timestamp=ts, arbitration_id=frame_id, is_extended_id=extended, data=data,
                          check=False)
        accepted = v.ingest(msg, now)
        if accepted:
            assert codec.decode(msg).usable
        v.update(now)
    for state in v.inputs:
        if state.signals is not None:
            spec = codec.frame(state.name)
            for sig, (lo, hi) in spec.ranges.items():
                assert lo - 1e-9 <= state.signals[sig] <= hi + 1e-9


# Marker signal per input: good frames carry small positive markers, faulty ones a poison value.
MARKER = {"BODY_ACC": ("SprungAccZ_mps2", 0.002, -10.0, 60.0),
          "WHEEL_NODE": ("SuspDeflection_m", 5e-6, -0.1, 0.16),
          "ACT_DRIVE": ("SlAngle_rad", 1e-4, 6.0, 6.5)}   # signal, step, in-range poison, out-of-range poison
KINDS = ("ok", "ok", "ok", "crc", "repeat", "jump", "range", "dlc", "future")


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(sorted(MARKER)), st.sampled_from(KINDS)), min_size=1, max_size=80))
def test_a_faulty_frame_is_never_used(ops: list) -> None:
    codec = shared_codec()
    v = make_validity(codec)
    last = dict.fromkeys(MARKER, 0)       # last counter the sender used
    seen = dict.fromkeys(MARKER, 0)       # last counter of a CRC/format/time-good frame (what the receiver saw)
    now = T0
    for k, (name, kind) in enumerate(ops, start=1):
        now += PERIOD_S / 4
        sig, step, poison, out_of_range = MARKER[name]
        good = {sig: step * k}
        bad = {sig: poison}
        c = next_counter(last[name])
        if kind == "ok":
            msg = frame(codec, name, c, now, **good)
        elif kind == "crc":
            msg = frame(codec, name, c, now, **bad)
            data = bytearray(msg.data)
            data[0] ^= 0xFF
            msg.data = data
        elif kind == "repeat":
            c = seen[name]
            msg = frame(codec, name, c, now, **bad)
        elif kind == "jump":
            c = (seen[name] + 5) % 16
            msg = frame(codec, name, c, now, **bad)
        elif kind == "range":
            msg = raw_frame(codec, name, c, now, **{sig: out_of_range})
        elif kind == "dlc":
            msg = frame(codec, name, c, now, **bad)
            msg.data = bytearray(msg.data) + b"\x00"
            msg.dlc += 1
        else:  # future
            msg = frame(codec, name, c, now + 1.0, **bad)
        last[name] = c
        if kind in ("ok", "repeat", "jump", "range"):
            seen[name] = c
        accepted = v.ingest(msg, now)
        assert not (accepted and kind != "ok")
        for state in v.inputs:
            if state.signals is not None:
                s_name, s_step, s_poison, s_range = MARKER[state.name]
                assert 0 < state.signals[s_name] < min(s_poison, s_range) or s_poison < 0 < state.signals[s_name]
