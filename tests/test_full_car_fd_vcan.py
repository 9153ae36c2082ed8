"""Full-car logs with CAN FD frames through can-utils on a real vcan0 (mtu 72), inside the uml-vcan
guest (.ci/run; DESIGN.md §5, §7): a log written by python-can's candump writer (what ``savgs
record`` and ``savgs daemon --record`` write) plays with ``canplayer``, ``candump -l`` captures it,
and the capture reads back through the replay's reader with every FD frame, its bit-rate switch and
its profile-5 alive counter intact. No latency asserts here."""

from __future__ import annotations

import shutil
import signal
import subprocess
import time

import can
import pytest

from dbc.contract import FULL_NETWORK_PATH, load_contract
from savgs.replay import read_log, recorder_gaps
from tests.test_fd_vcan import fd_vcan0  # noqa: F401  (the fixture: vcan0 at mtu 72)

pytestmark = pytest.mark.vcan
CYCLES = 300                  # 1 ms cycles of the four corner frames and the command frame
CANDUMP_START_S = 1.0
SETTLE_S = 1.0
STOP_TIMEOUT_S = 10.0


def _need_can_utils() -> None:
    missing = [t for t in ("candump", "canplayer") if shutil.which(t) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} missing: apt-get install -y can-utils (.ci/run does)")


@pytest.mark.usefixtures("fd_vcan0")
def test_canplayer_and_candump_carry_the_full_cars_fd_frames(tmp_path):
    _need_can_utils()
    codec, network = load_contract(FULL_NETWORK_PATH)
    names = (*network.input_frames, *network.command_frames)
    played = tmp_path / "played.log"
    with can.Logger(str(played)) as writer:
        for k in range(CYCLES):
            for j, name in enumerate(names):
                values = {s: lo + (hi - lo) * ((k + j) % 7) / 7 for s, (lo, hi) in codec.frame(name).ranges.items()}
                msg = codec.encode(name, values, k % codec.frame(name).e2e.counter_modulo, 1.0 + k * 1e-3)
                msg.channel = "vcan0"
                writer.on_message_received(msg)
    dump_dir = tmp_path / "candump"
    dump_dir.mkdir()
    candump = subprocess.Popen(["candump", "-l", "vcan0"], cwd=dump_dir, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    try:
        time.sleep(CANDUMP_START_S)
        subprocess.run(["canplayer", "-t", "-I", str(played)], check=True, timeout=STOP_TIMEOUT_S * 6)
        time.sleep(SETTLE_S)
    finally:
        candump.send_signal(signal.SIGINT)
        candump.wait(timeout=STOP_TIMEOUT_S)
    dumps = list(dump_dir.glob("candump-*.log"))
    assert len(dumps) == 1
    sent, got = read_log(played, codec), read_log(dumps[0], codec)
    assert [(m.arbitration_id, bytes(m.data)) for m in got.messages] == \
           [(m.arbitration_id, bytes(m.data)) for m in sent.messages]
    assert all(m.is_fd and m.bitrate_switch for m in got.messages)
    assert set(got.names) == set(names)
    # the 8-bit profile-5 counters run through 255 without a gap
    assert recorder_gaps(got)["lost_frames"] == {}
    assert max(got.counter(i) for i in range(len(got.messages))) == 255
    for i in range(len(got.messages)):
        assert codec.decode(got.messages[i]).usable
