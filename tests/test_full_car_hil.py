"""The full car at HIL on a real CAN FD bus across OS processes (issue 12): the four-corner daemon
and the full-car simulator (or the full-car fault injector) on udp_multicast inside a lo-only
network namespace made by the launcher, every frame recorded by python-can's candump writer and
checked afterwards, per corner.

Faults: the simulator killed and restarted; one corner's sensor node silent; one corner's CRC
broken; one corner's SecOC MAC forged; one corner's frames replayed from 256 frames earlier (CRC,
MAC and alive counter valid: only the freshness can tell). The checks read the daemon's own
consumption-order log (``daemon --record``: every command it sent, every frame it drained), not the
bus recorder's, which loses frames on a loaded machine.
"SAFE within 10 ms" is checked as a number of daemon cycles (one SAVGS_CMD per cycle),
never against the wall clock; recovery as at least 90 % of the debounce in commands.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

from dbc.contract import FULL_NETWORK_PATH, load_contract
from dbc.secoc import AuthCheck, AuthVerdict, load_secoc
from firmware_model.full_car import load_full_car
from savgs import full_car_mil as fcm
from savgs.hil import run_hil
from savgs.runners.full_car import FullLevelRequest, hil_request
from sim_bridge.full_car_roads import full_car_inputs
from tests.conftest import CONFIG, REPO
from tests.test_full_car import _full_car_copy, axle_artifacts  # noqa: F401  (the module fixture)

pytestmark = pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
CYCLE_S = 1e-3
SAFE_WITHIN_CYCLES = 10        # issue 12: SAFE within 10 ms at 1 kHz
RECOVER_DEBOUNCE_CYCLES = 100  # config/daemon.yaml ecu.state.recover_debounce_cycles
CODEC, NETWORK = load_contract(FULL_NETWORK_PATH)
CORNERS = [c.name for c in NETWORK.corners]
MODES = CODEC.choices(NETWORK.command_frames[0], NETWORK.corners[0].command["mode"].signal)
SECOC = load_secoc(CODEC, NETWORK)
AUTH_FAULTS = ("mac", "replay")


def _request(tmp_path: Path, artifacts: dict[str, str], domain: str | None = None, **kw):
    req = FullLevelRequest(fcm.FullCarRequest(scenario="bump", artifacts=artifacts), level="hil", bus="isolated",
                           fault_domain=domain, record=True)
    inputs = full_car_inputs(load_full_car(CONFIG / "full_car.yaml"), str(CONFIG / "scenarios.yaml"), "bump",
                             fcm.PLANT_STEP_S)
    return dataclasses.replace(hil_request(req, inputs, tmp_path / "hil"), **kw)


def _commands(log: Path) -> list[tuple[float, dict[str, tuple[str, float]]]]:
    """Per SAVGS_CMD the daemon sent (its own log: every cycle, no recorder losses): its time and
    per corner (mode, speed)."""
    rows = []
    cmd_id = CODEC.frame(NETWORK.command_frames[0]).frame_id
    for msg in can.LogReader(str(log)):
        if msg.arbitration_id != cmd_id or msg.is_rx:   # its own udp_multicast echoes are drained too
            continue
        d = CODEC.decode(msg)
        assert d.usable, d.error
        rows.append((msg.timestamp, {c.name: (MODES[int(d.signals[c.command["mode"].signal])],
                                              d.signals[c.command["sl_speed_cmd_rad_s"].signal])
                                     for c in NETWORK.corners}))
    return rows


def _corner_frames(log: Path, corner: str) -> list[can.Message]:
    """The corner's frames the daemon drained (its own log), bus timestamps."""
    fid = CODEC.frame(NETWORK.corner(corner).input_frames[0]).frame_id
    return [m for m in can.LogReader(str(log)) if m.arbitration_id == fid and m.is_rx]


def _authentic(msg: can.Message, check: AuthCheck) -> bool:
    """Whether the frame passes SecOC at its bus time (``check``: the corner frame's state, in order)."""
    return CODEC.decode(msg).crc_ok and check.check(msg.data, msg.timestamp) is AuthVerdict.OK


