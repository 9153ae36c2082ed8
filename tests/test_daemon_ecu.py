"""The ECU cycle core (daemon/ecu.py) under a virtual clock, with the shipped
config/daemon.yaml, the real codec and a small real control law; plus the daemon process
(daemon/main.py), the bus builder (daemon/bus.py) and ``savgs daemon`` over the virtual bus.

The fault tests are the issue-4 acceptance faults at the cycle level: the simulator dies,
a corrupted CRC, a frozen counter, an out-of-range value, a restart, the daemon never
raising, and no command ever beyond the limits."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import can
import pytest
import yaml
from cantools.autosar.end_to_end import apply_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import ConfigError
from daemon.ecu import EcuConfig, EcuCore
from daemon.inputs import InputConfig
from daemon.main import (
    DaemonConfig,
    DaemonError,
    _LoopCounters,
    _make_body,
    check_bus_load,
    check_phase,
    load_daemon_config,
    load_network,
    make_control_laws,
    run_daemon,
)
from daemon.scheduler import input_poll_s, sensor_period_start_s
from daemon.state import State
from daemon.timing import CycleTiming, StatusTiming
from dbc.bus import BusSetupError, check_netdev, load_bus_config, open_bus
from dbc.codec import Codec, load_codec
from dbc.contract import Network, resolve_network
from dbc.e2e import next_counter
from firmware_model.step import ControlInputs
from tests.conftest import nominal_input_signals

REPO = Path(__file__).resolve().parents[1]
DAEMON_YAML = REPO / "config" / "daemon.yaml"
BUS_YAML = REPO / "config" / "bus.yaml"
RATE_HZ = 1000.0
PERIOD_S = 1.0 / RATE_HZ
T0 = 1_700_000_000.0          # an epoch-like time base, like time.time() in HIL
SPEED_LIMIT = 14.346          # config: 137 rpm rounded down to the 0.001 rad/s wire step
ACTUATOR_MAX_RAD_S = 137.0 * 2.0 * math.pi / 60.0  # Table A.4: what no decoded command may exceed
GAIN = 5.0
MAX_SPEED_RAD_S = 137.0 * 2.0 * math.pi / 60.0   # Table A.4

NOMINAL = nominal_input_signals(1.2)


@functools.cache
def codec() -> Codec:
    return load_codec()


@functools.cache
def network() -> Network:
    return resolve_network(codec())


def one(law: Any) -> dict[str, Any]:
    """The law of the quarter car's single corner."""
    return {c.name: law for c in network().corners}


@functools.cache
def daemon_config() -> DaemonConfig:
    return load_daemon_config(DAEMON_YAML)


class PropLaw:
    """A real (if simple) control law: proportional on the SL angle error; records what it saw."""

    max_speed_rad_s = MAX_SPEED_RAD_S

    def __init__(self, gain: float = GAIN, rate_hz: float = RATE_HZ) -> None:
        self.gain = gain
        self.rate_hz = rate_hz
        self.resets = 0
        self.seen: list[ControlInputs] = []

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None:
        self.resets += 1

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
        self.seen.append(inputs)
        return self.gain * (exo_angle_rad - inputs.sl_angle_rad)


def make_test_law(axle: str, gain: float = GAIN) -> PropLaw:
    """``control_law.factory`` used by the process tests."""
    return PropLaw(gain, RATE_HZ)


def make_slow_law(axle: str) -> PropLaw:
    """A law discretised for another rate than the daemon's."""
    return PropLaw(GAIN, RATE_HZ / 2)


class Rig:
    """The sensor nodes and the ECU core on one virtual clock. Cycle k runs at T0 + k·P; the
    frames it gets were sent at T0 + (k-1)·P + phase_s (one per node, counters +1 each)."""

    def __init__(self, law: Any, phase_s: float = 0.0003, ecu: EcuConfig | None = None,
                 timing: Any = None) -> None:
        self.codec = codec()
        self.law = law
        self.core = EcuCore(ecu or daemon_config().ecu, self.codec, network(), one(law), rate_hz=RATE_HZ, timing=timing)
        self.phase_s = phase_s
        self.k = 0
        self.counters = dict.fromkeys(NOMINAL, 0)
        self.values = {name: dict(v) for name, v in NOMINAL.items()}
        self.last_sent_s = math.nan
        self.log: list[tuple[float, list[can.Message]]] = []

    def sensor_frames(self, t: float) -> list[can.Message]:
        out = []
        for name in NOMINAL:
            out.append(self.codec.encode(name, self.values[name], self.counters[name], t))
            self.counters[name] = next_counter(self.counters[name])
        self.last_sent_s = t
        return out

    def cycle(self, frames: list[can.Message] | None = None, alive: bool = True) -> tuple[float, list[can.Message]]:
        now = T0 + self.k * PERIOD_S
        if frames is None:
            frames = self.sensor_frames(now - PERIOD_S + self.phase_s) if alive and self.k > 0 else []
        out = self.core.cycle(now, frames)
        self.k += 1
        self.log.append((now, out))
        return now, out

    def run(self, n: int, alive: bool = True) -> list[tuple[float, list[can.Message]]]:
        return [self.cycle(alive=alive) for _ in range(n)]

    def to_active(self, check: bool = True) -> None:
        for _ in range(daemon_config().ecu.state.init_debounce_cycles + 5):
            self.cycle()
        assert self.core.state is State.ACTIVE or not check


