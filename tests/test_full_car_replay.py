"""Full-car record and replay (issue 12): a daemon-side HIL log of the four-corner daemon on the
isolated CAN FD bus replays in lockstep with 0 mismatches, from .log and from .blf (FD frames with
bit-rate switch kept by both writers), the alive counters read per contract frame (profile 5: 8
bits). No wall-clock figure is asserted; the 60 s figures are in the closing note.
"""

from __future__ import annotations

import json
import shutil

import can
import pytest

from daemon.main import load_daemon_config, load_network
from dbc.logs import read_meta, write_meta
from savgs import full_car_mil as fcm
from savgs.cli import main
from savgs.hil import run_hil
from savgs.replay import CMD_FRAME, read_log, recorder_gaps
from savgs.runners.full_car import FullLevelRequest, hil_request
from sim_bridge.full_car_roads import full_car_inputs
from tests.conftest import CONFIG

pytestmark = pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
RUN_S = 3.0
DAEMON_FULL = CONFIG / "daemon_full.yaml"


@pytest.fixture(scope="module")
def hil_run(tmp_path_factory, axle_artifacts):
    from firmware_model.full_car import load_full_car

    req = FullLevelRequest(fcm.FullCarRequest(scenario="road_a", duration_s=RUN_S, artifacts=axle_artifacts),
                           level="hil", bus="isolated", record=True)
    inputs = full_car_inputs(load_full_car(CONFIG / "full_car.yaml"), str(CONFIG / "scenarios.yaml"), "road_a",
                             fcm.PLANT_STEP_S, RUN_S)
    return run_hil(hil_request(req, inputs, tmp_path_factory.mktemp("full_record") / "hil"))


def _replay(path, daemon_yaml, capsys) -> tuple[int, dict]:
    rc = main(["replay", str(path), "--daemon-config", str(daemon_yaml), "--json"])
    return rc, json.loads(capsys.readouterr().out)


def test_full_car_daemon_log_replays_exactly(hil_run, capsys):
    log_path = hil_run.daemon_record_path
    meta = read_meta(log_path)
    assert meta["consumption_order"] is True
    codec, network = load_network(load_daemon_config(DAEMON_FULL))
    log = read_log(log_path, codec)
    sent = [m for m, n in zip(log.messages, log.names, strict=True) if n == CMD_FRAME and not m.is_rx]
    assert sent and all(m.is_fd and m.bitrate_switch and m.dlc == 24 for m in sent)
    assert len(sent) == hil_run.daemon_summary["ecu"]["commands"]
    # profile-5 counters run to 255: a 16-modulo reading would see gaps in every command stream
    assert recorder_gaps(log, consumption_order=True)["lost_frames"].get(CMD_FRAME, 0) == 0
    assert max(log.counter(i) for i, n in enumerate(log.names) if n == CMD_FRAME) > 16
    rc, out = _replay(log_path, hil_run.workdir / "daemon.yaml", capsys)
    assert rc == 0, out["mismatch_list"][:5]
    assert out["mismatches"] == 0 and out["max_abs_diff"] == 0.0
    assert out["commands_compared"] == len(sent)
    assert out["status_compared"] > 0


def test_full_car_log_as_blf_keeps_fd_and_replays(hil_run, tmp_path, capsys):
    src = hil_run.daemon_record_path
    blf = tmp_path / "daemon_frames.blf"
    with can.Logger(str(blf)) as writer:
        for msg in can.LogReader(str(src)):
            writer.on_message_received(msg)
    write_meta(blf, {**read_meta(src), "log": str(blf)})
    a, b = list(can.LogReader(str(src))), list(can.LogReader(str(blf)))
    assert len(a) == len(b)
    assert all((x.is_fd, x.bitrate_switch, x.dlc, bytes(x.data), x.is_rx) ==
               (y.is_fd, y.bitrate_switch, y.dlc, bytes(y.data), y.is_rx) for x, y in zip(a, b, strict=True))
    rc, out = _replay(blf, hil_run.workdir / "daemon.yaml", capsys)
    assert rc == 0 and out["mismatches"] == 0, out["mismatch_list"][:5]


def test_quarter_car_network_is_the_default_replay_contract():
    codec, network = load_network(load_daemon_config(CONFIG / "daemon.yaml"))
    assert [c.name for c in network.corners] == ["RL"] and not codec.frame(CMD_FRAME).fd
