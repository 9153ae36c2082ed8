"""The full car at HIL on a real CAN FD bus across OS processes (issue 12): the four-corner daemon
and the full-car simulator (or the full-car fault injector) on udp_multicast inside a lo-only
network namespace made by the launcher, every frame recorded by python-can's candump writer and
checked afterwards, per corner.

Faults: the process playing the corner nodes killed and restarted; one corner's sensor node silent; one corner's CRC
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
import math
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
from tests.test_full_car import _full_car_copy

pytestmark = pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
CYCLE_S = 1e-3
SAFE_WITHIN_CYCLES = 10        # issue 12: SAFE within 10 ms at 1 kHz
RECOVER_DEBOUNCE_CYCLES = 100  # config/daemon.yaml ecu.state.recover_debounce_cycles
INPUT_TIMEOUT_S = 3 * CYCLE_S  # config/daemon_full.yaml inputs: timeout_periods 3 x the 1 ms cycle
CHANCE_CYCLES = 2 * RECOVER_DEBOUNCE_CYCLES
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


Command = tuple[float, dict[str, tuple[str, float]], dict[str, float]]


def _commands(log: Path) -> list[Command]:
    """Per SAVGS_CMD the daemon sent (its own log: every cycle, no recorder losses): its time, per
    corner (mode, speed), and per corner the bus time of the newest own frame the daemon had drained
    before it that it could use (the log is in consumption order; -inf before the first): its CRC and
    MAC good, and not the first after a silence longer than the timeout, which only synchronises the
    alive counter (daemon/inputs.py, check 5)."""
    rows = []
    cmd_id = CODEC.frame(NETWORK.command_frames[0]).frame_id
    corner_of = {CODEC.frame(c.input_frames[0]).frame_id: c.name for c in NETWORK.corners}
    checks = {fid: SECOC.check(fid) for fid in corner_of}
    newest = dict.fromkeys(corner_of.values(), -math.inf)
    seen = dict.fromkeys(corner_of.values(), -math.inf)
    for msg in can.LogReader(str(log)):
        if msg.is_rx and msg.arbitration_id in corner_of:
            name = corner_of[msg.arbitration_id]
            if not _authentic(msg, checks[msg.arbitration_id]):
                continue
            if msg.timestamp - seen[name] <= INPUT_TIMEOUT_S:
                newest[name] = max(newest[name], msg.timestamp)
            seen[name] = max(seen[name], msg.timestamp)
        if msg.arbitration_id != cmd_id or msg.is_rx:   # its own udp_multicast echoes are drained too
            continue
        d = CODEC.decode(msg)
        assert d.usable, d.error
        rows.append((msg.timestamp, {c.name: (MODES[int(d.signals[c.command["mode"].signal])],
                                              d.signals[c.command["sl_speed_cmd_rad_s"].signal])
                                     for c in NETWORK.corners}, dict(newest)))
    return rows


def _corner_frames(log: Path, corner: str) -> list[can.Message]:
    """The corner's frames the daemon drained (its own log), bus timestamps."""
    fid = CODEC.frame(NETWORK.corner(corner).input_frames[0]).frame_id
    return [m for m in can.LogReader(str(log)) if m.arbitration_id == fid and m.is_rx]


def _authentic(msg: can.Message, check: AuthCheck) -> bool:
    """Whether the frame passes SecOC at its bus time (``check``: the corner frame's state, in order)."""
    return CODEC.decode(msg).crc_ok and check.check(msg.data, msg.timestamp) is AuthVerdict.OK


def _domain(name: str, domain: str | None) -> list[str]:
    """The corners whose own invalid input may hold corner ``name`` under the fault policy ``domain``
    (config/daemon.yaml supervisor: ``corner`` itself, ``axle`` its axle, ``vehicle`` all four)."""
    if domain == "vehicle":
        return CORNERS
    if domain == "axle":
        return [c.name for c in NETWORK.corners if c.axle == NETWORK.corner(name).axle]
    return [name]