def cmd_of(out: list[can.Message]) -> dict[str, float]:
    d = codec().decode(out[0])
    assert d.name == "SAVGS_CMD" and d.usable
    return d.signals


def status_of(out: list[can.Message]) -> dict[str, float] | None:
    for msg in out:
        d = codec().decode(msg)
        if d.name == "SAVGS_STATUS":
            assert d.usable
            return d.signals
    return None


def raw_frame(name: str, counter: int, ts: float, **values: float) -> can.Message:
    """CRC-correct frame whose values may be outside the DBC range (a faulty node)."""
    c = codec()
    msg = c.database.get_message_by_name(name)
    payload = msg.encode({"E2E_CRC": 0, "E2E_Counter": counter, **NOMINAL[name], **values},
                         scaling=True, padding=False, strict=False)
    return can.Message(timestamp=ts, arbitration_id=msg.frame_id, is_extended_id=False,
                       data=bytes(apply_profile2_crc(payload, c.frame(name).data_ids[counter])))


# ---------------------------------------------------------------------------------------------
# nominal behaviour


def test_startup_init_then_active_with_the_law_output_on_the_wire() -> None:
    rig = Rig(PropLaw())
    i_debounce = daemon_config().ecu.state.init_debounce_cycles
    trace = rig.run(i_debounce + 10)
    modes = [cmd_of(out)["Mode"] for _, out in trace]
    first_active = modes.index(State.ACTIVE)
    # frame 1 (cycle 1) syncs the counters, frame 2 (cycle 2) is the first valid: I cycles from there
    assert first_active == 2 + i_debounce - 1
    assert all(mo == State.INIT for mo in modes[:first_active])
    assert all(cmd_of(out)["SlSpeedCmd_radps"] == 0.0 for _, out in trace[:first_active])
    assert rig.law.resets == 1
    exo = math.radians(daemon_config().ecu.command.exo_angle_deg)
    cmd = cmd_of(trace[-1][1])
    assert cmd["SlSpeedCmd_radps"] == pytest.approx(GAIN * (exo - 1.2), abs=1e-3)
    assert cmd["SlAngleCmd_rad"] == pytest.approx(exo, abs=1e-4)
    # the law saw exactly the wire values, and the measured dt
    seen = rig.law.seen[-1]
    assert seen.sprung_acc_m_s2 == pytest.approx(0.5) and seen.deflection_m == pytest.approx(0.01)
    assert seen.unsprung_acc_m_s2 == pytest.approx(-1.0) and seen.sl_angle_rad == pytest.approx(1.2)


def test_command_counter_every_cycle_and_status_every_tenth() -> None:
    rig = Rig(PropLaw())
    trace = rig.run(45)
    counters = [codec().decode(out[0]).counter for _, out in trace]
    assert counters == [k % 16 for k in range(45)]
    status_cycles = [k for k, (_, out) in enumerate(trace) if status_of(out) is not None]
    assert status_cycles == [0, 10, 20, 30, 40]
    status_counters = [codec().decode(out[1]).counter for _, out in trace if len(out) > 1]
    assert status_counters == [0, 1, 2, 3, 4]
    assert [codec().decode(out[2]).name for _, out in trace if len(out) > 1] == ["SAVGS_DIAG"] * 5
    first = status_of(trace[0][1])
    assert first["State"] == State.INIT and first["TimeoutBodyAcc"] == 1   # nothing received yet
    later = status_of(trace[40][1])
    assert later["TimeoutBodyAcc"] == 0 and later["CrcFailWheel"] == 0