def _check_fault(cmds, t_first_bad: float, t_end_bad: float, held: set[str]) -> None:
    """SAFE within 10 cycles for the held corners, zero speed through the fault; the others run on;
    every corner ACTIVE again after the debounce."""
    after = [c for c in cmds if t_first_bad <= c[0] <= t_end_bad]
    assert len(after) > 2 * SAFE_WITHIN_CYCLES
    for name in CORNERS:
        if name in held:
            i_safe = next(i for i, (_, m) in enumerate(after) if m[name][0] == "SAFE")
            print(f"{name}: SAFE {1e3 * (after[i_safe][0] - t_first_bad):.1f} ms after the fault ({i_safe + 1} cycles)")
            assert i_safe + 1 <= SAFE_WITHIN_CYCLES
            assert all(m[name][1] == 0.0 and m[name][0] in ("DEGRADED", "SAFE") for _, m in after[i_safe:])
        else:
            assert all(m[name][0] == "ACTIVE" for _, m in after), name
            assert any(m[name][1] != 0.0 for _, m in after), name
    later = [c for c in cmds if c[0] >= t_end_bad]
    for name in held:
        i_active = next(i for i, (_, m) in enumerate(later) if m[name][0] == "ACTIVE")
        print(f"{name}: ACTIVE again {i_active} cycles after the fault ended")
        assert i_active >= RECOVER_DEBOUNCE_CYCLES * 0.9
        assert any(m[name][1] != 0.0 for _, m in later[i_active:])


@pytest.mark.parametrize(("fault", "domain", "held"), [("silent", "corner", {"FR"}),
                                                       ("crc", "axle", {"RL", "RR"}),
                                                       ("silent", "vehicle", set(CORNERS)),
                                                       ("mac", "corner", {"FL"}),
                                                       ("replay", "corner", {"RR"})])
def test_one_corner_fault_on_the_bus(tmp_path, axle_artifacts, fault, domain, held):  # noqa: F811
    corner = sorted(held)[0] if len(held) < len(CORNERS) else "FL"
    start_s, end_s = 1.0, 1.5           # after every corner's first ACTIVE command
    template = (sys.executable, "-m", "savgs.bench.full_fault_injector", "{bus_yaml}", "60.0", fault, corner,
                repr(start_s), repr(end_s))
    run = run_hil(_request(tmp_path, axle_artifacts, domain, sim_cmd_template=template))
    cmds = _commands(run.daemon_record_path)
    frames = _corner_frames(run.daemon_record_path, corner)
    check = SECOC.check(CODEC.frame(NETWORK.corner(corner).input_frames[0]).frame_id)
    if fault == "silent":
        gap, t_last = max((b.timestamp - a.timestamp, a.timestamp) for a, b in itertools.pairwise(frames))
        assert gap > 0.4, "the injector left no gap"
        t_first, t_end = t_last + CYCLE_S, t_last + gap
    else:
        bad = [m.timestamp for m in frames if not _authentic(m, check)] if fault in AUTH_FAULTS else [
            m.timestamp for m in frames if not CODEC.decode(m).crc_ok]
        assert bad, "the injector sent no bad frame"
        t_first, t_end = bad[0], bad[-1]
    assert any(all(m[c][0] == "ACTIVE" for c in CORNERS) for t, m in cmds if t < t_first), "never ACTIVE before"
    _check_fault(cmds, t_first, t_end, held)
    summary = run.daemon_summary
    assert summary["ecu"]["internal_faults"] == 0 and summary["loop_faults"] == 0
    inputs = summary["ecu"]["inputs"][NETWORK.corner(corner).input_frames[0]]
    assert inputs[{"silent": "timeouts", "crc": "crc"}.get(fault, "auth")] > 0


def test_kill_and_restart_the_full_car_simulator(tmp_path, axle_artifacts):  # noqa: F811
    run = run_hil(_request(tmp_path, axle_artifacts, kill_sim_at_s=4.0, restart_sim_at_s=5.0))
    cmds = _commands(run.daemon_record_path)
    sensor_t = sorted(m.timestamp for c in CORNERS for m in _corner_frames(run.daemon_record_path, c))
    gap, t_last = max((b - a, a) for a, b in itertools.pairwise(sensor_t))
    assert gap > 0.5, "the kill left no gap in the sensor traffic"
    _check_fault(cmds, t_last + CYCLE_S, t_last + gap, set(CORNERS))
    assert run.daemon_summary["stop_reason"] == "SIGTERM"


def test_cli_full_hil_json(tmp_path, axle_artifacts):  # noqa: F811
    def edit(d):
        for axle, path in axle_artifacts.items():
            d["axles"][axle]["controller_artifact"] = path
    path = _full_car_copy(tmp_path, edit)
    res = subprocess.run([sys.executable, "-m", "savgs", "simulate", "--vehicle", "full", "--level", "hil",
                          "--bus", "isolated", "--full-car-config", str(path), "--scenario", "bump", "--duration",
                          "2", "--json", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr
    rep = json.loads(res.stdout)
    for key in ("passive", "timing", "ecu", "safe_cycles", "bus", "savgs", "ratio", "limits_respected"):
        assert key in rep
    assert rep["level"] == "hil" and rep["bus"]["kind"] == "isolated" and rep["bus"]["fd"] is True
    assert rep["bus"]["load_worst_case"] < 0.5
    assert set(rep["safe_cycles"]) == set(CORNERS)
    assert rep["timing"]["daemon"]["cycles"] > 1000