def _left_active_on_fresh_inputs(cmds: list[Command], name: str, t_lo: float, t_hi: float,
                                 domain: str | None) -> list[float]:
    """When, in ``t_lo``..``t_hi``, corner ``name`` left ACTIVE although the newest usable frame of
    every corner of its fault domain (``_domain``: under the axle policy, a healthy corner whose
    partner timed out on a loaded VM is held with it, as it must) was within the input timeout. A
    corner outside the injected fault's domain may leave ACTIVE only for such a stale input (a
    sender or the ECU itself stalled: validity, as it must); leaving on fresh inputs is the fault
    policy (or anything else) holding it for the injected fault."""
    own = _domain(name, domain)
    return [t1 for (_, m0, _), (t1, m1, newest) in itertools.pairwise(cmds)
            if t_lo <= t1 <= t_hi and m0[name][0] == "ACTIVE" and m1[name][0] != "ACTIVE"
            and all(t1 - newest[c] <= INPUT_TIMEOUT_S for c in own)]


def _chance_to_run(cmds: list[Command], name: str, t_from: float, domain: str | None) -> float | None:
    """When, from ``t_from`` on, the host first gave corner ``name`` the chance to (re)earn ACTIVE:
    the time of the command that completes ``CHANCE_CYCLES`` consecutive commands with no gap over
    the input timeout between them (the ECU kept its cycle) and with a usable frame within the
    timeout from every corner of the fault domain; None if it never did (a starved VM: 62 cycles
    in a 0.5 s window were seen in CI). Twice the debounce: the daemon's rate and counter checks,
    which this does not model, may spend some of it."""
    own, run, t_prev = _domain(name, domain), 0, -math.inf
    for t, _, newest in cmds:
        if t < t_from:
            continue
        kept = t - t_prev <= INPUT_TIMEOUT_S and all(t - newest[c] <= INPUT_TIMEOUT_S for c in own)
        run, t_prev = (run + 1 if kept else 0), t
        if run >= CHANCE_CYCLES:
            return t
    return None


def _runs_by(cmds: list[Command], name: str, t_lo: float, t_hi: float) -> bool:
    """Whether corner ``name`` sent an ACTIVE, non-zero command in ``t_lo``..``t_hi``."""
    return any(m[name][0] == "ACTIVE" and m[name][1] != 0.0 for t, m, _ in cmds if t_lo <= t <= t_hi)


def _check_fault(cmds: list[Command], t_first_bad: float, t_end_bad: float, held: set[str],
                 domain: str | None = None) -> None:
    """SAFE within 10 cycles for the held corners, zero speed through the fault; the others never
    leave ACTIVE on fresh inputs of their fault domain (``_left_active_on_fresh_inputs``) and run
    (ACTIVE, non-zero commands) from the fault on, by the end of the host's first chance
    (``_chance_to_run``); every held corner ACTIVE again no sooner than the debounce after the
    fault, and by the end of its first chance. How much of the window the others spend ACTIVE is
    the host's (a corner that timed out on a stalled VM needs 100 clean cycles back), so it is
    printed, not asserted; so is a run in which the host gave a corner no chance at all."""
    after = [c for c in cmds if t_first_bad <= c[0] <= t_end_bad]
    assert len(after) > 2 * SAFE_WITHIN_CYCLES
    for name in CORNERS:
        if name not in held:
            running = [m[name] for _, m, _ in after if m[name][0] == "ACTIVE"]
            print(f"{name}: ACTIVE in {len(running)} of {len(after)} cycles of the fault window")
            assert _left_active_on_fresh_inputs(cmds, name, t_first_bad, t_end_bad, domain) == [], name
            chance = _chance_to_run(cmds, name, t_first_bad, domain)
            if chance is None:
                print(f"{name}: the host gave it no {CHANCE_CYCLES} clean cycles from the fault on")
            else:
                assert _runs_by(cmds, name, t_first_bad, chance), name
    for name in CORNERS:
        if name in held:
            i_safe = next(i for i, (_, m, _) in enumerate(after) if m[name][0] == "SAFE")
            print(f"{name}: SAFE {1e3 * (after[i_safe][0] - t_first_bad):.1f} ms after the fault ({i_safe + 1} cycles)")
            assert i_safe + 1 <= SAFE_WITHIN_CYCLES
            assert all(m[name][1] == 0.0 and m[name][0] in ("DEGRADED", "SAFE") for _, m, _ in after[i_safe:])
    later = [c for c in cmds if c[0] >= t_end_bad]
    for name in held:
        i_active = next((i for i, (_, m, _) in enumerate(later) if m[name][0] == "ACTIVE"), None)
        chance = _chance_to_run(cmds, name, t_end_bad, domain)
        by = "none" if chance is None else f"{1e3 * (chance - t_end_bad):.0f} ms"
        print(f"{name}: ACTIVE again {i_active} cycles after the fault ended (its first chance ended after {by})")
        if i_active is not None:
            assert i_active >= RECOVER_DEBOUNCE_CYCLES * 0.9
        if chance is not None:
            assert _runs_by(cmds, name, t_end_bad, chance), name