def test_status_carries_the_timing_summary_saturated_to_the_dbc() -> None:
    class Source:
        status = StatusTiming(wake_late_p99_us=3000.0, wake_late_max_us=60000.0,
                              sensor_to_cmd_p99_us=123.0, overrun_count=300)

    rig = Rig(PropLaw(), timing=Source())
    st_ = status_of(rig.cycle()[1])
    assert st_["WakeLateP99_us"] == 2550 and st_["WakeLateMax_us"] == 51000
    assert st_["SensorToCmdP99_us"] == 120          # 10 µs resolution: 123 -> 120
    assert st_["OverrunCount"] == 300 % 256


def test_identical_inputs_give_identical_frames() -> None:
    def scripted() -> list[bytes]:
        rig = Rig(PropLaw())
        rig.to_active()
        rig.run(20, alive=False)
        rig.run(150)
        return [bytes(m.data) for _, out in rig.log for m in out]

    assert scripted() == scripted()


# ---------------------------------------------------------------------------------------------
# faults (issue 4 acceptance, at cycle level)


@pytest.mark.parametrize("phase_s", [0.0, 0.0003, 0.00099])
def test_simulator_death_gives_safe_zero_speed_within_10_ms(phase_s: float) -> None:
    rig = Rig(PropLaw(), phase_s=phase_s)
    rig.to_active()
    steps_before = len(rig.law.seen)
    t_last = rig.last_sent_s
    first_missed_deadline = t_last + PERIOD_S
    trace = rig.run(30, alive=False)
    modes = [cmd_of(out)["Mode"] for _, out in trace]
    t_safe = trace[modes.index(State.SAFE)][0]
    assert t_safe - first_missed_deadline <= 0.010
    leave = modes.index(State.DEGRADED)
    # zero speed from the first non-ACTIVE cycle on, and SAFE stays
    assert all(cmd_of(out)["SlSpeedCmd_radps"] == 0.0 for _, out in trace[leave:])
    assert all(mo == State.SAFE for mo in modes[modes.index(State.SAFE):])
    # the controller ran only while the data were within their timeout
    timeout_s = daemon_config().ecu.inputs["BODY_ACC"].timeout_periods * PERIOD_S
    assert len(rig.law.seen) - steps_before == leave
    assert all(trace[i][0] - t_last <= timeout_s for i in range(leave))


def test_restart_after_safe_comes_back_active_after_the_debounce() -> None:
    rig = Rig(PropLaw())
    rig.to_active()
    rig.run(30, alive=False)
    assert rig.core.state is State.SAFE
    rig.counters = dict.fromkeys(NOMINAL, 9)        # a restarted simulator starts its counters anew
    m = daemon_config().ecu.state.recover_debounce_cycles
    trace = rig.run(m + 5)
    modes = [cmd_of(out)["Mode"] for _, out in trace]
    back = modes.index(State.ACTIVE)
    assert back == m          # cycle 0: the first frame syncs; cycle 1: first valid; cycle M: M-th valid
    assert all(mo == State.SAFE for mo in modes[:back])
    assert rig.law.resets == 2


def test_corrupted_crc_is_never_used() -> None:
    rig = Rig(PropLaw())
    rig.to_active()
    poison = 0.14
    for k in range(60):
        t = T0 + rig.k * PERIOD_S - PERIOD_S + rig.phase_s
        frames = rig.sensor_frames(t)
        if k % 7 == 0:
            bad = codec().encode("WHEEL_NODE", {**NOMINAL["WHEEL_NODE"], "SuspDeflection_m": poison},
                                 (rig.counters["WHEEL_NODE"] - 1) % 16, t)
            data = bytearray(bad.data)
            data[0] ^= 0x5A
            bad.data = data
            frames[1] = bad
        rig.cycle(frames)
    assert all(s.deflection_m != pytest.approx(poison) for s in rig.law.seen)
    assert rig.core.validity.by_name["WHEEL_NODE"].crc_faults == 9
    assert any(status_of(out) and status_of(out)["CrcFailWheel"] == 1 for _, out in rig.log[-60:])


def test_frozen_counter_is_never_used_and_ends_in_safe() -> None:
    rig = Rig(PropLaw())
    rig.to_active()
    frozen = (rig.counters["BODY_ACC"] - 1) % 16
    t_freeze = T0 + rig.k * PERIOD_S
    states = []
    for k in range(40):
        rig.values["BODY_ACC"]["SprungAccZ_mps2"] = 33.0 + 0.01 * k     # new values, frozen counter
        rig.counters["BODY_ACC"] = frozen
        now, out = rig.cycle()
        states.append((now, cmd_of(out)["Mode"], cmd_of(out)["SlSpeedCmd_radps"]))
    assert all(s.sprung_acc_m_s2 < 1.0 for s in rig.law.seen)
    t_safe = next(t for t, mode, _ in states if mode == State.SAFE)
    assert t_safe - t_freeze <= 0.010
    assert all(speed == 0.0 for _, mode, speed in states if mode != State.ACTIVE)
    assert any(status_of(out) and status_of(out)["CounterFailBodyAcc"] == 1 for _, out in rig.log[-40:])


