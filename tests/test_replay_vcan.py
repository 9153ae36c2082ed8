"""Recording and replay on a real SocketCAN vcan0 (issue 6 item 3), inside the uml-vcan guest
(.ci/run; DESIGN.md §7): can-utils ``canplayer`` plays a log written by ``savgs record``,
while can-utils ``candump -l`` and ``savgs record`` (python-can socketcan) both record vcan0;
both recordings hold exactly the frames played, in order, and replay in lockstep, reproducing
every command unless a guest stall longer than the inputs' 3 ms timeout got in between.

The played log is the first 1.2 s of the SIL reference run, played back to back (``-t``): each
command follows its cycle's sensor frames on the wire, all within the inputs' timeout, and the
replay assumes no drain-to-send time (``cycle_latency_s`` 0). can-utils is a Debian package
installed on the host by .ci/run (the guest's root is the host's, read-only). Nothing here
asserts a time: the guest has one vCPU and a 10 ms tick.
"""

from __future__ import annotations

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


def _replay(path: Path, artifact, rear, firmware_params):
    codec = load_codec()
    cfg = load_daemon_config(CONFIG / "daemon.yaml")
    setup = ReplaySetup(cfg.ecu, cfg.rate_hz, cfg.max_frames_per_cycle, 120.0, own_frames_received=False,
                        cycle_latency_s=0.0)
    return lockstep(read_log(path, codec), codec, setup, lambda: FirmwareController(artifact, rear, firmware_params))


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
        # -t: back to back, in order. The guest cannot pace 1 kHz (10 ms tick): with the original
        # timing the inputs would time out between frames; in order and within the 3 ms timeout
        # the replay is timing-free and must reproduce every command.
        subprocess.run(["canplayer", "-t", "-I", str(played)], check=True, timeout=STOP_TIMEOUT_S + PLAY_S)
        time.sleep(SETTLE_S)
    finally:
        candump.send_signal(signal.SIGINT)
        candump.wait(timeout=STOP_TIMEOUT_S)
    assert record.wait(timeout=STOP_TIMEOUT_S * 2) == 0, record.stderr.read().decode()
    dumps = list(dump_dir.glob("candump-*.log"))
    assert len(dumps) == 1
    codec = load_codec()
    sent = [(m.arbitration_id, bytes(m.data)) for m in read_log(played, codec).messages]
    for log in (dumps[0], ours):
        got = [(m.arbitration_id, bytes(m.data)) for m in read_log(log, codec).messages]
        assert got == sent, f"{log.name}: {len(got)} frames recorded, {len(sent)} played"
        result = _replay(log, artifact, rear, firmware_params)
        timeouts = sum(i["timeouts"] for i in result.ecu_summary["inputs"].values())
        print(f"{log.name}: {result.frames} frames, {result.commands_compared} commands, "
              f"{result.mismatches} mismatches, {timeouts} input timeouts (guest stalls)")
        assert result.commands_compared == n_cmd
        # Exact unless the guest stalled for more than the 3 ms input timeout between two frames
        # (its 10 ms tick): then the replay correctly goes DEGRADED where the SIL run did not.
        assert result.mismatches == 0 or timeouts > 0, diff_text(result)
    out = subprocess.run([shutil.which("cantools", path=str(Path(sys.executable).parent)) or "cantools",
                          "decode", str(REPO / "dbc" / "savgs.dbc")],
                         input="".join(ours.read_text().splitlines(keepends=True)[:DECODED_LINES]), capture_output=True,
                         text=True, timeout=STOP_TIMEOUT_S * 4, check=True).stdout
    assert "SAVGS_CMD(" in out