@pytest.mark.parametrize(("fault", "domain", "held"), [("silent", "corner", {"FR"}),
                                                       ("crc", "axle", {"RL", "RR"}),
                                                       ("silent", "vehicle", set(CORNERS)),
                                                       ("mac", "corner", {"FL"}),
                                                       ("replay", "corner", {"RR"})])
def test_one_corner_fault_on_the_bus(tmp_path, axle_artifacts, fault, domain, held):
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
    assert any(all(m[c][0] == "ACTIVE" for c in CORNERS) for t, m, _ in cmds if t < t_first), "never ACTIVE before"
    _check_fault(cmds, t_first, t_end, held, domain)
    summary = run.daemon_summary
    assert summary["ecu"]["internal_faults"] == 0 and summary["loop_faults"] == 0
    if domain == "corner":   # the policy holds no corner for another's fault, whatever the host's timing
        assert all(c["held_by_supervisor_cycles"] == 0 for c in summary["ecu"]["corners"].values())
    inputs = summary["ecu"]["inputs"][NETWORK.corner(corner).input_frames[0]]
    assert inputs[{"silent": "timeouts", "crc": "crc"}.get(fault, "auth")] > 0


def test_kill_and_restart_the_full_car_sensor_process(tmp_path, axle_artifacts):
    """The process that plays every corner node is killed (SIGKILL) and a new one started: all four
    corners SAFE within 10 cycles, ACTIVE again after the debounce. The process is the fault
    injector with its window after the run (the corner nodes' frames, valid throughout), not the
    full-car simulator: this is the daemon's reaction to its sensor side dying, which must not hang
    on whether the simulator's plant keeps 1 kHz on a loaded 2-core VM (it did not in a CI run:
    ~300 frames/s per corner, the daemon not yet ACTIVE at the kill); the simulator's HIL run is
    ``test_cli_full_hil_json``'s."""
    never_s = 1e6
    template = (sys.executable, "-m", "savgs.bench.full_fault_injector", "{bus_yaml}", "8.0", "silent", "FL",
                repr(never_s), repr(never_s + 1.0))
    run = run_hil(_request(tmp_path, axle_artifacts, kill_sim_at_s=4.0, restart_sim_at_s=5.0,
                           sim_cmd_template=template))
    cmds = _commands(run.daemon_record_path)
    sensor_t = sorted(m.timestamp for c in CORNERS for m in _corner_frames(run.daemon_record_path, c))
    gap, t_last = max((b - a, a) for a, b in itertools.pairwise(sensor_t))
    assert gap > 0.5, "the kill left no gap in the sensor traffic"
    _check_fault(cmds, t_last + CYCLE_S, t_last + gap, set(CORNERS))
    assert run.daemon_summary["stop_reason"] == "SIGTERM"


def test_cli_full_hil_json(tmp_path, axle_artifacts):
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
