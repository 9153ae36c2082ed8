"""Nothing untrusted reaches the actuator: masquerade and rate checks, per-cycle frame selection,
plausibility, the command slew limit and the status bits that name each cause — on python-can's
virtual bus (the daemon's real cycle ``EcuCore`` fed by sender nodes on the same channel), on the
isolated udp_multicast bus across processes (``savgs bench faults`` cases: the real daemon), and
through ``savgs bench faults`` / ``savgs bench soak`` themselves."""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
import shutil
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from daemon.ecu import EcuCore
from daemon.inputs import InputConfig
from daemon.main import load_daemon_config
from daemon.state import State
from daemon.timing import CycleTiming
from dbc.codec import Codec, load_codec
from dbc.contract import FULL_NETWORK_PATH, load_contract, resolve_network
from dbc.e2e import FrameRateCheck, next_counter
from dbc.secoc import load_secoc
from firmware_model.step import ControlInputs
from firmware_model.vehicle import load_max_sl_accel_rad_s2, load_vehicle
from savgs.bench import fault_injector as fi
from tests.conftest import nominal_input_signals

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 1000.0
PERIOD_S = 1.0 / RATE_HZ
T0 = 1_700_000_000.0
ATTACK = 37.5                      # m/s², what the second sender claims
NOMINAL_ANGLE = round(math.radians(90.0), 4)
SPEED_LIMIT = 14.346


@functools.cache
def codec() -> Codec:
    return load_codec()


@functools.cache
def cfg():
    return load_daemon_config(REPO / "config" / "daemon.yaml")


class AccLaw:
    """A real (if simple) law with feedthrough of the sprung acceleration, as the H-inf controller
    has: a used attacker value shows in the very next command."""

    max_speed_rad_s = 137.0 * 2.0 * math.pi / 60.0
    rate_hz = RATE_HZ

    def __init__(self) -> None:
        self.seen: list[ControlInputs] = []

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None:
        pass

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
        self.seen.append(inputs)
        return 2.0 * inputs.sprung_acc_m_s2 + 5.0 * (exo_angle_rad - inputs.sl_angle_rad)


class VirtualRig:
    """Sensor node(s) and the ECU core on one python-can virtual channel, one cycle per period; the
    node's frames are stamped 0.3 ms into the period before the cycle."""

    def __init__(self, *, echoed: bool = False, network_path: Path | None = None, timing: Any = None,
                 sprung: float = 0.5) -> None:
        channel = f"hardening-{uuid.uuid4().hex}"
        opts = {"interface": "virtual", "channel": channel, "preserve_timestamps": True}
        self.node = can.Bus(**opts)
        self.attacker = can.Bus(**opts)
        self.ecu_bus = can.Bus(**opts)
        self.law = AccLaw()
        net = resolve_network(codec()) if network_path is None else load_contract(network_path)[1]
        self.core = EcuCore(cfg().ecu, codec(), net, {c.name: self.law for c in net.corners}, rate_hz=RATE_HZ,
                            timing=timing, own_frames_echoed=echoed, exo_angle_deg=90.0)
        self.values = nominal_input_signals(NOMINAL_ANGLE)
        self.values["BODY_ACC"]["SprungAccZ_mps2"] = sprung
        self.counters = dict.fromkeys(self.values, 0)
        self.k = 0
        self.outs: list[tuple[float, list[can.Message]]] = []

    def close(self) -> None:
        for b in (self.node, self.attacker, self.ecu_bus):
            b.shutdown()

    def send_sensors(self, t: float, skip: tuple[str, ...] = ()) -> None:
        for name, values in self.values.items():
            if name in skip:
                continue
            self.node.send(codec().encode(name, values, self.counters[name], t))
            self.counters[name] = next_counter(self.counters[name])

    def cycle(self, extra=None, sensors: bool = True, now_s: float | None = None) -> list[can.Message]:
        now = T0 + self.k * PERIOD_S if now_s is None else now_s
        if sensors and self.k > 0:
            self.send_sensors(now - PERIOD_S + 3e-4)
        if extra is not None:
            for msg in extra(now):
                self.attacker.send(msg)
        frames = []
        while (msg := self.ecu_bus.recv(timeout=0.0)) is not None:
            frames.append(msg)
        out = self.core.cycle(now, frames)
        self.outs.append((now, out))
        self.k += 1
        return out

    def to_active(self) -> None:
        for _ in range(cfg().ecu.state.init_debounce_cycles + 5):
            self.cycle()
        assert self.core.state is State.ACTIVE


