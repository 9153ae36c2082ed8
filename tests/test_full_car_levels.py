"""The full car on the CAN FD network at SIL: the simulator node for the whole car, the daemon's
cycle for four corners, the level runner against the MIL, the corner-fault domains, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from daemon.main import load_daemon_config
from dbc.contract import FULL_NETWORK_PATH, load_contract
from dbc.e2e import E2ESender
from dbc.secoc import load_secoc
from savgs import full_car_mil as fcm
from savgs.runners.full_car import CornerFault, FullLevelRequest, run_full
from sim_bridge.full_car_node import FullCarTruth, node_for_config
from sim_bridge.node import SimNode, load_sim_config
from tests.conftest import CONFIG, REPO
from tests.test_full_car import _full_car_copy

PERIOD_S = 1e-3


@pytest.fixture(scope="module")
def node():
    return node_for_config(load_sim_config(CONFIG / "sim_full.yaml"), "bump", 0.5)


def test_sim_config_picks_the_node_by_network():
    assert isinstance(node_for_config(load_sim_config(CONFIG / "sim.yaml"), "bump", 0.01), SimNode)


def test_node_plays_every_corner_frame_in_id_order(node):
    codec, network = load_contract(FULL_NETWORK_PATH)
    ids = sorted(codec.frame(c.input_frames[0]).frame_id for c in network.corners)
    first = node.advance(0.0)
    second = node.advance(PERIOD_S)
    for frames, counter in ((first, 0), (second, 1)):
        assert [f.arbitration_id for f in frames] == ids
        for f in frames:
            assert f.is_fd and f.bitrate_switch and f.dlc == 20
            d = codec.decode(f)
            assert d.usable and d.counter == counter
    # corners differ (independent noise), the left/right pairs see the same road and stay close
    acc = [codec.decode(f).signals["SprungAccZ_mps2"] for f in second]
    assert len(set(acc)) > 1


def test_each_drive_follows_its_own_corner_command(node):
    codec, network = load_contract(FULL_NETWORK_PATH)
    corner = network.corners[1]
    signals = {}
    for c in network.corners:
        signals[c.command["mode"].signal] = 1            # ACTIVE
        signals[c.command["sl_speed_cmd_rad_s"].signal] = 1.0 if c is corner else 0.0
        signals[c.command["sl_angle_cmd_rad"].signal] = 1.5
    t = node.until_s + PERIOD_S
    unauthenticated = codec.encode(network.command_frames[0], signals, 0, t)   # SecOC bytes 0
    cmd = E2ESender(codec, load_secoc(codec, network).sender()).encode(network.command_frames[0], signals, t)
    node.advance(t, [unauthenticated, cmd])
    node.advance(t + 2 * PERIOD_S)
    truth = node.ground_truth()
    last = truth.omega_cmd_rad_s[-1]
    i = truth.corners.index(corner.name)
    assert last[i] == 1.0 and np.count_nonzero(last) == 1
    assert truth.command_live[-1].all()
    assert node.metrics()["commands"][corner.name]["applied"] == 1
    assert node.metrics()["commands"][corner.name]["rejected"]["auth"] == 1


def test_ground_truth_round_trips(node, tmp_path):
    truth = node.ground_truth()
    truth.save(tmp_path / "gt.npz")
    back = FullCarTruth.load(tmp_path / "gt.npz")
    assert back.corners == truth.corners and np.array_equal(back.out_c, truth.out_c)


def test_sil_bump_matches_mil(axle_artifacts):
    """Same road, noise streams and controllers: the wire (quantisation, E2E, validity, one
    daemon cycle for four corners) changes the CM acceleration RMS ratio by < 2 % (issue 12)."""
    req = fcm.FullCarRequest(scenario="bump", duration_s=3.0, artifacts=axle_artifacts)
    mil = fcm.run_request(req).report()
    sil = run_full(FullLevelRequest(req, level="sil")).report()
    assert sil["level"] == "sil" and sil["vehicle"] == "full"
    assert tuple(sil["savgs"]) == fcm.METRIC_KEYS
    assert sil["safe_cycles"] == dict.fromkeys(("FL", "FR", "RL", "RR"), 0)
    for name, c in sil["ecu"]["corners"].items():
        assert c["cycles_in_state"]["ACTIVE"] > 2900, name
    ratio = sil["ratio"]["cm_acc_rms"] / mil["ratio"]["cm_acc_rms"]
    print(f"SIL/MIL cm_acc_rms ratio {ratio:.6f}")
    assert abs(ratio - 1.0) < 0.02
    assert sil["limits_respected"] and sil["energy_residual_rel"] < 1e-6
    # not a copy of the MIL: quantised wire values make the runs differ a little
    assert sil["savgs"]["cm_acc_rms"] != mil["savgs"]["cm_acc_rms"]


@pytest.mark.parametrize(("domain", "held"), [("corner", {"FL"}), ("axle", {"FL", "FR"}),
                                              ("vehicle", {"FL", "FR", "RL", "RR"})])
def test_corner_fault_reaches_its_domain_and_recovers(axle_artifacts, domain, held):
    req = fcm.FullCarRequest(scenario="bump", duration_s=0.75, artifacts=axle_artifacts)
    fault = CornerFault("FL", "silent", 0.3, 0.45)   # then 100 clean cycles of debounce before the end
    rep = run_full(FullLevelRequest(req, level="sil", fault=fault, fault_domain=domain)).report()
    assert {c for c, n in rep["safe_cycles"].items() if n > 0} == held
    for name, c in rep["ecu"]["corners"].items():
        assert c["state"] == "ACTIVE", name          # recovered after the debounce
        assert (c["held_by_supervisor_cycles"] > 0) == (name in held and name != "FL")
    assert rep["ecu"]["inputs"]["CORNER_FL"]["timeouts"] >= 1
    assert rep["fault_domain"] == domain


def test_crc_fault_is_never_used(axle_artifacts):
    req = fcm.FullCarRequest(scenario="bump", duration_s=0.7, artifacts=axle_artifacts)
    fault = CornerFault("RR", "crc", 0.3, 0.4)
    rep = run_full(FullLevelRequest(req, level="sil", fault=fault, fault_domain="corner")).report()
    assert rep["ecu"]["inputs"]["CORNER_RR"]["crc"] == 100
    assert {c for c, n in rep["safe_cycles"].items() if n > 0} == {"RR"}


def test_shipped_daemon_config_runs_the_full_network():
    cfg = load_daemon_config(CONFIG / "daemon_full.yaml")
    assert list(cfg.ecu.inputs) == ["CORNER_FL", "CORNER_FR", "CORNER_RL", "CORNER_RR"]
    quarter = load_daemon_config(CONFIG / "daemon.yaml")
    # a merge patch: every other section is the quarter car's daemon.yaml
    assert cfg.scheduler == quarter.scheduler and cfg.ecu.state == quarter.ecu.state
    assert cfg.ecu.supervisor == quarter.ecu.supervisor


def test_cli_full_sil_json(tmp_path, axle_artifacts):
    def edit(d):
        for axle, path in axle_artifacts.items():
            d["axles"][axle]["controller_artifact"] = path
    path = _full_car_copy(tmp_path, edit)
    res = subprocess.run([sys.executable, "-m", "savgs", "simulate", "--vehicle", "full", "--level", "sil",
                          "--full-car-config", str(path), "--scenario", "road_a", "--duration", "0.3", "--json"],
                         capture_output=True, text=True, timeout=300, cwd=REPO)
    assert res.returncode == 0, res.stderr
    rep = json.loads(res.stdout)
    for key in ("scenario", "level", "duration_s", "passive", "ecu", "bus", "savgs", "ratio", "limits_respected",
                "energy_residual_rel", "realtime_factor"):
        assert key in rep
    assert rep["level"] == "sil" and rep["bus"]["fd"] is True
    assert set(rep["ecu"]["corners"]) == {"FL", "FR", "RL", "RR"}
    bad = subprocess.run([sys.executable, "-m", "savgs", "simulate", "--vehicle", "full", "--level", "sil",
                          "--full-car-config", str(path), "--scenario", "road_a", "--passive-only"],
                         capture_output=True, text=True, timeout=300, cwd=REPO)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