def test_out_of_range_value_is_never_used() -> None:
    rig = Rig(PropLaw())
    rig.to_active()
    for k in range(30):
        t = T0 + rig.k * PERIOD_S - PERIOD_S + rig.phase_s
        frames = rig.sensor_frames(t)
        if k % 3 == 0:
            frames[2] = raw_frame("ACT_DRIVE", (rig.counters["ACT_DRIVE"] - 1) % 16, t, SlAngle_rad=6.5)
        rig.cycle(frames)
    assert all(s.sl_angle_rad == pytest.approx(1.2) for s in rig.law.seen)
    assert rig.core.validity.by_name["ACT_DRIVE"].range_faults == 10
    assert any(status_of(out) and status_of(out)["RangeFailActDrive"] == 1 for _, out in rig.log[-30:])


def test_drive_fault_leads_to_safe_and_clears_after_the_debounce() -> None:
    rig = Rig(PropLaw())
    rig.to_active()
    rig.values["ACT_DRIVE"]["DriveFault"] = 1
    modes = [cmd_of(out)["Mode"] for _, out in rig.run(10)]
    assert modes[0] == State.DEGRADED and modes[-1] == State.SAFE     # the first fault frame counts
    rig.values["ACT_DRIVE"]["DriveFault"] = 0
    rig.run(daemon_config().ecu.state.recover_debounce_cycles + 1)
    assert rig.core.state is State.ACTIVE and rig.law.resets == 2


@pytest.mark.parametrize(("law_output", "expected"), [(100.0, SPEED_LIMIT), (-100.0, -SPEED_LIMIT), (3.0, 3.0)])
def test_command_is_clamped_and_clamps_are_reported(law_output: float, expected: float) -> None:
    class Fixed(PropLaw):
        def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
            return law_output

    rig = Rig(Fixed())
    rig.to_active()
    ramp = math.ceil(abs(expected) / rig.core.slew_step_rad_s)   # the slew limit takes the command there
    out = rig.run(ramp)[-1][1]
    assert cmd_of(out)["SlSpeedCmd_radps"] == pytest.approx(expected, abs=1e-3)
    clamped = abs(law_output) > SPEED_LIMIT
    assert (rig.core.summary()["cmd_clamped"] > 0) == clamped
    statuses = [status_of(o) for _, o in rig.run(10)]
    assert [s["CmdClamped"] for s in statuses if s] == [int(clamped)]


@pytest.mark.parametrize("bad", ["nan", "inf", "raise"])
def test_a_failing_law_forces_safe_and_zero_speed(bad: str) -> None:
    class Broken(PropLaw):
        def __init__(self) -> None:
            super().__init__()
            self.broken = False

        def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
            if self.broken:
                if bad == "raise":
                    raise ZeroDivisionError("alpha")
                return float(bad)
            return super().step(inputs, exo_angle_rad)

    law = Broken()
    rig = Rig(law)
    rig.to_active()
    law.broken = True
    _, out = rig.cycle()
    assert cmd_of(out)["Mode"] == State.SAFE and cmd_of(out)["SlSpeedCmd_radps"] == 0.0
    assert rig.core.summary()["control_faults"] == 1 and rig.core.state is State.SAFE


def test_clock_not_advancing_is_treated_as_invalid() -> None:
    rig = Rig(PropLaw())
    rig.to_active()
    now = T0 + (rig.k - 1) * PERIOD_S
    out = rig.core.cycle(now, [])           # the same time as the previous cycle
    assert cmd_of(out)["Mode"] == State.DEGRADED and cmd_of(out)["SlSpeedCmd_radps"] == 0.0
    assert rig.core.clock_faults == 1


GARBAGE = st.one_of(
    st.builds(lambda i, d, e, r, ts: can.Message(timestamp=ts, arbitration_id=i, data=d, is_extended_id=e,
                                                 is_remote_frame=r, check=False),
              st.sampled_from([0x100, 0x110, 0x120, 0x080, 0x300, 0x1FFFFFFF, 0]),
              st.binary(max_size=8), st.booleans(), st.booleans(),
              st.floats(allow_nan=True, allow_infinity=True)),
    st.sampled_from([None, 42, "frame", b"\x00\x01"]),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.lists(GARBAGE, max_size=6), min_size=1, max_size=12),
       st.floats(allow_nan=True, allow_infinity=True))
