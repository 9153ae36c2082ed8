"""ASAM MDF 4 logs: `savgs record run.mf4`, `savgs replay run.mf4`, `savgs export-mf4 LOG`, the daemon's --record.

Every MF4 here is written by python-can's MF4 writer (dbc/mf4.py) and read back by python-can's
MF4Reader (what replay uses) and by asammdf itself: the raw frames must equal the candump log's,
field by field and timestamp by timestamp; the DBC must be embedded (and decode the frames in
asammdf); the exported internal channels must carry names and units; replay must give 0 mismatches.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import subprocess
import sys
import threading

import can
import numpy as np
import pytest
from asammdf import MDF

from dbc.codec import DEFAULT_DBC_PATH, load_codec
from dbc.logs import FrameRecorder, LogFormatError, check_log_suffix, meta_path, read_meta, write_meta
from dbc.mf4 import Mf4LogWriter
from savgs.cli import main
from savgs.record import convert_log, record_bus
from savgs.replay import CMD_FRAME, ReplayError, read_log
from savgs.replay.contract import SHIPPED_NETWORK
from tests.conftest import CONFIG, REPO
from tests.daemon_process import daemon_process_files

DATA = REPO / "tests" / "data"
REFERENCE = DATA / "bump_sil.log"
FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_rx", "dlc", "data", "is_fd", "bitrate_switch",
          "error_state_indicator", "is_error_frame", "is_remote_frame")
STATE_NAMES = {b"INIT", b"ACTIVE", b"DEGRADED", b"SAFE"}
CANDUMP_TIME_STEP_S = 1e-6          # python-can's candump writer prints timestamps with 6 decimals


def _frames(path) -> list[can.Message]:
    reader = can.LogReader(str(path))
    try:
        return list(reader)
    finally:
        reader.stop()


def _differences(a: list[can.Message], b: list[can.Message], time_step_s: float | None = None) -> list[str]:
    """Frames that differ in any field; with ``time_step_s`` the timestamps are compared at that resolution
    (candump text keeps microseconds, MF4 the float64 itself)."""
    out = [f"{len(a)} vs {len(b)} frames"] if len(a) != len(b) else []
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        for f in FIELDS:
            if f == "timestamp" and time_step_s is not None:
                if round(x.timestamp / time_step_s) != round(y.timestamp / time_step_s):
                    out.append(f"frame {i}: timestamp {x.timestamp!r} != {y.timestamp!r}")
            elif getattr(x, f) != getattr(y, f):
                out.append(f"frame {i}: {f} {getattr(x, f)!r} != {getattr(y, f)!r}")
    return out[:10]


def _wire(mdf: MDF, name: str):
    """A channel asammdf decoded from the raw frames with the embedded DBC (it lists each under two aliases)."""
    group, index = mdf.channels_db[name][0]
    return mdf.get(name, group, index)


def _controller_args(artifact_path) -> list[str]:
    return ["--controller", str(artifact_path), "--controller-config", str(CONFIG / "controller.yaml")]


@pytest.fixture(scope="module")
def reference_mf4(tmp_path_factory):
    """The reference SIL log converted to .mf4, with its metadata beside it."""
    out = tmp_path_factory.mktemp("mf4") / "bump_sil.mf4"
    assert convert_log(REFERENCE, out) == len(_frames(REFERENCE))
    write_meta(out, {**read_meta(REFERENCE), "log": out.name, "format": "mf4"})
    return out


def test_mf4_is_a_log_format_everywhere():
    assert check_log_suffix("run.mf4") == ".mf4"
    assert check_log_suffix("RUN.MF4") == ".mf4"
    with pytest.raises(LogFormatError, match="unknown log suffix"):
        check_log_suffix("run.mdf")


def test_mf4_frames_equal_the_log_and_carry_the_dbc(reference_mf4):
    assert _differences(_frames(REFERENCE), _frames(reference_mf4)) == []
    dbc = DEFAULT_DBC_PATH.read_bytes()
    mdf = MDF(str(reference_mf4))
    try:
        names = [a.file_name for a in mdf.attachments]
        assert names == [DEFAULT_DBC_PATH.name]
        data, _, md5 = mdf.extract_attachment(0)
        assert data == dbc and md5 == hashlib.md5(dbc).digest()
        # asammdf decodes the raw frames with the embedded DBC on its own: the wire signals by name and unit
        status = _wire(mdf, "SAVGS_STATUS.WakeLateP99_us")
        cmd = _wire(mdf, "SAVGS_CMD.SlSpeedCmd_radps")
        assert status.unit == "us" and cmd.unit == "rad/s"
        codec = load_codec()
        recorded = [codec.decode(m).signals["SlSpeedCmd_radps"] for m in _frames(REFERENCE)
                    if codec.decode(m).name == CMD_FRAME]
        assert np.allclose(cmd.samples, recorded, rtol=0, atol=1e-9)
    finally:
        mdf.close()


def test_mf4_replays_with_zero_mismatches(reference_mf4, artifact_path, capsys):
    rc = main(["replay", str(reference_mf4), *_controller_args(artifact_path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["mismatches"] == 0 and out["max_abs_diff"] == 0.0
    assert out["commands_compared"] == sum(1 for n in read_log(REFERENCE, load_codec()).names if n == CMD_FRAME)


def test_record_sil_to_mf4_equals_the_same_run_as_log(tmp_path, artifact_path, capsys):
    """SIL is deterministic: the same run recorded twice, as .log and as .mf4, holds the same frames."""
    runs = {}
    for suffix in (".log", ".mf4"):
        out = tmp_path / f"bump{suffix}"
        rc = main(["record", str(out), "--sil", "--scenario", "bump", "--duration", "0.5",
                   "--controller", str(artifact_path), "--json"])
        report = json.loads(capsys.readouterr().out)
        assert rc == 0 and report["frames"] > 1000
        runs[suffix] = out
    assert _differences(_frames(runs[".log"]), _frames(runs[".mf4"]), time_step_s=CANDUMP_TIME_STEP_S) == []
    assert read_meta(runs[".mf4"])["format"] == "mf4"


def test_batched_writer_equals_python_cans_writer(tmp_path):
    """The project's batching changes nothing in the records: python-can's own MF4Writer, frame by frame,
    reads back the same (its timestamps within 1 µs: its origin is the wall clock at open)."""
    t0 = 1_765_900_000.25
    frames = [can.Message(timestamp=t0 + i * 1e-3, arbitration_id=0x100 + i % 3, data=bytes([i % 256] * (i % 9)),
                          is_rx=bool(i % 2), channel="vcan0") for i in range(250)]
    frames += [can.Message(timestamp=t0 + 0.3, arbitration_id=0x1ABCDE, is_extended_id=True, data=b"\x01\x02"),
               can.Message(timestamp=t0 + 0.301, arbitration_id=0x300, is_fd=True, bitrate_switch=True,
                           data=bytes(range(48))),
               can.Message(timestamp=t0 + 0.302, arbitration_id=0x301, is_remote_frame=True, dlc=4),
               can.Message(timestamp=t0 + 0.303, is_error_frame=True, arbitration_id=0x20000004, data=bytes(8))]
    ours, theirs = tmp_path / "ours.mf4", tmp_path / "theirs.mf4"
    for path, cls in ((ours, Mf4LogWriter), (theirs, can.MF4Writer)):
        writer = cls(str(path), database=str(DEFAULT_DBC_PATH))
        for m in frames:
            writer.on_message_received(m)
        writer.stop()
    a, b = _frames(ours), _frames(theirs)
    assert [m.timestamp for m in a] == [m.timestamp for m in frames if not m.is_remote_frame and
                                        not m.is_error_frame] + [t0 + 0.302, t0 + 0.303]
    assert max(abs(x.timestamp - y.timestamp) for x, y in zip(a, b, strict=True)) < 1e-6
    for x, y in zip(a, b, strict=True):
        y.timestamp = x.timestamp
    assert _differences(a, b) == []


def test_daemon_recorder_writes_mf4_after_the_loop(tmp_path):
    path = tmp_path / "daemon.mf4"
    rec = FrameRecorder(path, DEFAULT_DBC_PATH)
    assert rec.loop_path != path and rec.loop_path.suffix == ".log"     # the loop writes text
    drained = [can.Message(timestamp=100.0 + k * 1e-3, arbitration_id=0x100, data=bytes([k, 0, 1, 2]))
               for k in range(20)]
    produced = [can.Message(timestamp=100.0005 + k * 1e-3, arbitration_id=0x80, data=bytes([k, 1, 2, 3, 4, 5]))
                for k in range(20)]
    for d, p in zip(drained, produced, strict=True):
        rec.drained([d])
        rec.produced([p])
    rec.close()
    assert path.is_file() and not rec.loop_path.exists()
    back = _frames(path)
    assert [m.is_rx for m in back] == [True, False] * 20
    expected = [m for pair in zip(drained, produced, strict=True) for m in pair]
    for m in expected:
        m.is_rx = m.arbitration_id != 0x80
    # through the loop's candump text: timestamps at its microsecond resolution
    assert _differences(expected, back, time_step_s=CANDUMP_TIME_STEP_S) == []


def test_truncated_mf4_is_one_line_and_exit_2(tmp_path, reference_mf4, capsys):
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(reference_mf4.read_bytes()[: reference_mf4.stat().st_size // 2])
    with pytest.raises(ReplayError, match=r"cut\.mf4: .*(corrupt|truncated|no CAN frames)"):
        read_log(cut, load_codec())
    assert main(["replay", str(cut)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cut.mf4" in err[0] and "Traceback" not in err[0]


def test_export_mf4_channels_carry_names_and_units(tmp_path, artifact_path, capsys):
    log = tmp_path / "bump_sil.log"
    shutil.copyfile(REFERENCE, log)
    shutil.copyfile(meta_path(REFERENCE), meta_path(log))
    rc = main(["export-mf4", str(log), *_controller_args(artifact_path), "--json"])
    report = json.loads(capsys.readouterr().out)
    out = tmp_path / "bump_sil.mf4"
    assert rc == 0 and report["out"] == str(out) and report["mismatches"] == 0
    units = {c["name"]: c["unit"] for c in report["channels"]}
    assert units["RL.Controller.alpha"] == "m/rad" and units["RL.Controller.u"] == "m/s"
    assert units["ECU.CycleInterval"] == "s" and units["ECU.InputAge.BODY_ACC"] == "s"
    meta = read_meta(REFERENCE)
    mdf = MDF(str(out))
    try:
        for name, unit in units.items():
            assert mdf.get(name).unit == unit, name
        state = mdf.get("ECU.State")
        assert set(state.samples) <= STATE_NAMES and len(state) == meta["daemon_summary"]["cycles"]
        active = meta["daemon_summary"]["cycles_in_state"]["ACTIVE"]
        alpha, u, cmd = (mdf.get(f"RL.Controller.{n}") for n in ("alpha", "u", "SlSpeedCmd"))
        assert len(alpha) == len(u) == active == report["controller_steps"]
        # alpha from the paper's kinematics: near r_SL / R_SD ~ 19.6 mm/rad at 90 deg, never below alpha_min
        assert alpha.samples.min() >= 0.001 and alpha.samples.max() < 0.021
        ratio = np.divide(u.samples, alpha.samples)
        unclamped = mdf.get("RL.Controller.Clamped").samples == 0
        assert np.allclose(ratio[unclamped], cmd.samples[unclamped], rtol=1e-12, atol=0)   # eq. 24
        interval = mdf.get("ECU.CycleInterval").samples
        assert math.isnan(interval[0]) and np.allclose(interval[1:], 1e-3, atol=1e-9)      # SIL: 1 kHz exactly
        assert _wire(mdf, "SAVGS_STATUS.WakeLateP99_us").unit == "us"          # the wire signals, from the DBC
    finally:
        mdf.close()
    assert _differences(_frames(REFERENCE), _frames(out)) == []
    rc = main(["replay", str(out), *_controller_args(artifact_path), "--json"])
    assert rc == 0 and json.loads(capsys.readouterr().out)["mismatches"] == 0


def test_export_refuses_a_log_the_replay_does_not_reproduce(tmp_path, artifact_path, capsys):
    lines = REFERENCE.read_text().splitlines(keepends=True)
    cmd_id = f"{load_codec().frames[CMD_FRAME].frame_id:03X}#"
    # a command 2 s in whose speed bytes were changed: no controller could have sent it
    i = next(k for k, line in enumerate(lines) if cmd_id in line and line.startswith("(2."))
    head, payload = lines[i].rsplit("#", 1)
    lines[i] = f"{head}#{payload[:4]}FF7F{payload[8:]}"
    bad = tmp_path / "bad.log"
    bad.write_text("".join(lines))
    shutil.copyfile(meta_path(REFERENCE), meta_path(bad))
    assert main(["export-mf4", str(bad), *_controller_args(artifact_path)]) == 2
    err = capsys.readouterr().err
    assert "does not reproduce" in err and not (tmp_path / "bad.mf4").exists()


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare (isolated HIL bus)")
def test_hil_record_mf4_and_export_the_daemon_side_log(tmp_path, artifact_path, capsys):
    """A real HIL run (daemon + simulator processes on the isolated udp_multicast bus) recorded to .mf4;
    its daemon-side log exported with the internal channels; the export replays with 0 mismatches."""
    out = tmp_path / "run.mf4"
    rc = main(["record", str(out), "--hil", "--scenario", "bump", "--duration", "2", "--bus", "isolated",
               "--controller", str(artifact_path), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert rc == 0 and report["frames"] > 1000 and read_meta(out)["format"] == "mf4"
    assert len(_frames(out)) == report["frames"]
    daemon_log = tmp_path / "run.daemon.log"
    assert report["daemon_log"] == str(daemon_log)
    rc = main(["export-mf4", str(daemon_log), *_controller_args(artifact_path), "--json"])
    export = json.loads(capsys.readouterr().out)
    assert rc == 0 and export["consumption_order"] is True and export["mismatches"] == 0
    exported = tmp_path / "run.daemon.mf4"
    assert _differences(_frames(daemon_log), _frames(exported)) == []
    mdf = MDF(str(exported))
    try:
        assert mdf.get("RL.Controller.alpha").unit == "m/rad"
        assert len(mdf.get("RL.Controller.u")) == export["controller_steps"] > 0
        assert set(mdf.get("ECU.State").samples) <= STATE_NAMES
        ages = mdf.get("ECU.InputAge.WHEEL_NODE").samples
        assert np.nanmin(ages) >= 0.0      # never a frame from after the cycle's instant
    finally:
        mdf.close()
    rc = main(["replay", str(exported), *_controller_args(artifact_path), "--json"])
    again = json.loads(capsys.readouterr().out)
    assert rc == 0 and again["mismatches"] == 0 and again["consumption_order"] is True
    print(f"HIL export: {export['frames']} frames, {export['cycles']} cycles, {export['controller_steps']} steps, "
          f"replay of the .mf4: {again['commands_compared']} commands, {again['mismatches']} mismatches")


def test_live_bus_recorded_to_mf4(tmp_path):
    """A live bus (python-can virtual, another node sending) into .mf4: every frame, recorded as text and
    converted at the end, so the receiving thread never waits on asammdf."""
    channel = f"savgs-mf4-{tmp_path.name}"
    rx, tx = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    sent = [can.Message(arbitration_id=0x100 + k % 4, data=bytes([k % 256, 1, 2, 3]), is_extended_id=False)
            for k in range(600)]
    out = tmp_path / "live.mf4"
    ready = threading.Event()
    sender = threading.Thread(target=lambda: (ready.wait(30), [tx.send(m) for m in sent]), daemon=True)
    sender.start()
    try:
        n = record_bus(rx, out, max_frames=len(sent), duration_s=60.0, on_ready=ready.set)
    finally:
        sender.join(30)
        rx.shutdown()
        tx.shutdown()
    back = _frames(out)
    assert n == len(sent) == len(back)
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(m.arbitration_id, bytes(m.data)) for m in sent]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".savgs-record-")]   # no temporary left


def test_daemon_process_records_mf4(tmp_path, artifact_path):
    """``savgs daemon --record run.mf4`` (the real process, virtual bus, no sensors: INIT): the MF4 holds
    every frame the daemon says it produced, with metadata, and no loop-side text log is left."""
    daemon_yaml, bus_yaml = daemon_process_files(tmp_path, artifact_path)
    out = tmp_path / "run.mf4"
    done = subprocess.run([sys.executable, "-m", "savgs", "daemon", "--daemon-config", str(daemon_yaml),
                           "--bus-config", str(bus_yaml), "--duration", "0.5", "--record", str(out), "--json"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    frames = _frames(out)
    assert len(frames) == summary["record"]["frames_produced"] + summary["record"]["frames_drained"] > 0
    assert read_meta(out)["consumption_order"] is True and read_meta(out)["format"] == "mf4"
    assert not (tmp_path / "run.mf4.partial.log").exists()
    codec = load_codec()
    assert {codec.decode(m).name for m in frames} == set(SHIPPED_NETWORK.output_frames)   # the ECU's own frames only
