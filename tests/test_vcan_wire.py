"""The DBC codec over a real SocketCAN vcan0 (runs inside ../shared/tools/uml-vcan from .ci/run).

No latency asserts here: the guest has one vCPU and a 10 ms tick (DESIGN.md §7)."""

from __future__ import annotations

import can
import pytest

from dbc.codec import load_codec

pytestmark = pytest.mark.vcan
RECV_TIMEOUT_S = 2.0


def test_every_frame_round_trips_over_vcan0():
    codec = load_codec()
    values = {
        "BODY_ACC": {"SprungAccZ_mps2": -3.25},
        "WHEEL_NODE": {"UnsprungAccZ_mps2": 41.5, "SuspDeflection_m": -0.0123},
    }
    with can.Bus(interface="socketcan", channel="vcan0") as tx, \
            can.Bus(interface="socketcan", channel="vcan0") as rx:
        for counter in range(20):
            for name, signals in values.items():
                tx.send(codec.encode(name, signals, counter % 16))
                msg = rx.recv(timeout=RECV_TIMEOUT_S)
                assert msg is not None, f"{name} not received"
                decoded = codec.decode(msg)
                assert decoded.usable and decoded.name == name and decoded.counter == counter % 16
                for sig, value in signals.items():
                    assert decoded.signals[sig] == pytest.approx(value, abs=codec_step(codec, name, sig))
                assert msg.timestamp > 0.0  # kernel receive timestamp


def test_corrupted_frame_on_the_wire_is_flagged():
    codec = load_codec()
    with can.Bus(interface="socketcan", channel="vcan0") as tx, \
            can.Bus(interface="socketcan", channel="vcan0") as rx:
        good = codec.encode("BODY_ACC", {"SprungAccZ_mps2": 1.0}, 3)
        data = bytearray(good.data)
        data[2] ^= 0x01
        tx.send(can.Message(arbitration_id=good.arbitration_id, data=bytes(data), is_extended_id=False))
        msg = rx.recv(timeout=RECV_TIMEOUT_S)
        assert msg is not None
        assert not codec.decode(msg).crc_ok


def codec_step(codec, frame: str, signal: str) -> float:
    return codec.database.get_message_by_name(frame).get_signal_by_name(signal).scale