def test_cycle_never_raises_on_any_bus_input(batches: list, t_jitter: float) -> None:
    rig = Rig(PropLaw())
    for k, batch in enumerate(batches):
        now = T0 + k * PERIOD_S if k % 5 else t_jitter
        out = rig.core.cycle(now, batch)
        cmd = cmd_of(out)
        assert abs(cmd["SlSpeedCmd_radps"]) <= SPEED_LIMIT
        assert cmd["Mode"] != State.ACTIVE and cmd["SlSpeedCmd_radps"] == 0.0   # never valid inputs


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-500, 500), st.floats(-0.15, 0.15), st.floats(0, 6.2832)),
                min_size=1, max_size=30),
       st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(1e6)))
def test_no_command_frame_ever_exceeds_the_limits(inputs: list, gain: float) -> None:
    class Wild(PropLaw):
        def step(self, i: ControlInputs, exo: float) -> float:
            return gain * (i.sprung_acc_m_s2 + i.unsprung_acc_m_s2 + i.deflection_m + exo - i.sl_angle_rad)

    rig = Rig(Wild())
    rig.to_active(check=math.isfinite(gain))     # an infinite gain faults at once: SAFE
    for sprung, unsprung, defl, angle in inputs:
        rig.values["BODY_ACC"]["SprungAccZ_mps2"] = sprung
        rig.values["WHEEL_NODE"].update(UnsprungAccZ_mps2=unsprung, SuspDeflection_m=defl)
        rig.values["ACT_DRIVE"]["SlAngle_rad"] = angle
        cmd = cmd_of(rig.cycle()[1])
        assert abs(cmd["SlSpeedCmd_radps"]) <= ACTUATOR_MAX_RAD_S
        if cmd["Mode"] != State.ACTIVE:
            assert cmd["SlSpeedCmd_radps"] == 0.0


# ---------------------------------------------------------------------------------------------
# configuration


def ecu_with_inputs(inputs: dict[str, InputConfig]) -> EcuConfig:
    return dataclasses.replace(daemon_config().ecu, inputs=inputs)


@pytest.mark.parametrize(("inputs", "match"), [
    ({"BODY_ACC": InputConfig(3), "WHEEL_NODE": InputConfig(3)}, r"ecu\.inputs\.ACT_DRIVE: missing"),
    ({**NOMINAL, "NO_SUCH": None}, r"ecu\.inputs\.NO_SUCH: not an input frame"),
    ({**NOMINAL, "SAVGS_CMD": None}, r"ecu\.inputs\.SAVGS_CMD: not an input frame"),
])
def test_config_naming_wrong_frames_is_refused(inputs: dict, match: str) -> None:
    inputs = {k: v if isinstance(v, InputConfig) else InputConfig(3.0) for k, v in inputs.items()}
    with pytest.raises(ConfigError, match=match):
        EcuCore(ecu_with_inputs(inputs), codec(), network(), one(PropLaw()), rate_hz=RATE_HZ)


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def test_daemon_yaml_errors_name_file_and_field(tmp_path: Path) -> None:
    data = yaml.safe_load(DAEMON_YAML.read_text())
    data["ecu"]["command"]["exo_angle_deg"] = 200.0
    bad = write_yaml(tmp_path / "daemon.yaml", data)
    with pytest.raises(ConfigError, match=r"daemon\.yaml: ecu\.command\.exo_angle_deg: must be <= 180"):
        load_daemon_config(bad)
    data = yaml.safe_load(DAEMON_YAML.read_text())
    data["scheduler"]["wait"] = "busyloop"
    with pytest.raises(ConfigError, match=r"scheduler\.wait: must be one of"):
        load_daemon_config(write_yaml(tmp_path / "daemon2.yaml", data))


