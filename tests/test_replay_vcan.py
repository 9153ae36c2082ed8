"""Recording and replay on a real SocketCAN vcan0 (issue 6 item 3), inside the uml-vcan guest
(.ci/run; DESIGN.md §7): can-utils ``canplayer`` plays a log written by ``savgs record``,
while can-utils ``candump -l`` and ``savgs record`` (python-can socketcan) both record vcan0;
both recordings hold exactly the frames played, in order, and replay in lockstep.

The played log is the first 1.2 s of the SIL reference run, played back to back (``-t``): the
guest (one vCPU, 10 ms tick) cannot pace 1 kHz. So each recording is replayed twice: at the
played log's times, where it must reproduce every command (the frames the real bus carried,
through each recorder's file format); and at its own guest times, where the ECU's timing checks
see the playback as it was (frames faster than their DBC cycle time are rate faults, gaps over
the 3 ms timeout are timeouts): a mismatch there must come with such a fault counted, and no
content fault (format, CRC, counter, range) may appear. can-utils is a Debian package installed
on the host by .ci/run (the guest's root is the host's, read-only). Nothing here asserts a time.
"""

from __future__ import annotations

import copy
import dataclasses
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from daemon.main import load_daemon_config
from dbc.codec import load_codec
from firmware_model.step import FirmwareController
from savgs.commands.record import READY_LINE
from savgs.replay import ReplaySetup, diff_text, lockstep, read_log
from savgs.replay.log import RecordedLog
from tests.conftest import CONFIG, REPO

pytestmark = pytest.mark.vcan

REFERENCE = Path(__file__).resolve().parent / "data" / "bump_sil.log"
PLAY_S = 1.2                  # played slice: start-up, INIT -> ACTIVE, a second of ACTIVE
RECORDER_START_S = 4.0        # budget for the recorders to come up (python starts slowly in the guest)
CANDUMP_START_S = 1.0         # candump (C) is up long before savgs record has imported python-can
SETTLE_S = 1.0                # after canplayer returns, before the recorders stop
STOP_TIMEOUT_S = 30.0
RECORD_MARGIN_S = 4.0         # savgs record runs this much past the end of the playing
DECODED_LINES = 200
CAN_UTILS = ("candump", "canplayer")
TIMING_FAULTS = ("rate", "time", "timeouts")            # what guest timing can cause (daemon/inputs.py)
CONTENT_FAULTS = ("format", "crc", "counter", "range")  # what only changed bytes can cause


def _need_can_utils() -> None:
    missing = [tool for tool in CAN_UTILS if shutil.which(tool) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} missing: install Debian can-utils on the host "
                    "(apt-get install -y can-utils; .ci/run does)")
    if not Path("/sys/class/net/vcan0").exists():
        pytest.fail("no vcan0: run inside ../shared/tools/uml-vcan (DESIGN.md §7)")


def _slice(dst: Path) -> int:
    lines = [line for line in REFERENCE.read_text().splitlines(keepends=True)
             if float(line[1:line.index(")")]) < PLAY_S]
    dst.write_text("".join(lines))
    return sum(1 for line in lines if " vcan0 080#" in line)


def _replay(log: RecordedLog, artifact, rear, firmware_params):
    codec = load_codec()
    cfg = load_daemon_config(CONFIG / "daemon.yaml")
    setup = ReplaySetup(cfg.ecu, cfg.rate_hz, cfg.max_frames_per_cycle, 120.0, own_frames_received=False,
                        cycle_latency_s=0.0)
    return lockstep(log, codec, setup, lambda: FirmwareController(artifact, rear, firmware_params))


def _at_times_of(recorded: RecordedLog, played: RecordedLog) -> RecordedLog:
    """``recorded``'s frames (the same as ``played``'s, checked) stamped with ``played``'s times."""
    messages = []
    for msg, ref in zip(recorded.messages, played.messages, strict=True):
        msg = copy.copy(msg)
        msg.timestamp = ref.timestamp
        messages.append(msg)
    return dataclasses.replace(recorded, messages=tuple(messages), arrival_s=played.arrival_s)


def _fault_counts(result, kinds: tuple[str, ...]) -> int:
    return sum(i[k] for i in result.ecu_summary["inputs"].values() for k in kinds)


def _wait_ready(proc: subprocess.Popen) -> None:
    """Block until `savgs record` says it listens (python starts slowly in the guest)."""
    assert proc.stderr is not None
    for raw in iter(proc.stderr.readline, b""):
        if raw.decode().startswith(READY_LINE):
            return
    raise AssertionError(f"savgs record exited before listening (status {proc.wait()})")


def test_canplayer_plays_a_savgs_log_that_candump_and_savgs_record_capture(tmp_path, artifact, rear,
                                                                           firmware_params):
    _need_can_utils()
    played = tmp_path / "played.log"
    n_cmd = _slice(played)
    dump_dir = tmp_path / "candump"
    dump_dir.mkdir()
    ours = tmp_path / "savgs_record.log"
    candump = subprocess.Popen(["candump", "-l", "vcan0"], cwd=dump_dir, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    record = subprocess.Popen([sys.executable, "-m", "savgs", "record", str(ours), "--interface", "socketcan",
                               "--duration", str(RECORDER_START_S + PLAY_S + SETTLE_S + RECORD_MARGIN_S)], cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        _wait_ready(record)
        time.sleep(CANDUMP_START_S)
        # -t: back to back, in order (the guest cannot pace 1 kHz; module docstring)
        subprocess.run(["canplayer", "-t", "-I", str(played)], check=True, timeout=STOP_TIMEOUT_S + PLAY_S)
        time.sleep(SETTLE_S)
    finally:
        candump.send_signal(signal.SIGINT)
        candump.wait(timeout=STOP_TIMEOUT_S)
    assert record.wait(timeout=STOP_TIMEOUT_S * 2) == 0, record.stderr.read().decode()
    dumps = list(dump_dir.glob("candump-*.log"))
    assert len(dumps) == 1
    codec = load_codec()
    played_log = read_log(played, codec)
    sent = [(m.arbitration_id, bytes(m.data)) for m in played_log.messages]
    for path in (dumps[0], ours):
        log = read_log(path, codec)
        got = [(m.arbitration_id, bytes(m.data)) for m in log.messages]
        assert got == sent, f"{path.name}: {len(got)} frames recorded, {len(sent)} played"
        exact = _replay(_at_times_of(log, played_log), artifact, rear, firmware_params)
        assert exact.commands_compared == n_cmd
        assert exact.mismatches == 0, diff_text(exact)
        guest = _replay(log, artifact, rear, firmware_params)
        timing, content = _fault_counts(guest, TIMING_FAULTS), _fault_counts(guest, CONTENT_FAULTS)
        print(f"{path.name}: {guest.frames} frames, {guest.commands_compared} commands; at the guest's times "
              f"{guest.mismatches} mismatches, {timing} timing faults, {content} content faults")
        assert guest.commands_compared == n_cmd
        assert content == 0, guest.ecu_summary["inputs"]
        assert guest.mismatches == 0 or timing > 0, diff_text(guest)
    out = subprocess.run([shutil.which("cantools", path=str(Path(sys.executable).parent)) or "cantools",
                          "decode", str(REPO / "dbc" / "savgs.dbc")],
                         input="".join(ours.read_text().splitlines(keepends=True)[:DECODED_LINES]), capture_output=True,
                         text=True, timeout=STOP_TIMEOUT_S * 4, check=True).stdout
    assert "SAVGS_CMD(" in out