@pytest.fixture()
def rig():
    r = VirtualRig()
    yield r
    r.close()


def modes(outs) -> list[str]:
    names = codec().choices("SAVGS_CMD", "Mode")
    return [names[int(codec().decode(o[0]).signals["Mode"])] for _, o in outs]


def speeds(outs) -> list[float]:
    return [codec().decode(o[0]).signals["SlSpeedCmd_radps"] for _, o in outs]


def status_bits(outs) -> dict[str, int]:
    """OR of every status/diagnosis signal over the cycles given."""
    bits: dict[str, int] = {}
    for _, out in outs:
        for msg in out[1:]:
            d = codec().decode(msg)
            assert d.usable
            for k, v in d.signals.items():
                bits[k] = bits.get(k, 0) | int(bool(v))
    return bits


def second_body_sender(n_per_period: int):
    counter = [9]

    def extra(now: float) -> list[can.Message]:
        out = []
        for j in range(n_per_period):
            t = now - PERIOD_S + 3e-4 + (j + 1) * 0.6 * PERIOD_S / (n_per_period + 1)
            out.append(codec().encode("BODY_ACC", {"SprungAccZ_mps2": ATTACK}, counter[0], t))
            counter[0] = next_counter(counter[0])
        return out
    return extra


# ----------------------------------------------------------------------------- the defect: a second sender

@pytest.mark.parametrize("rate", [1, 3, 10])
def test_a_second_sender_at_any_rate_never_gets_a_value_through(rig, rate) -> None:
    rig.to_active()
    n_before = len(rig.law.seen)
    attack = [(rig.cycle(second_body_sender(rate))) for _ in range(500)]   # the 0.5 s
    used = [x for x in rig.law.seen[n_before:] if x.sprung_acc_m_s2 == pytest.approx(ATTACK)]
    assert used == []
    outs = rig.outs[-500:]
    m = modes(outs)
    assert m.index("SAFE") <= cfg().ecu.state.safe_after_cycles + cfg().ecu.validity.error_limit
    assert all(x in ("DEGRADED", "SAFE") for x in m[10:])
    assert max(abs(s) for s in speeds(outs)) < 1.5       # never towards the 14.346 rad/s clamp
    bits = status_bits(outs)
    assert bits["CounterFailBodyAcc"] == 1
    if rate >= 3:
        assert bits["RateFailBodyAcc"] == 1
    assert rig.core.validity.by_name["BODY_ACC"].discarded_cycles > 0
    assert attack


def test_a_counter_fault_is_not_cleared_by_a_later_good_frame_in_the_same_cycle(rig) -> None:
    rig.to_active()
    body = rig.core.validity.by_name["BODY_ACC"]
    before = (body.error_count, body.frames_accepted)
    bad = codec().encode("BODY_ACC", {"SprungAccZ_mps2": ATTACK}, 3, T0 + rig.k * PERIOD_S - 8e-4)   # wrong sequence

    def extra(now: float) -> list[can.Message]:
        return [bad]
    rig.cycle(extra)   # the attacker's frame sits between the real node's two... the real one comes first
    assert body.error_count >= before[0] + 1 and body.frames_accepted == before[1]   # nothing taken this cycle
    ec = body.error_count
    rig.cycle()        # a clean cycle pays back one, once
    assert body.error_count == ec - 1


def test_more_frames_than_the_cycle_time_allows_is_a_fault() -> None:
    bucket = FrameRateCheck(PERIOD_S, 8.0)
    own_rate = [bucket.take(k * PERIOD_S) for k in range(1, 101)]
    assert all(own_rate)                                                # the node's own rate, forever
    t = 100 * PERIOD_S
    burst = [bucket.take(t + 1e-5 * i) for i in range(1, 19)]          # 18 at once right after an on-time frame
    assert burst.count(False) == 11 and all(burst[:7])   # 7 beside the on-time frame: a burst of 8
    t += 0.05                                                           # a 50 ms silence refills it
    assert all(bucket.take(t + 1e-5 * i) for i in range(8))


