"""The UDS server's pieces without a bus: the loop's handoff (seqlock snapshot, command applied at a
cycle boundary), the DTC status bits over snapshot windows and their non-volatile memory, seed/key
with its attempt counter, and the dispatch rules (sessions, NRCs, suppressed and functional
responses). Real objects throughout: the ECU core of the shipped config, the real DTC table."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from udsoncan.ResponseCode import ResponseCode as RC

from common.config import ConfigError
from daemon.diagnostics import calibration, dtc
from daemon.diagnostics.calibration import CalibrationRejected
from daemon.diagnostics.dids import Identity
from daemon.diagnostics.handoff import CommandKind, CommandWriter, Layout, SharedRegion, SnapshotReader
from daemon.diagnostics.link import LoopLink
from daemon.diagnostics.security import SeedKey, compute_key, read_secret
from daemon.diagnostics.server import UdsServer
from daemon.ecu import EcuCore
from daemon.state import State
from daemon.timing import CycleTiming
from tests.test_daemon_ecu import NOMINAL, RATE_HZ, T0, PropLaw, codec, daemon_config, network, one


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _frames(counter: int, t: float, hold: tuple[str, ...] = ()) -> list:
    import can

    c = codec()
    return [can.Message(arbitration_id=c.frame(n).frame_id, data=c.encode_data(n, v, counter % 16), timestamp=t,
                        is_extended_id=False) for n, v in NOMINAL.items() if n not in hold]


@pytest.fixture
def rig(tmp_path: Path):
    cfg = daemon_config()
    core = EcuCore(cfg.ecu, codec(), network(), one(PropLaw()), rate_hz=RATE_HZ)
    timing = CycleTiming(cfg.timing, tuple(cfg.ecu.inputs))
    region = SharedRegion(Layout(len(core.corners), len(core.validity.inputs)))
    link = LoopLink(region, core, timing, publish_period_cycles=1)
    diag = dataclasses.replace(cfg.diagnostics, store=dataclasses.replace(
        cfg.diagnostics.store, dtc_memory=str(tmp_path / "dtc.json"), calibration=str(tmp_path / "cal.json")))
    table = dtc.dtc_table(network(), tuple(s.name for s in core.validity.inputs), diag.dtc_base)
    memory = dtc.DtcMemory(table, diag.store.dtc_memory)
    clock = Clock()
    secret = read_secret(diag.security.key_path)
    seed_key = SeedKey(diag.security, secret, clock=clock)
    cal = calibration.from_ecu(math.degrees(core.exo_angle_rad), cfg.ecu.state)
    identity = Identity("P", "1", "S", ("RL",), (bytes(32),), (bytes(32),) * 4)
    server = UdsServer(diag, identity, memory, seed_key, cal, (0.0, 180.0), SnapshotReader(region),
                       CommandWriter(region), clock=clock, sleep=lambda _s: None)

    class Rig:
        pass

    r = Rig()
    r.core, r.timing, r.link, r.server, r.memory, r.clock, r.secret, r.diag = (
        core, timing, link, server, memory, clock, secret, diag)
    r.k = 0

    def run(n: int, hold: tuple[str, ...] = ()) -> None:
        for _ in range(n):
            t = T0 + r.k / RATE_HZ
            core.cycle(t, _frames(r.k, t - 1e-4, hold))
            timing.end_cycle()
            link.tick()
            r.k += 1
    r.run = run
    return r


def test_snapshot_carries_the_loop_state_and_a_command_is_applied_at_the_boundary(rig) -> None:
    rig.run(20)
    reader = rig.server._reader
    snap = reader.read()
    assert snap.header["cycles"] == 20 and snap.corners[0].state == State.ACTIVE
    assert snap.inputs[0].accepted == rig.core.validity.inputs[0].frames_accepted > 0
    new = dataclasses.replace(rig.server.calibration, exo_angle_deg=100.0, safe_after_cycles=7)
    seq = rig.server._commands.send(CommandKind.CALIBRATE, new.values())
    assert reader.read().header["ack"] < seq            # not applied before a cycle boundary
    assert rig.core.corners[0].exo_angle_rad == pytest.approx(math.radians(90.0))
    rig.run(1)
    assert reader.read().header["ack"] == seq
    assert rig.core.corners[0].exo_angle_rad == pytest.approx(math.radians(100.0))
    assert rig.core.corners[0].machine._n_safe == 7


def test_a_timeout_sets_its_dtc_with_iso_status_bits_and_they_persist(rig, tmp_path: Path) -> None:
    rig.run(20)
    rig.server.poll()
    rig.run(30, hold=("BODY_ACC",))                      # 3 ms timeout: DEGRADED, then SAFE
    rig.clock.t += 1.0
    rig.server.poll()
    body = next(s for s in rig.memory.table if s.frame == "BODY_ACC" and s.cause == "timeout")
    wheel = next(s for s in rig.memory.table if s.frame == "WHEEL_NODE" and s.cause == "timeout")
    st = rig.memory.status[body.dtc]
    assert body.dtc == 0x5A2187 and body.corner == "RL"
    assert st == dtc.TEST_FAILED | dtc.TEST_FAILED_THIS_OP_CYCLE | dtc.PENDING | dtc.CONFIRMED | dtc.FAILED_SINCE_CLEAR
    assert rig.memory.status[wheel.dtc] == 0                  # its input was fine: tested, passed
    rig.run(150)                                              # BODY_ACC back: SAFE -> ACTIVE after 100 cycles
    rig.clock.t += 1.0
    rig.server.poll()
    assert rig.memory.status[body.dtc] == st & ~dtc.TEST_FAILED
    stored = json.loads((tmp_path / "dtc.json").read_text())["dtcs"]["5A2187"]
    assert stored["status"] == st & ~dtc.TEST_FAILED and stored["occurrences"] == 1
    # a restart is a new operation cycle: pending (failed in the last one), not failed in this one
    again = dtc.DtcMemory(rig.memory.table, tmp_path / "dtc.json")
    assert again.status[body.dtc] == (dtc.PENDING | dtc.CONFIRMED | dtc.FAILED_SINCE_CLEAR
                                      | dtc.NOT_COMPLETED_THIS_OP_CYCLE)
    # ReadDTCInformation 0x02 by mask, then ClearDiagnosticInformation
    resp = rig.server.handle(bytes((0x19, 0x02, dtc.CONFIRMED)))
    assert resp[:3] == bytes((0x59, 0x02, dtc.AVAILABILITY_MASK)) and bytes.fromhex("5A2187") in resp
    assert rig.server.handle(bytes((0x14, 0xFF, 0xFF, 0xFF))) == b"\x54"
    assert rig.memory.status[body.dtc] == dtc.CLEARED_STATUS
    assert rig.server.handle(bytes((0x19, 0x02, dtc.CONFIRMED))) == bytes((0x59, 0x02, dtc.AVAILABILITY_MASK))
    assert rig.server.handle(bytes((0x14, 0x12, 0x34, 0x56))) == bytes((0x7F, 0x14, RC.RequestOutOfRange))


def test_full_car_dtcs_are_per_corner(tmp_path: Path) -> None:
    from dbc.contract import FULL_NETWORK_PATH, load_contract

    _, net = load_contract(FULL_NETWORK_PATH)
    table = dtc.dtc_table(net, net.input_frames, 0x5A00)
    assert {s.corner for s in table} == {"FL", "FR", "RL", "RR"}
    assert len({s.dtc for s in table}) == len(table)
    codes = {s.corner: s.dtc >> 8 for s in table if s.cause == "drive"}
    assert codes == {"FL": 0x5A00, "FR": 0x5A10, "RL": 0x5A20, "RR": 0x5A30}


def test_corrupt_dtc_memory_is_one_line_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "dtc.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError, match=r"dtc\.json: unreadable DTC memory") as exc:
        dtc.DtcMemory(dtc.dtc_table(network(), ("BODY_ACC", "WHEEL_NODE", "ACT_DRIVE"), 0x5A00), bad)
    assert "\n" not in str(exc.value)


def test_seed_key_attempts_and_lockout(rig) -> None:
    s = rig.server
    assert s.handle(b"\x27\x01") == bytes((0x7F, 0x27, RC.ServiceNotSupportedInActiveSession))
    assert s.handle(b"\x10\x03")[:2] == b"\x50\x03"
    assert s.handle(b"\x27\x02" + bytes(4)) == bytes((0x7F, 0x27, RC.RequestSequenceError))
    for attempt in range(rig.diag.security.max_attempts):
        seed = s.handle(b"\x27\x01")[2:]
        assert len(seed) == rig.diag.security.seed_bytes and any(seed)
        wrong = bytes(b ^ 0x5A for b in compute_key(rig.secret, seed, 4))
        expected = RC.InvalidKey if attempt < rig.diag.security.max_attempts - 1 else RC.ExceedNumberOfAttempts
        assert s.handle(b"\x27\x02" + wrong) == bytes((0x7F, 0x27, expected))
    assert s.handle(b"\x27\x01") == bytes((0x7F, 0x27, RC.RequiredTimeDelayNotExpired))
    rig.clock.t += rig.diag.security.lockout_s + 0.1
    seed = s.handle(b"\x27\x01")[2:]
    assert s.handle(b"\x27\x02" + compute_key(rig.secret, seed, 4)) == b"\x67\x02"
    assert s.handle(b"\x27\x01") == b"\x67\x01" + bytes(4)          # unlocked: a zero seed
    rig.clock.t += rig.diag.s3_server_s + 0.1                        # S3 timeout: default session, locked
    s.poll()
    assert s.session == 1 and not s.security.unlocked


def test_dispatch_rules(rig) -> None:
    s = rig.server
    assert s.handle(b"\x3E\x00") == b"\x7E\x00"
    assert s.handle(b"\x3E\x80") is None                                          # suppressPosRspMsgIndicationBit
    assert s.handle(b"\x3E\x01") == bytes((0x7F, 0x3E, RC.SubFunctionNotSupported))
    assert s.handle(b"\x3E\x01", functional=True) is None                         # 0x12 not sent to functional
    assert s.handle(b"\x3E") == bytes((0x7F, 0x3E, RC.IncorrectMessageLengthOrInvalidFormat))
    assert s.handle(b"\x31\x01\x02\x03") == bytes((0x7F, 0x31, RC.ServiceNotSupported))
    assert s.handle(b"\x10\x02") == bytes((0x7F, 0x10, RC.SubFunctionNotSupported))
    assert s.handle(b"\x10\x01") == b"\x50\x01\x00\x32\x01\xf4"                   # P2 50 ms, P2* 5000 ms
    assert s.handle(b"\x2E\xFD\x10\x27\x10") == bytes((0x7F, 0x2E, RC.ServiceNotSupportedInActiveSession))
    assert s.handle(b"\x22\xF1\x87") == b"\x62\xF1\x87P"
    assert s.handle(b"\x22\xF1\x87\xFD\xEE") == b"\x62\xF1\x87P"                   # unsupported DID left out
    assert s.handle(b"\x22\xFD\xEE") == bytes((0x7F, 0x22, RC.RequestOutOfRange))
    assert s.handle(b"\x22\xFD\x02") == bytes((0x7F, 0x22, RC.ConditionsNotCorrect))   # no snapshot yet
    assert s.handle(b"\x11\x01") == b"\x51\x01"                                   # hardReset: corners to INIT
    rig.run(1)
    assert rig.core.corners[0].state == State.INIT


def test_calibration_validation_and_file(tmp_path: Path) -> None:
    cfg = daemon_config()
    limits = cfg.diagnostics.calibration
    good = calibration.from_ecu(90.0, cfg.ecu.state)
    calibration.validate(good, limits, (0.0, 180.0))
    for bad in (dataclasses.replace(good, exo_angle_deg=170.0), dataclasses.replace(good, exo_angle_deg=math.nan),
                dataclasses.replace(good, degraded_recover_cycles=good.safe_after_cycles),
                dataclasses.replace(good, recover_debounce_cycles=0)):
        with pytest.raises(CalibrationRejected):
            calibration.validate(bad, limits, (0.0, 180.0))
    path = tmp_path / "cal.json"
    calibration.save(path, good)
    assert calibration.load(path, limits, (0.0, 180.0)) == good
    path.write_text(json.dumps({**dataclasses.asdict(good), "exo_angle_deg": 5.0}))
    with pytest.raises(ConfigError, match=r"cal\.json: invalid calibration: exo_angle_deg 5\.0 outside"):
        calibration.load(path, limits, (0.0, 180.0))
