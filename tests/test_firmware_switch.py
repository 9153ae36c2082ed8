"""The daemon's ``firmware: python | c`` (daemon/firmware.py) and ``--firmware`` on replay, simulate and
bench timing: the C build runs the daemon's same cycle (validity, state, limits) with the C step and the
C codec, and gives the Python build's frames and commands (DESIGN.md §5: generated, held equal by tests)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import ConfigError
from daemon.firmware import FIRMWARE_FACTORIES, firmware_codec, law_factory
from daemon.main import ecu_codec, load_daemon_config, load_network, make_control_laws
from dbc.ccodec import CWireCodec
from dbc.codec import Codec, EncodeError, load_codec
from dbc.contract import control_rate_hz, load_contract
from firmware_model.c_law import CFirmwareController, as_firmware
from firmware_model.step import FirmwareController
from savgs import mil
from savgs.replay import session
from savgs.runners import RunRequest, load_controller, load_setup
from savgs.runners.level_sil import run_sil_pair
from sim_bridge.sensors import load_sensors, make_sensors
from tests.conftest import CONFIG, REPO

DATA = Path(__file__).resolve().parent / "data"
REFERENCE_LOG = DATA / "bump_sil.log"
WIRE_STEP_RAD_S = 0.001          # SlSpeedCmd_radps resolution (dbc/savgs.dbc)
CODEC = load_codec()
WIRE = firmware_codec("c", CODEC, "test")


def _cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "savgs", *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, check=False, timeout=600)


# ------------------------------------------------------------------ the setting


def test_shipped_default_is_the_python_build():
    cfg = load_daemon_config(CONFIG / "daemon.yaml")
    assert cfg.firmware == "python" and cfg.control_law.factory is None
    assert law_factory(cfg.firmware, cfg.control_law.factory) == FIRMWARE_FACTORIES["python"]
    assert ecu_codec(cfg, CODEC) is CODEC


def test_c_build_gives_the_c_law_and_the_c_codec(artifact_path):
    cfg = load_daemon_config(CONFIG / "daemon.yaml")
    c = dataclasses.replace(cfg, firmware="c", control_law=dataclasses.replace(
        cfg.control_law, args={"artifact": str(artifact_path)}))
    laws = make_control_laws(c, load_network(c)[1])
    assert laws and all(isinstance(law, CFirmwareController) for law in laws.values())
    assert isinstance(ecu_codec(c, CODEC), CWireCodec)
    # an explicit factory still wins over the build's own (tests and other laws plug in there)
    explicit = dataclasses.replace(c, control_law=dataclasses.replace(
        c.control_law, factory=FIRMWARE_FACTORIES["python"]))
    assert all(isinstance(law, FirmwareController) for law in make_control_laws(
        explicit, load_network(explicit)[1]).values())


def test_bad_firmware_value_is_one_line_naming_file_and_field(tmp_path):
    data = yaml.safe_load((CONFIG / "daemon.yaml").read_text())
    data["firmware"] = "fpga"
    bad = tmp_path / "daemon.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"daemon\.yaml: firmware: must be one of \['python', 'c'\]"):
        load_daemon_config(bad)
    proc = _cli("daemon", "--daemon-config", str(bad), "--duration", "0.1")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "firmware" in proc.stderr and "Traceback" not in proc.stderr
    with pytest.raises(ValueError, match="firmware must be one of"):
        as_firmware(object(), "fpga")   # type: ignore[arg-type]


def test_c_build_on_the_fd_network_is_refused_naming_the_dbc_frame_and_field(tmp_path):
    """The C codec implements classic CAN under E2E profile 2: the full car's FD network (profile 5,
    SecOC) is refused with one line, at the API and at the CLI, never a traceback."""
    codec_fd = load_codec(REPO / "dbc" / "savgs_fd.dbc")
    with pytest.raises(ConfigError, match=r"daemon_full\.yaml: firmware: c: .*savgs_fd\.dbc: frame \w+: the C codec "
                                          r"implements classic CAN frames with E2E profile 2 only"):
        firmware_codec("c", codec_fd, "daemon_full.yaml")
    patch = tmp_path / "daemon_full_c.yaml"
    patch.write_text(f"base: {CONFIG / 'daemon_full.yaml'}\nnetwork: {CONFIG / 'network_full.yaml'}\nfirmware: c\n")
    proc = _cli("daemon", "--daemon-config", str(patch), "--bus-config", str(CONFIG / "bus_full.yaml"),
                "--duration", "0.1")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "savgs_fd.dbc" in proc.stderr and "Traceback" not in proc.stderr


# ------------------------------------------------------------------ the C codec in the cycle's place


@st.composite
def _messages(draw):
    """Frames as they may come off a bus: the contract's frames with arbitrary payloads (bad CRCs,
    counters and ranges included), wrong DLCs, unknown and extended IDs, remote, error and FD frames."""
    spec = draw(st.sampled_from(list(CODEC.frames.values())))
    kind = draw(st.sampled_from(["ok", "ok", "ok", "dlc", "unknown", "extended", "remote", "error", "fd"]))
    dlc = spec.dlc if kind != "dlc" else draw(st.integers(0, 8).filter(lambda n: n != spec.dlc))
    data = draw(st.binary(min_size=dlc, max_size=dlc))
    frame_id = spec.frame_id if kind != "unknown" else draw(st.sampled_from([0x7FF, 0x001, 0x555]))
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=kind == "extended",
                       is_remote_frame=kind == "remote", is_error_frame=kind == "error", is_fd=kind == "fd",
                       timestamp=1.0)


@settings(max_examples=600, deadline=None)
@given(_messages())
def test_c_wire_codec_decodes_every_frame_as_cantools(msg):
    assert WIRE.decode(msg) == CODEC.decode(msg)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(CODEC.frames)), st.data())
def test_c_wire_codec_encodes_as_cantools(frame, data):
    ranges = CODEC.frames[frame].ranges
    signals = {s: data.draw(st.floats(lo, hi, allow_nan=False)) for s, (lo, hi) in ranges.items()}
    counter = data.draw(st.integers(0, 15))
    got, want = WIRE.encode(frame, signals, counter, 2.5), CODEC.encode(frame, signals, counter, 2.5)
    assert (got.arbitration_id, bytes(got.data), got.timestamp, got.is_fd, got.is_extended_id) == \
           (want.arbitration_id, bytes(want.data), want.timestamp, want.is_fd, want.is_extended_id)


@pytest.mark.parametrize("frame, signals, counter", [
    ("SAVGS_CMD", {"SlSpeedCmd_radps": 1e9, "SlAngleCmd_rad": 1.0, "EcuMode": 1}, 0),   # out of range
    ("SAVGS_CMD", {"SlSpeedCmd_radps": math.nan, "SlAngleCmd_rad": 1.0, "EcuMode": 1}, 0),
    ("BODY_ACC", {}, 0),
    ("BODY_ACC", {"SprungAccZ_mps2": 1.0}, 16),
    ("NO_SUCH_FRAME", {}, 0),
])
def test_c_wire_codec_refuses_as_cantools(frame, signals, counter):
    with pytest.raises(EncodeError) as want:
        Codec.encode(CODEC, frame, signals, counter)
    with pytest.raises(EncodeError) as got:
        WIRE.encode(frame, signals, counter)
    assert str(got.value) == str(want.value)


# ------------------------------------------------------------------ replay, MIL and SIL on both builds


def _replay(firmware: str) -> tuple[dict, object]:
    return session.replay_lockstep(session.ReplayRequest(log=REFERENCE_LOG, firmware=firmware), load_codec())


def test_reference_log_replays_identically_on_both_builds():
    """The log was recorded with the Python build; the C build (step and codec) replays it with no
    mismatch and sends the same commands cycle by cycle (float64 step: within 1e-9 rad/s)."""
    py_report, py = _replay("python")
    c_report, c = _replay("c")
    assert (py_report["firmware"], c_report["firmware"]) == ("python", "c")
    for report in (py_report, c_report):
        assert report["mismatches"] == 0 and report["commands_compared"] > 3900
        assert report["realtime_factor"] > 0 and report["wall_s"] >= report["lockstep_wall_s"]
    assert c.modes == py.modes and c.ecu_summary == py.ecu_summary
    assert np.max(np.abs(np.subtract(c.speeds_radps, py.speeds_radps))) <= 1e-9
    assert np.max(np.abs(py.speeds_radps)) > 1.0     # the commands are not trivially zero


def test_replay_cli_firmware_c_json(tmp_path):
    proc = _cli("replay", str(REFERENCE_LOG), "--firmware", "c", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert list(report)[:5] == ["frames", "commands_compared", "mismatches", "max_abs_diff", "realtime_factor"]
    assert report["firmware"] == "c" and report["mismatches"] == 0


def test_mil_on_both_builds_gives_the_same_run(artifact_path):
    req = RunRequest("road_c", controller=artifact_path, duration_s=1.0)
    setup = load_setup(req)
    runs = {}
    for firmware in ("python", "c"):
        r = dataclasses.replace(req, firmware=firmware)
        controller = load_controller(r, setup.corner)
        assert isinstance(controller, CFirmwareController) == (firmware == "c")
        sensors = make_sensors(load_sensors(r.configs.sensors, control_rate_hz(*load_contract())))
        runs[firmware] = mil.run_savgs(setup.corner, setup.actuator, setup.inputs, controller, sensors)
    py, c = runs["python"].commands_rad_s, runs["c"].commands_rad_s
    assert np.max(np.abs(py)) > 0.05 and np.max(np.abs(c - py)) <= 1e-9


def test_sil_honours_the_daemon_firmware(artifact_path):
    """SIL on the C build (step and codec inside EcuCore): the same commands on the wire as the Python build."""
    req = RunRequest("road_c", level="sil", controller=artifact_path, duration_s=0.6)
    setup = load_setup(req)
    results = {}
    for firmware in ("python", "c"):
        r = dataclasses.replace(req, firmware=firmware)
        results[firmware] = run_sil_pair(r, setup, load_controller(dataclasses.replace(r, firmware=None),
                                                                   setup.corner))
    py, c = (results[f].node.ground_truth().omega_cmd_rad_s for f in ("python", "c"))
    assert np.max(np.abs(py)) > 0.05
    assert np.max(np.abs(np.asarray(c) - np.asarray(py))) <= WIRE_STEP_RAD_S / 2
    assert results["c"].result.ecu_summary == results["python"].result.ecu_summary