# ----------------------------------------------------------------------------- also seen: spoofed command

def _spoof(counter0: int = 5):
    counter = [counter0]

    def extra(now: float) -> list[can.Message]:
        msg = codec().encode("SAVGS_CMD", {"Mode": 1, "SlSpeedCmd_radps": 14.0, "SlAngleCmd_rad": 2.0}, counter[0],
                             now - 0.5 * PERIOD_S)
        counter[0] = next_counter(counter[0])
        return [msg]
    return extra


def test_a_spoofed_command_is_a_masquerade_on_a_bus_without_echo(rig) -> None:
    rig.to_active()
    outs = [(0.0, rig.cycle(_spoof())) for _ in range(20)]
    assert rig.core.own.masquerade_frames == 20 and rig.core.masquerade_cycles == 20
    assert all(x in ("DEGRADED", "SAFE") for x in modes(outs)[1:])
    assert status_bits(outs)["Masquerade"] == 1
    for _ in range(cfg().ecu.state.recover_debounce_cycles + 5):
        rig.cycle()
    assert rig.core.state is State.ACTIVE


def test_on_an_echoing_bus_the_own_echo_is_no_masquerade_but_a_second_sender_is() -> None:
    r = VirtualRig(echoed=True)
    try:
        echoes: list[can.Message] = []

        def echo(now: float) -> list[can.Message]:   # udp_multicast: each frame the ECU sent comes back once
            out = list(echoes)
            echoes.clear()
            return out
        for _ in range(30):
            out = r.cycle(echo)
            echoes.extend(out)
        assert r.core.state is State.ACTIVE and r.core.own.masquerade_frames == 0 and r.core.own.echoes > 0
        spoof = _spoof()
        for _ in range(10):
            out = r.cycle(lambda now: [*echo(now), *spoof(now)])
            echoes.extend(out)
        assert r.core.own.masquerade_frames == 10 and r.core.state is not State.ACTIVE
    finally:
        r.close()


def test_the_drive_node_does_not_follow_a_spoofed_command_on_the_virtual_bus() -> None:
    from savgs.bench.faults import CASES, FaultsRequest, _run_virtual

    case = next(c for c in CASES if c.name == "spoofed_command_drive")
    row = _run_virtual(case, FaultsRequest(), codec())
    print(json.dumps({k: row[k] for k in ("detected_ms", "safe_ms", "recovered_ms", "max_abs_speed_radps",
                                           "faulty_frames_used", "checks")}))
    assert row["faulty_frames_used"] == 0 and row["max_abs_speed_radps"] < fi.ATTACK_SPEED_RAD_S / 2
    assert row["passed"], row["checks"]


# ----------------------------------------------------------------------------- also seen: plausibility

def test_an_encoder_angle_outside_the_sl_travel_is_never_used(rig) -> None:
    rig.to_active()
    rig.values["ACT_DRIVE"]["SlAngle_rad"] = 0.0     # inside the DBC's 0..2 pi, outside 20-160 deg
    n = len(rig.law.seen)
    outs = [(0.0, rig.cycle()) for _ in range(30)]
    assert not [x for x in rig.law.seen[n:] if x.sl_angle_rad == 0.0]
    assert max(abs(s) for s in speeds(outs)) < 2.0    # 0 rad drove the command to the clamp before
    assert status_bits(outs)["PlausFailActDrive"] == 1
    assert "SAFE" in modes(outs)
    rule = cfg().ecu.plausibility["sl_angle_rad"]
    for axle in ("rear", "front"):   # the rule is the axle's SL travel (vehicle.yaml) widened, never narrower
        lo, hi = (math.radians(a) for a in load_vehicle(REPO / "config" / "vehicle.yaml").corners[axle].sl_range_deg)
        assert rule.min < lo and rule.max > hi


def test_an_encoder_faster_than_the_drive_is_rejected(rig) -> None:
    rig.to_active()
    n = len(rig.law.seen)
    outs = []
    for k in range(40):    # a ±0.5 rad square wave between 1 ms frames, inside the travel
        rig.values["ACT_DRIVE"]["SlAngle_rad"] = NOMINAL_ANGLE + (0.5 if k % 2 else -0.5)
        outs.append((0.0, rig.cycle()))
    assert all(abs(x.sl_angle_rad - NOMINAL_ANGLE) < 1e-3 for x in rig.law.seen[n:])
    assert status_bits(outs)["PlausFailActDrive"] == 1