def test_control_law_factory_errors(tmp_path: Path) -> None:
    cfg = daemon_config()
    for factory, match in (("no_such_module_xyz:load", "cannot import"),
                           ("tests.test_daemon_ecu:no_such_function", "no function"),
                           ("tests.test_daemon_ecu", "must be 'module:function'")):
        bad = dataclasses.replace(cfg, control_law=dataclasses.replace(cfg.control_law, factory=factory))
        with pytest.raises(ConfigError, match=rf"control_law\.factory: .*{match}"):
            make_control_laws(bad, network(), "daemon.yaml")
    slow = dataclasses.replace(cfg, control_law=dataclasses.replace(cfg.control_law,
                                                                    factory="tests.test_daemon_ecu:make_slow_law"))
    with pytest.raises(ConfigError, match="control rate is 1000 Hz, but the law"):
        make_control_laws(slow, network(), "daemon.yaml")
    ok = dataclasses.replace(cfg, control_law=dataclasses.replace(cfg.control_law,
                                                                  factory="tests.test_daemon_ecu:make_test_law",
                                                                  args={"gain": 2.0}))
    assert [law.gain for law in make_control_laws(ok, network(), "daemon.yaml").values()] == [2.0]


def test_a_rate_the_bus_cannot_carry_is_refused() -> None:
    cfg = daemon_config()
    bus_cfg = load_bus_config(BUS_YAML)
    assert check_bus_load(cfg, bus_cfg, codec().database) <= 0.5
    with pytest.raises(DaemonError, match="cannot carry"):
        check_bus_load(dataclasses.replace(cfg, rate_hz=3000.0), bus_cfg, codec().database)


def test_a_classic_bus_config_under_the_fd_network_is_one_line_naming_the_file() -> None:
    """The full car's daemon with the quarter car's bus.yaml (no data bitrate): a DaemonError that
    names the bus config, its field and the frame, not a ValueError from the load calculator."""
    cfg = load_daemon_config(REPO / "config" / "daemon_full.yaml")
    fd_codec, _ = load_network(cfg)
    with pytest.raises(DaemonError, match=r"bus\.yaml: data_bitrate: not set, .*frame SAVGS_CMD: CAN FD"):
        check_bus_load(cfg, load_bus_config(BUS_YAML), fd_codec.database, str(BUS_YAML))
    full_bus = load_bus_config(REPO / "config" / "bus_full.yaml")
    assert check_bus_load(cfg, full_bus, fd_codec.database, "bus_full.yaml") <= 0.5


# ---------------------------------------------------------------------------------------------
# bus and process


def test_bus_config_errors(tmp_path: Path) -> None:
    data = yaml.safe_load(BUS_YAML.read_text())
    data["interface"] = "pcan"
    with pytest.raises(ConfigError, match=r"interface: must be one of \['socketcan', 'udp_multicast', 'virtual'\]"):
        load_bus_config(write_yaml(tmp_path / "bus.yaml", data))
    data = yaml.safe_load(BUS_YAML.read_text())
    data["interface"] = "virtual"
    del data["virtual"]
    with pytest.raises(ConfigError, match="no 'virtual:' option block"):
        load_bus_config(write_yaml(tmp_path / "bus2.yaml", data))


def test_absent_or_down_can_interface_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(BusSetupError, match="does not exist") as exc:
        check_netdev("vcan_absent0", tmp_path)
    assert "\n" not in str(exc.value)
    dev = tmp_path / "vcan9"
    dev.mkdir()
    (dev / "flags").write_text("0x80\n")
    with pytest.raises(BusSetupError, match="is down"):
        check_netdev("vcan9", tmp_path)
    (dev / "flags").write_text("0xc1\n")
    check_netdev("vcan9", tmp_path)
    if not Path("/sys/class/net/vcan0").exists():
        with pytest.raises(BusSetupError, match="vcan0 does not exist"):
            open_bus(load_bus_config(BUS_YAML))


def process_configs(tmp_path: Path, **daemon_overrides: Any) -> tuple[Path, Path, str]:
    data = yaml.safe_load(DAEMON_YAML.read_text())
    data["control_law"]["factory"] = "tests.test_daemon_ecu:make_test_law"
    data["paths"] = {"timing_histogram": str(tmp_path / "timing.json"), "summary": str(tmp_path / "summary.json")}
    data.update(daemon_overrides)
    bus = yaml.safe_load(BUS_YAML.read_text())
    channel = f"daemon_test_{uuid.uuid4().hex}"
    bus["interface"] = "virtual"
    bus["virtual"] = {"channel": channel, "receive_own_messages": False, "preserve_timestamps": False}
    return write_yaml(tmp_path / "daemon.yaml", data), write_yaml(tmp_path / "bus.yaml", bus), channel


