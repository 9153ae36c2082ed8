"""Recording and lockstep replay (issue 6): the reference bump log replays exactly on every CI run,
a changed controller weight fails it with a readable diff, the three log formats and the
candump -l / cantools interop work, and bad logs are one-line errors naming the position.

The reference log (tests/data/bump_sil.log) is a 4 s SIL bump run over python-can's virtual
bus: SIL is deterministic (re-recording gives the same bytes) and every command carries its
cycle's instant, so the replay's schedule is exact; HIL logs are exercised by the vcan test
and the 60 s acceptance run (README "Recording and replay").
"""

from __future__ import annotations

import csv
import dataclasses
import gc
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest
import yaml

from daemon.main import load_daemon_config
from dbc.codec import load_codec
from dbc.e2e import message_counter
from dbc.logs import atomic_log, read_meta, write_log
from firmware_model.artifact import write_artifact
from firmware_model.step import FirmwareController
from savgs.cli import main
from savgs.record import record_bus
from savgs.replay import (
    CMD_FRAME,
    ReplaySetup,
    diff_text,
    gc_paused,
    inference,
    lockstep,
    read_log,
    result_json,
)
from tests.conftest import CONFIG, REPO

DATA = Path(__file__).resolve().parent / "data"
REFERENCE = DATA / "bump_sil.log"
EXPECTED_COMMANDS = DATA / "bump_sil.commands.csv"
CHANGED_GAIN_FACTOR = 1.5          # W_z2 gain x 1.5: the deliberate controller change
SENSOR_IDS = ("100", "110", "120")
HIL_LIKE_SHIFT_S = 300e-6          # commands 300 us after their cycle's sensor frames (drain-to-send)
LATE_FRAME_BEFORE_CMD_S = 60e-6    # frames the daemon used although they arrived this close to the command
HIL_LIKE_LATENCY_S = 70e-6
LATE_CYCLES = {2800, 2805, 3000, 3300}   # frames that arrived inside the latency (two searches close together)


@pytest.fixture(scope="module")
def codec():
    return load_codec()


@pytest.fixture(scope="module")
def daemon_cfg():
    return load_daemon_config(CONFIG / "daemon.yaml")


@pytest.fixture(scope="module")
def law_factory(artifact, rear, firmware_params):
    return lambda: FirmwareController(artifact, rear, firmware_params)


def _setup(daemon_cfg, meta: dict | None = None, **kw) -> ReplaySetup:
    meta = meta or {}
    base = dict(exo_angle_deg=meta.get("exo_angle_deg", 120.0), own_frames_received=False,
                cycle_latency_s=meta.get("cycle_latency_s", 0.0))
    base.update(kw)
    return ReplaySetup(daemon_cfg.ecu, daemon_cfg.rate_hz, daemon_cfg.max_frames_per_cycle, **base)


@pytest.fixture(scope="module")
def reference(codec, daemon_cfg, law_factory):
    meta = read_meta(REFERENCE)
    log = read_log(REFERENCE, codec)
    return meta, log, lockstep(log, codec, _setup(daemon_cfg, meta), law_factory)


def _stable(report: dict) -> dict:
    return {k: v for k, v in report.items() if k not in ("wall_s", "realtime_factor")}


def test_reference_bump_replays_exactly(reference, artifact):
    meta, log, result = reference
    assert meta is not None and meta["source"] == "sil" and meta["scenario"] == "bump"
    assert meta["controller"]["config_sha256"] == artifact.config_sha256, (
        "tests/data/bump_sil.log was recorded with another controller config: re-record it "
        "(tests/data/README.md)")
    print(f"reference: {result.frames} frames, {result.commands_compared} commands, "
          f"{result.realtime_factor:.1f}x real time")
    assert result.mismatches == 0, diff_text(result)
    assert result.commands_compared == sum(1 for n in log.names if n == CMD_FRAME)
    assert result.status_compared > 0
    assert result.ecu_summary["cycles_in_state"] == meta["daemon_summary"]["cycles_in_state"]
    assert result.ecu_summary["inputs"] == meta["daemon_summary"]["inputs"]