@pytest.mark.parametrize(("flag", "value"), [("DriveEnabled", 0), ("OverTemp", 1), ("DriveFault", 1)])
def test_drive_flags_degrade_at_once_and_are_reported(rig, flag, value) -> None:
    rig.to_active()
    rig.values["ACT_DRIVE"][flag] = value
    outs = [(0.0, rig.cycle()) for _ in range(12)]
    m = modes(outs)
    assert m[1] == "DEGRADED" and m[-1] == "SAFE"          # the frame of the cycle before is the first with it
    assert all(s == 0.0 for s in speeds(outs)[1:])
    assert status_bits(outs)["DriveFault"] == 1


# ----------------------------------------------------------------------------- also seen: slew limit

def test_a_square_wave_input_no_longer_reverses_the_command_between_two_cycles(rig) -> None:
    rig.to_active()
    step = load_max_sl_accel_rad_s2(REPO / "config" / "actuator.yaml", "peak") * PERIOD_S
    assert rig.core.slew_step_rad_s == pytest.approx(step) and 0.5 < step < 0.7   # 205 N m / 0.322 kg m²
    outs = []
    for k in range(200):  # ±40 m/s² square wave at 50 Hz: the law asks for ±80 rad/s (clamped ±14.346)
        rig.values["BODY_ACC"]["SprungAccZ_mps2"] = 40.0 if (k // 10) % 2 else -40.0
        outs.append((0.0, rig.cycle()))
    s = speeds(outs)
    jumps = [abs(b - a) for a, b in itertools.pairwise(s)]
    assert max(jumps) <= step + 1e-3          # was 28.7 rad/s (a full reversal) without the limit
    assert max(abs(x) for x in s) > 5.0       # the command still moves, at the actuator's pace
    assert rig.core.summary()["cmd_slewed"] > 0


# ----------------------------------------------------------------------------- also seen: status names the cause

def test_a_wrong_dlc_is_reported_as_format(rig) -> None:
    rig.to_active()

    def long_body(now: float) -> list[can.Message]:
        good = codec().encode("BODY_ACC", rig.values["BODY_ACC"], 0, now - 5e-4)
        return [can.Message(timestamp=good.timestamp, arbitration_id=good.arbitration_id, is_extended_id=False,
                            data=bytes(good.data) + b"\x00")]
    outs = [(0.0, rig.cycle(long_body)) for _ in range(12)]
    bits = status_bits(outs)
    assert bits["FormatFailBodyAcc"] == 1 and bits["CrcFailBodyAcc"] == 0


def test_the_daemons_own_stall_is_reported_as_its_own_not_as_sensor_timeouts(rig) -> None:
    rig.to_active()
    t_stop = T0 + rig.k * PERIOD_S
    for _ in range(10):          # settle the status windows
        rig.cycle()
    # 24 ms without a cycle: the sensors kept sending (their frames wait in the receive queue)
    t_stop = T0 + rig.k * PERIOD_S
    for j in range(24):
        rig.send_sensors(t_stop - PERIOD_S + 3e-4 + j * PERIOD_S)
    rig.k += 24
    outs = [(0.0, rig.cycle()) for _ in range(30)]
    bits = status_bits(outs)
    assert bits["OwnStall"] == 1
    assert bits["TimeoutBodyAcc"] == bits["TimeoutWheel"] == bits["TimeoutActDrive"] == 0
    assert rig.core.own_stalls == 1 and rig.core.state is State.ACTIVE


def test_an_overrun_is_reported() -> None:
    timing = CycleTiming(cfg().timing, tuple(cfg().ecu.inputs))
    r = VirtualRig(timing=timing)
    try:
        r.to_active()
        timing.record_overrun(3)
        outs = [(0.0, r.cycle()) for _ in range(11)]
        assert status_bits(outs)["Overrun"] == 1
        assert status_bits([(0.0, r.cycle()) for _ in range(10)])["Overrun"] == 0
    finally:
        r.close()


def test_the_fd_network_reports_the_same_causes_without_code_changes() -> None:
    codec_fd, net = load_contract(FULL_NETWORK_PATH)
    assert net.status.diag_frame is None and codec_fd.frames["SAVGS_STATUS"].dlc == 16
    assert {r.frame for r in net.status.ecu_bits.values()} == {"SAVGS_STATUS"}
    assert all(len(bits) == 3 for bits in net.status.cause_bits.values()) and len(net.status.cause_bits) == 4
    law = AccLaw()
    ecu = dataclasses.replace(cfg().ecu, inputs={f: InputConfig(3.0) for f in net.input_frames})   # the same rules
    core = EcuCore(ecu, codec_fd, net, {c.name: law for c in net.corners}, rate_hz=RATE_HZ,
                   secoc=load_secoc(codec_fd, net))
    assert {s.name: len(s.rules) for s in core.validity.inputs} == {f"CORNER_{c}": 3 for c in ("FL", "FR", "RL",
                                                                                             "RR")}
    out = core.cycle(T0, [])
    status = [codec_fd.decode(m) for m in out if codec_fd.decode(m).name == "SAVGS_STATUS"]
    assert status and status[0].usable and "OwnStall" in status[0].signals
    assert {r.signal for r in net.status.auth_bits.values()} <= set(status[0].signals)


def test_readme_states_the_hysteresis_daemon_yaml_configures() -> None:
    text = (REPO / "README.md").read_text()
    assert "DEGRADED at once on any invalid input" not in text
    v, st = cfg().ecu.validity, cfg().ecu.state
    section = text[text.index("## Input faults"):]
    section = section[:section.index("\n## ", 3)]
    assert f"error_limit` {v.error_limit}" in section and f"safe_after_cycles` {st.safe_after_cycles}" in section


# ----------------------------------------------------------------------------- real daemon, isolated bus

needs_unshare = pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")


@needs_unshare
@pytest.mark.parametrize("name", ["masquerade_10x", "spoofed_command_daemon", "daemon_sigstop",
                                  "implausible_angle_travel", "replayed_frame"])
def test_fault_case_on_the_isolated_bus(tmp_path, name) -> None:
    from savgs.bench.faults import CASES, FaultsRequest, _run_isolated, _run_isolated_full

    case = next(c for c in CASES if c.name == name)
    row = (_run_isolated_full(case, tmp_path / name) if case.corner is not None
           else _run_isolated(case, FaultsRequest(), codec(), tmp_path / name))
    print(json.dumps({k: row.get(k) for k in ("detected_ms", "safe_ms", "recovered_ms", "max_abs_speed_radps",
                                               "faulty_frames_used", "checks", "daemon_counts")}))
    assert row["faulty_frames_used"] == 0 and row["replay_mismatches"] == 0
    assert row["passed"], row["checks"]


def test_bench_cli_help_lists_faults_and_soak() -> None:
    res = subprocess.run([sys.executable, "-m", "savgs", "bench", "--help"], capture_output=True, text=True,
                         cwd=REPO, check=False)
    assert res.returncode == 0 and "faults" in res.stdout and "soak" in res.stdout
    res = subprocess.run([sys.executable, "-m", "savgs", "bench", "faults", "--case", "nope", "--json"],
                         capture_output=True, text=True, cwd=REPO, check=False)
    assert res.returncode == 2 and "unknown fault case" in res.stderr and res.stdout == ""


def test_soak_refuses_a_duration_shorter_than_its_warmup() -> None:
    res = subprocess.run([sys.executable, "-m", "savgs", "bench", "soak", "--duration", "5", "--json"],
                         capture_output=True, text=True, cwd=REPO, check=False)
    assert res.returncode == 2 and "warm-up" in res.stderr and res.stdout == ""


@needs_unshare
def test_short_soak_reports_its_keys(tmp_path) -> None:
    res = subprocess.run([sys.executable, "-m", "savgs", "bench", "soak", "--duration", "12", "--warmup", "4",
                          "--json", "--out", str(tmp_path)], capture_output=True, text=True, cwd=REPO, timeout=600,
                         check=False)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    for key in ("rss_growth_bytes", "fd_growth", "overruns", "state_changes"):
        assert isinstance(report[key], int)
    assert report["samples"] >= 8 and report["status_windows"] > 500
    assert yaml.safe_load(json.dumps(report)) == report