def test_daemon_process_runs_and_ends_with_a_safe_zero_command(tmp_path: Path) -> None:
    daemon_yaml, bus_yaml, channel = process_configs(tmp_path)
    observer = can.Bus(interface="virtual", channel=channel)
    lines: list[str] = []
    try:
        summary = run_daemon(daemon_yaml, bus_yaml, duration_s=0.15, log=lines.append)
        received = []
        while (msg := observer.recv(0.0)) is not None:
            received.append(codec().decode(msg))
    finally:
        observer.shutdown()
    assert lines and lines[0].startswith("RT setup: scheduler")
    cmds = [d for d in received if d.name == "SAVGS_CMD"]
    assert cmds and all(d.usable for d in cmds)
    assert cmds[-1].signals["Mode"] == State.SAFE and cmds[-1].signals["SlSpeedCmd_radps"] == 0.0
    assert all(d.signals["SlSpeedCmd_radps"] == 0.0 for d in cmds)      # no sensors: never ACTIVE
    assert [d.counter for d in cmds] == [k % 16 for k in range(len(cmds))]
    assert summary["stop_reason"] == "duration reached" and summary["ecu"]["state"] == "SAFE"
    assert summary["timing"]["cycles"] == summary["ecu"]["cycles"] > 0
    assert len(cmds) == summary["ecu"]["commands"]
    assert (tmp_path / "summary.json").exists()
    timing = yaml.safe_load((tmp_path / "timing.json").read_text())    # JSON is YAML
    assert timing["histograms"]["wake_late_us"]["count"] == summary["timing"]["cycles"]


def test_savgs_daemon_command_bad_bus_is_one_line_user_error(tmp_path: Path) -> None:
    from savgs.cli import UserError
    from savgs.commands import daemon as command

    daemon_yaml, _, _ = process_configs(tmp_path)
    bus = yaml.safe_load(BUS_YAML.read_text())
    bus["interface"] = "socketcan"
    bus["socketcan"]["channel"] = "vcan_absent7"
    bus_yaml = write_yaml(tmp_path / "bus_socketcan.yaml", bus)
    parser = argparse.ArgumentParser()
    command.add_parser(parser.add_subparsers())
    args = parser.parse_args(["daemon", "--daemon-config", str(daemon_yaml), "--bus-config", str(bus_yaml),
                              "--duration", "0.1"])
    with pytest.raises(UserError, match="vcan_absent7 does not exist") as exc:
        args.func(args)
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "summary.json").exists()
    bad = parser.parse_args(["daemon", "--duration", "-1"])
    with pytest.raises(UserError, match="--duration"):
        bad.func(bad)



def test_exo_angle_override_goes_on_the_wire_and_is_range_checked() -> None:
    core = EcuCore(daemon_config().ecu, codec(), network(), one(PropLaw()), rate_hz=RATE_HZ, exo_angle_deg=120.0)
    assert cmd_of(core.cycle(T0, []))["SlAngleCmd_rad"] == pytest.approx(math.radians(120.0), abs=1e-4)
    with pytest.raises(ConfigError, match=r"ecu\.command\.exo_angle_deg: 200.0 deg is outside the DBC range"):
        EcuCore(daemon_config().ecu, codec(), network(), one(PropLaw()), rate_hz=RATE_HZ, exo_angle_deg=200.0)