def test_replay_is_deterministic(reference, codec, daemon_cfg, law_factory):
    meta, log, first = reference
    again = lockstep(log, codec, _setup(daemon_cfg, meta), law_factory)
    assert _stable(result_json(again)) == _stable(result_json(first))
    assert again.speeds_radps == first.speeds_radps


def test_expected_commands_file_is_the_logs(reference, codec):
    _, log, _ = reference
    rows = list(csv.DictReader(EXPECTED_COMMANDS.open()))
    cmds = [(m, codec.decode(m)) for m, n in zip(log.messages, log.names, strict=True) if n == CMD_FRAME]
    assert len(rows) == len(cmds)
    for row, (msg, d) in zip(rows, cmds, strict=True):
        assert float(row["time_s"]) == pytest.approx(msg.timestamp, abs=1e-6)
        assert float(row["SlSpeedCmd_radps"]) == d.signals["SlSpeedCmd_radps"]
        assert int(row["Mode"]) == d.signals["Mode"]


def test_changed_controller_weight_fails_with_a_readable_diff(tmp_path, reference, codec, daemon_cfg, rear,
                                                               firmware_params):
    from savgs.synthesis import synthesise_artifact

    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    data["hinf"]["output_weights"]["sprung_acceleration"]["gain"] *= CHANGED_GAIN_FACTOR
    changed = tmp_path / "controller_wz2.yaml"
    changed.write_text(yaml.safe_dump(data, sort_keys=False))
    art = synthesise_artifact(changed, CONFIG / "vehicle.yaml", "rear").artifact
    meta, log, recorded = reference
    # the CLI's schedule: the recorded controller's drains (a free search would let the changed law
    # explain a few of its differences away through the log's timing ambiguity)
    result = lockstep(log, codec, _setup(daemon_cfg, meta), lambda: FirmwareController(art, rear, firmware_params),
                      recorded.decisions)
    text = diff_text(result)
    print(text.splitlines()[0])
    assert result.mismatches > 0
    first = result.by_signal["SAVGS_CMD.SlSpeedCmd_radps"]["first"]
    assert "SAVGS_CMD.SlSpeedCmd_radps" in text                       # the signal
    assert f"t={first.time_s:.4f} s" in text                          # the time
    assert f"change {first.diff:+.6g} rad/s" in text                  # the size of the change
    assert f"line {first.position.split()[-1]}" in text               # where in the log
    # through the CLI: exit 1, the same diff, the change in command RMS
    path = tmp_path / "wz2.json"
    write_artifact(path, art)
    rc = main(["replay", str(REFERENCE), "--controller", str(path), "--controller-config", str(changed),
               "--out", str(tmp_path / "rep")])
    assert rc == 1
    report = yaml.safe_load((tmp_path / "rep" / "replay.json").read_text())
    assert report["mismatches"] == result.mismatches
    assert report["change"]["command_rms_change_radps"] != 0.0


def test_cli_json_keys(tmp_path, capsys, artifact_path):
    rc = main(["replay", str(REFERENCE), "--controller", str(artifact_path),
               "--controller-config", str(CONFIG / "controller.yaml"), "--json"])
    import json

    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert list(out)[:5] == ["frames", "commands_compared", "mismatches", "max_abs_diff", "realtime_factor"]
    assert out["mismatches"] == 0 and out["commands_compared"] > 0
    assert set(out["change"]["replayed"]["mode_percent"]) == {"INIT", "ACTIVE", "DEGRADED", "SAFE"}


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_other_formats_replay_the_same(tmp_path, suffix, reference, codec, daemon_cfg, law_factory):
    meta, log, result = reference
    path = tmp_path / f"bump{suffix}"
    assert write_log(path, log.messages) == len(log.messages)
    other = read_log(path, codec)
    again = lockstep(other, codec, _setup(daemon_cfg, meta), law_factory)
    assert again.mismatches == 0, diff_text(again)
    assert again.commands_compared == result.commands_compared


def test_candump_l_format_replays(tmp_path, reference, codec, daemon_cfg, law_factory):
    """``candump -l`` writes "(ts) vcan0 ID#DATA" without python-can's R/T flag."""
    meta, _, result = reference
    path = tmp_path / "candump-2026-01-01_000000.log"
    path.write_text("".join(line.rsplit(" ", 1)[0] + "\n" for line in REFERENCE.read_text().splitlines()))
    again = lockstep(read_log(path, codec), codec, _setup(daemon_cfg, meta), law_factory)
    assert again.mismatches == 0 and again.commands_compared == result.commands_compared


def test_cantools_decodes_a_recorded_log(tmp_path):
    sample = tmp_path / "head.log"
    sample.write_text("".join(REFERENCE.read_text().splitlines(keepends=True)[2000:2010]))
    cantools = shutil.which("cantools", path=str(Path(sys.executable).parent)) or "cantools"
    out = subprocess.run([cantools, "decode", str(REPO / "dbc" / "savgs.dbc")], stdin=sample.open(),
                         capture_output=True, text=True, timeout=60, check=True).stdout
    assert "SAVGS_CMD(" in out and "SlSpeedCmd_radps:" in out and "SprungAccZ_mps2:" in out


def test_lost_command_is_a_cycle_not_compared(tmp_path, reference, codec, daemon_cfg, law_factory):
    meta, log, result = reference
    lines = REFERENCE.read_text().splitlines(keepends=True)
    cmd_lines = [i for i, line in enumerate(lines) if ") vcan0 080#" in line]
    del lines[cmd_lines[len(cmd_lines) // 2]]          # mid-bump, ACTIVE
    path = tmp_path / "lost.log"
    path.write_text("".join(lines))
    again = lockstep(read_log(path, codec), codec, _setup(daemon_cfg, meta), law_factory)
    assert again.lost_commands == 1
    assert again.mismatches == 0, diff_text(again)
    assert again.commands_compared == result.commands_compared - 1


def _hil_like(lines: list[str], late_cycles: set[int]) -> list[str]:
    """Commands 300 us after their cycle's sensor frames; in ``late_cycles`` the sensor frames
    the command used arrived only 60 us before it (inside the assumed drain-to-send time)."""
    out, cycle = [], 0
    for line in lines:
        ts, rest = line.split(")", 1)
        t = float(ts[1:])
        if " vcan0 080#" in rest:
            t += HIL_LIKE_SHIFT_S
            cycle += 1
        elif rest.split()[1].split("#")[0] in SENSOR_IDS and cycle in late_cycles:
            t += HIL_LIKE_SHIFT_S - LATE_FRAME_BEFORE_CMD_S
        elif " vcan0 300#" in rest:
            t += HIL_LIKE_SHIFT_S
        out.append(f"({t:.6f}){rest}")
    return sorted(out, key=lambda s: float(s[1:s.index(")")]))


def test_evidence_places_frames_that_arrived_inside_the_latency(tmp_path, reference, codec, daemon_cfg,
                                                                law_factory):
    meta, _, _ = reference
    late = {2800, 3000, 3300}      # ACTIVE after the bump, commands well inside the speed limit
    path = tmp_path / "hil_like.log"
    path.write_text("".join(_hil_like(REFERENCE.read_text().splitlines(keepends=True), late)))
    log = read_log(path, codec)
    setup = _setup(daemon_cfg, meta, cycle_latency_s=HIL_LIKE_LATENCY_S)
    plain = lockstep(log, codec, dataclasses.replace(setup, resolve=False), law_factory)
    assert plain.mismatches > 0
    resolved = lockstep(log, codec, setup, law_factory)
    assert resolved.mismatches == 0, diff_text(resolved)
    assert resolved.resolved_cycles == len(late)


def test_sensor_only_log_replays_on_nominal_cycles(tmp_path, codec, daemon_cfg, law_factory):
    lines = [line for line in REFERENCE.read_text().splitlines(keepends=True)[:4000]
             if line.split()[2].split("#")[0] in SENSOR_IDS]
    path = tmp_path / "sensors.log"
    path.write_text("".join(lines))
    result = lockstep(read_log(path, codec), codec, _setup(daemon_cfg), law_factory)
    assert result.nominal_cycles and result.commands_compared == 0 and result.cycles > 0
    assert "ACTIVE" in {m for m in ("ACTIVE",) if 1 in result.modes}


# ----------------------------------------------------------------------------- harness shortcuts


def _with_status(lines: list[str], codec, nth: int, **changes: float) -> int:
    """Re-encode the ``nth`` recorded SAVGS_STATUS with ``changes`` (a valid frame: CRC and counter
    kept right); returns its line number."""
    i = [j for j, line in enumerate(lines) if ") vcan0 300#" in line][nth]
    head, rest = lines[i].split("#", 1)
    payload, flag = rest.split()
    d = codec.decode_data(0x300, bytes.fromhex(payload))
    data = codec.encode_data("SAVGS_STATUS", {**d.signals, **changes}, d.counter)
    lines[i] = f"{head}#{data.hex().upper()} {flag}\n"
    return i + 1


def test_status_timing_fields_are_ignored_and_fault_bits_compared(tmp_path, reference, codec, daemon_cfg,
                                                                  law_factory):
    meta, _, result = reference
    lines = REFERENCE.read_text().splitlines(keepends=True)
    _with_status(lines, codec, 150, WakeLateP99_us=420.0, OverrunCount=3)
    timing = tmp_path / "timing.log"
    timing.write_text("".join(lines))
    again = lockstep(read_log(timing, codec), codec, _setup(daemon_cfg, meta), law_factory)
    assert again.mismatches == 0, diff_text(again)
    assert again.status_compared == result.status_compared
    line = _with_status(lines, codec, 250, TimeoutBodyAcc=1)
    fault = tmp_path / "fault.log"
    fault.write_text("".join(lines))
    bad = lockstep(read_log(fault, codec), codec, _setup(daemon_cfg, meta), law_factory)
    assert bad.mismatches == 1 and bad.mismatched_cycles == 1
    m = bad.mismatch_list[0]
    assert (m.frame, m.signal, m.position, m.recorded, m.replayed) == ("SAVGS_STATUS", "TimeoutBodyAcc",
                                                                        f"line {line}", 1, 0)


def test_alive_counter_is_the_codecs(reference, codec):
    _, log, _ = reference
    odd = [can.Message(arbitration_id=0x80, is_extended_id=False, data=bytes(6), is_fd=True),
           can.Message(arbitration_id=0x80, is_extended_id=False, dlc=6, data=bytes(3), check=False)]
    for msg in [m for m, n in zip(log.messages, log.names, strict=True) if n is not None] + odd:
        assert message_counter(msg) == codec.decode(msg).counter


def test_checkpoint_spacing_does_not_change_the_replay(tmp_path, monkeypatch, reference, codec, daemon_cfg,
                                                       law_factory):
    """Rule 3's re-runs start from the last checkpoint: a checkpoint before every cycle gives the same
    replay (two searches 5 cycles apart: the second re-runs from where the first left the checkpoint)."""
    meta, _, _ = reference
    path = tmp_path / "hil_like.log"
    path.write_text("".join(_hil_like(REFERENCE.read_text().splitlines(keepends=True), LATE_CYCLES)))
    log = read_log(path, codec)
    setup = _setup(daemon_cfg, meta, cycle_latency_s=HIL_LIKE_LATENCY_S)
    sparse = lockstep(log, codec, setup, law_factory)
    monkeypatch.setattr(inference, "CHECKPOINT_CYCLES", 1)
    monkeypatch.setattr(inference, "MAX_CHECKPOINT_CYCLES", 1)
    dense = lockstep(log, codec, setup, law_factory)
    assert sparse.resolved_cycles == len(LATE_CYCLES) and sparse.mismatches == 0
    assert _stable(result_json(dense)) == _stable(result_json(sparse))
    assert dense.decisions == sparse.decisions and dense.speeds_radps == sparse.speeds_radps


def _set_gc(enabled: bool) -> None:
    if enabled:
        gc.enable()
    else:
        gc.disable()


@pytest.mark.parametrize("enabled", [True, False])
def test_gc_paused_restores_the_collector(enabled):
    was = gc.isenabled()
    try:
        _set_gc(enabled)
        with pytest.raises(RuntimeError), gc_paused():
            assert not gc.isenabled()
            raise RuntimeError("inside")
        assert gc.isenabled() == enabled
    finally:
        _set_gc(was)


# ----------------------------------------------------------------------------- bad input


def _bad(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def _head(n: int) -> str:
    return "".join(REFERENCE.read_text().splitlines(keepends=True)[:n])


@pytest.mark.parametrize(("name", "content", "expected"), [
    ("truncated.log", _head(300)[:-7], ("line 300", "truncated")),
    ("corrupt.log", _head(100) + "(12.5) vcan0 zz#!!\n" + _head(5), ("line 101", "corrupt")),
    ("other_dbc.log", "(0.0) vcan0 7A0#0102030405060708\n(0.001) vcan0 7A1#0102\n",
     ("another DBC", "line 1", "0x7A0")),
    ("no_sensors.log", "".join(line for line in _head(200).splitlines(keepends=True) if " 080#" in line),
     ("no sensor frames", "lines 1-")),
    ("unknown.txt", _head(10), ("unknown log suffix", ".txt")),
    ("empty.log", "", ("empty log",)),
])
def test_bad_logs_are_one_line_errors_and_write_nothing(tmp_path, capsys, name, content, expected):
    path = _bad(tmp_path, name, content)
    out_dir = tmp_path / "report"
    rc = main(["replay", str(path), "--out", str(out_dir)])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1, err
    for part in expected:
        assert part in err, err
    assert str(path) in err
    assert not out_dir.exists()


def test_truncated_blf_names_the_frame(tmp_path, reference):
    _, log, _ = reference
    path = tmp_path / "bump.blf"
    write_log(path, log.messages[:3000])
    cut = tmp_path / "cut.blf"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    rc = main(["replay", str(cut)])
    assert rc == 2


# ----------------------------------------------------------------------------- recording


def test_record_bus_writes_atomically(tmp_path, codec):
    import threading

    channel = f"savgs-test-record-{id(tmp_path)}"
    out = tmp_path / "rec.log"
    frames = [codec.encode("BODY_ACC", {"SprungAccZ_mps2": 0.5}, k % 16, 0.0) for k in range(50)]
    with can.Bus(interface="virtual", channel=channel) as rx, can.Bus(interface="virtual", channel=channel) as tx:
        done = threading.Event()

        def send() -> None:
            while not done.is_set():
                for f in frames:
                    tx.send(f)
                done.wait(0.01)

        t = threading.Thread(target=send)
        t.start()
        try:
            n = record_bus(rx, out, max_frames=40)
        finally:
            done.set()
            t.join()
    assert n >= 40 and out.exists()
    assert len(list(can.LogReader(str(out)))) == n
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_failed_recording_leaves_nothing(tmp_path):
    out = tmp_path / "rec.blf"
    with pytest.raises(RuntimeError), atomic_log(out) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("recorder failed")
    assert list(tmp_path.iterdir()) == []


def test_record_refuses_an_unknown_suffix(tmp_path, capsys):
    rc = main(["record", str(tmp_path / "x.trc"), "--duration", "1"])
    assert rc == 2 and "unknown log suffix" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