def test_sigterm_stops_the_daemon_process_cleanly(tmp_path: Path) -> None:
    import json
    import os
    import signal
    import subprocess
    import sys

    daemon_yaml, bus_yaml, _ = process_configs(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "savgs", "daemon", "--daemon-config", str(daemon_yaml),
                             "--bus-config", str(bus_yaml)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()          # the RT report: the loop is about to start
        assert first.startswith("RT setup:"), first
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "SIGTERM" and summary["ecu"]["state"] == "SAFE"
    assert summary["ecu"]["internal_faults"] == 0 and summary["loop_faults"] == 0


# ---------------------------------------------------------------------------------------------
# input wait (daemon/main.py _make_body, scheduler.input_wait_periods)

def _body_on_virtual_bus(input_wait_s: float, late_frame: bool, input_poll_s: float = 0.0,
                         queued_age_s: float = 0.001, period_s: float = 0.01,
                         queued: int = len(NOMINAL) - 1) -> tuple[EcuCore, Any]:
    """``queued`` inputs already on the bus, stamped ``queued_age_s`` before the body runs (a
    free-running daemon of period ``period_s``: frames younger than a period are this period's);
    the last input sent by another thread once the body waits (``late_frame``). Returns the core
    after one body call and the loop counters."""
    channel = f"wait_test_{uuid.uuid4().hex}"
    daemon_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    node = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    cfg = daemon_config()
    core = EcuCore(cfg.ecu, codec(), network(), one(PropLaw()), rate_hz=1.0 / period_s)
    counters = _LoopCounters()
    body = _make_body(core, CycleTiming(cfg.timing, tuple(cfg.ecu.inputs)), daemon_bus, 64, counters,
                      input_wait_s=input_wait_s, input_poll_s=input_poll_s, phase_s=None)
    names = list(NOMINAL)
    queued_s = time.time() - queued_age_s
    for name in names[:queued]:
        node.send(codec().encode(name, NOMINAL[name], 0, queued_s))
    sender = None
    if late_frame:
        def send_late() -> None:
            time.sleep(0.02)   # well inside the wait below, long after the body started waiting
            node.send(codec().encode(names[-1], NOMINAL[names[-1]], 0, time.time()))
        sender = threading.Thread(target=send_late)
        sender.start()
    try:
        body()
    finally:
        if sender is not None:
            sender.join()
        node.shutdown()
        daemon_bus.shutdown()
    return core, counters


def _heard(core: EcuCore) -> dict[str, bool]:
    return {s.name: math.isfinite(s.seen_timestamp_s) for s in core.validity.inputs}


@pytest.mark.parametrize("poll_s", [0.0, 0.005, 2.0])    # block only; poll, then block; poll throughout
def test_input_wait_takes_a_late_frame_into_this_cycle(poll_s: float) -> None:
    core, counters = _body_on_virtual_bus(input_wait_s=2.0, late_frame=True, input_poll_s=poll_s)
    assert all(_heard(core).values()) and counters.input_wait_expired == 0


def test_without_input_wait_a_late_frame_waits_for_the_next_cycle() -> None:
    core, counters = _body_on_virtual_bus(input_wait_s=0.0, late_frame=True)
    heard = _heard(core)
    assert heard[list(NOMINAL)[-1]] is False and sum(heard.values()) == len(NOMINAL) - 1


@pytest.mark.parametrize("poll_s", [0.0, 0.05])
def test_input_wait_ends_and_is_counted_when_an_input_stays_silent(poll_s: float) -> None:
    core, counters = _body_on_virtual_bus(input_wait_s=0.05, late_frame=False, input_poll_s=poll_s)
    assert counters.input_wait_expired == 1 and core.writer.commands_built == 1


def test_input_polling_only_with_rt_priority() -> None:
    sched = dataclasses.replace(daemon_config().scheduler, input_poll_us=100.0)
    warnings: list[str] = []
    assert input_poll_s(sched, True, warnings) == pytest.approx(1e-4) and not warnings
    assert input_poll_s(sched, False, warnings) == 0.0
    assert warnings == ["input_poll_us 100 not used (no RT priority): the input wait blocks"]


def test_frames_of_the_previous_period_do_not_end_the_wait() -> None:
    # Every input queued, but stamped before this period began (a late simulator): the frames
    # are used, yet the wait goes on for this period's frames (here in vain).
    core, counters = _body_on_virtual_bus(input_wait_s=0.05, late_frame=False, queued_age_s=0.02, period_s=0.01,
                                          queued=len(NOMINAL))
    assert all(_heard(core).values()) and counters.input_wait_expired == 1
    core, counters = _body_on_virtual_bus(input_wait_s=0.05, late_frame=False, queued_age_s=0.005, period_s=0.01,
                                          queued=len(NOMINAL))
    assert all(_heard(core).values()) and counters.input_wait_expired == 0     # this period's: no wait


@pytest.mark.parametrize(("wall_s", "expected_s"), [
    (1000.0001, 999.999),       # before this period's deadline (phase 0.3 ms): still the previous period
    (1000.0003, 1000.0),        # on time
    (1000.0009, 1000.0),        # 0.6 ms late: the same period
    (1000.0013, 1000.001),      # a period late: the next one
])
def test_sensor_period_start_on_the_grid(wall_s: float, expected_s: float) -> None:
    assert sensor_period_start_s(wall_s, 0.001, 0.0003) == pytest.approx(expected_s, abs=1e-9)
    assert sensor_period_start_s(wall_s, 0.001, None) == pytest.approx(wall_s - 0.001)


def test_phase_plus_input_wait_must_lie_within_the_period(tmp_path: Path) -> None:
    data = yaml.safe_load(DAEMON_YAML.read_text())
    data["scheduler"].update(phase_us=300.0, input_wait_periods=0.7)
    path = write_yaml(tmp_path / "daemon.yaml", data)
    with pytest.raises(DaemonError, match=r"phase_us 300 us \+ the input wait 700 us"):
        check_phase(load_daemon_config(path))
