"""The ECU cycle core: frames in, command (and heartbeat) frames out, one call per cycle.

One job: ``EcuCore.cycle(now_s, frames)`` ingests the sensor frames received since the
last cycle (validity.py), runs the state machine (state.py), steps the control law only
when ACTIVE, and builds SAVGS_CMD every cycle and SAVGS_STATUS every
``status.period_cycles`` cycles, each with its own E2E profile 2 alive counter
(DESIGN.md §5-§6, issue 4 item 2). It is pure and clock-free: time comes only from
``now_s`` and the frames' own timestamps, so SIL and replay drive it with a virtual clock
and get identical outputs for identical inputs. It never raises: any exception inside a
cycle forces SAFE, is counted, and the cycle still returns a zero-speed SAFE command.

Timebase: ``now_s`` must be in the timebase of the frames' ``timestamp`` — in HIL that is
``time.time()`` (socketcan and udp_multicast stamp frames with the kernel's
CLOCK_REALTIME; the virtual bus with ``time.time()`` unless the sender's timestamps are
preserved, as SIL does with its virtual clock). The scheduler's deadlines are
CLOCK_MONOTONIC and never enter this module.

Command path (belt and braces after the firmware's own limits): the law's SL speed
command is clamped to the DBC range of ``SlSpeedCmd_radps`` and to
``command.max_sl_speed_radps`` (137 rpm = 14.3466 rad/s, paper Table A.4); every clamp is
counted and flagged in ``CmdClamped``. A non-finite command or an exception of the law
is a hard fault (SAFE). ``SlAngleCmd_rad`` carries the exogenous angle (config, or the
``exo_angle_deg`` override a scenario runner passes) and ``Mode`` the state.

The control law is given as ``ControlLaw`` (below); the firmware's step
(firmware_model/step.py) implements it. ``ControlInputs.dt_s`` is the measured time since
the previous controller step; on the reset step (entering ACTIVE from INIT or SAFE) it is
the nominal period ``1 / rate_hz``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import can

from daemon.state import Action, State, StateConfig, StateMachine
from daemon.timing import NO_STATUS_TIMING, StatusTiming
from daemon.validity import InputConfig, InputValidity, ValidityConfig
from dbc.codec import Codec, DbcError, next_counter
from firmware_model.config import ConfigError, bounded

DEFAULT_SOURCE = "config/daemon.yaml"

# The wire contract (dbc/savgs.dbc): frames and signals this core reads and writes.
BODY_ACC, WHEEL_NODE, ACT_DRIVE = "BODY_ACC", "WHEEL_NODE", "ACT_DRIVE"
SIG_SPRUNG_ACC = "SprungAccZ_mps2"
SIG_UNSPRUNG_ACC = "UnsprungAccZ_mps2"
SIG_DEFLECTION = "SuspDeflection_m"
SIG_SL_ANGLE = "SlAngle_rad"
SIG_DRIVE_FAULT = "DriveFault"
INPUT_SIGNALS: Mapping[str, tuple[str, ...]] = {
    BODY_ACC: (SIG_SPRUNG_ACC,),
    WHEEL_NODE: (SIG_UNSPRUNG_ACC, SIG_DEFLECTION),
    ACT_DRIVE: (SIG_SL_ANGLE, SIG_DRIVE_FAULT),
}
CMD_FRAME, STATUS_FRAME = "SAVGS_CMD", "SAVGS_STATUS"
SIG_MODE, SIG_SPEED_CMD, SIG_ANGLE_CMD = "Mode", "SlSpeedCmd_radps", "SlAngleCmd_rad"
SIG_STATE, SIG_CMD_CLAMPED = "State", "CmdClamped"
SIG_WAKE_P99, SIG_WAKE_MAX = "WakeLateP99_us", "WakeLateMax_us"
SIG_S2C_P99, SIG_OVERRUNS = "SensorToCmdP99_us", "OverrunCount"
# SAVGS_STATUS fault-bit suffix of each input frame.
STATUS_SUFFIX: Mapping[str, str] = {BODY_ACC: "BodyAcc", WHEEL_NODE: "Wheel", ACT_DRIVE: "ActDrive"}
FAULT_PREFIXES = ("Timeout", "CrcFail", "CounterFail", "RangeFail")


class ControlInputs(NamedTuple):
    """What the control law gets each step (mirrors firmware_model.step.ControlInputs)."""

    sprung_acc_m_s2: float      # BODY_ACC.SprungAccZ_mps2 (z down, gravity-compensated)
    unsprung_acc_m_s2: float    # WHEEL_NODE.UnsprungAccZ_mps2
    deflection_m: float         # WHEEL_NODE.SuspDeflection_m (extension positive)
    sl_angle_rad: float         # ACT_DRIVE.SlAngle_rad: encoder angle θ_SL − θ_SL^(min), in [0, 2π)
    dt_s: float                 # measured time since the previous ACTIVE step


class ControlLaw(Protocol):
    """The firmware step as the daemon uses it (implemented in firmware_model/step.py)."""

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None: ...

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float: ...  # SL speed command, rad/s


class StatusTimingSource(Protocol):
    """Anything with the compact timing summary of the last window (daemon.timing.CycleTiming)."""

    @property
    def status(self) -> StatusTiming: ...


@dataclass(frozen=True)
class CommandConfig:
    """``ecu.command`` section of config/daemon.yaml."""

    max_sl_speed_radps: float = bounded(gt=0, unit="rad/s")   # 137 rpm = 14.3466 rad/s (Table A.4)
    exo_angle_deg: float = bounded(ge=0, le=180, unit="deg")   # exogenous SL angle command θ_SL^(e)
    drive_fault_is_invalid: bool = True                        # ACT_DRIVE.DriveFault=1 counts as invalid input


@dataclass(frozen=True)
class StatusConfig:
    """``ecu.status`` section of config/daemon.yaml."""

    period_cycles: int = bounded(gt=0)   # SAVGS_STATUS every this many cycles (10 ms at 1 kHz)


@dataclass(frozen=True)
class EcuConfig:
    """``ecu`` section of config/daemon.yaml: everything the cycle core needs."""

    inputs: dict[str, InputConfig]
    validity: ValidityConfig
    state: StateConfig
    command: CommandConfig
    status: StatusConfig


class EcuCore:
    """The per-cycle ECU logic (module docstring); one instance per run."""

    def __init__(self, config: EcuConfig, codec: Codec, control_law: ControlLaw, *, rate_hz: float,
                 timing: StatusTimingSource | None = None, source: str = DEFAULT_SOURCE,
                 exo_angle_deg: float | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(source, "rate_hz", f"must be a finite number > 0, got {rate_hz!r}")
        check_ecu_wiring(config, codec, source)
        self._codec = codec
        self._law = control_law
        self._timing = timing
        self.period_s = 1.0 / rate_hz
        self.validity = InputValidity(codec, config.inputs, config.validity, source, "ecu.inputs")
        self.machine = StateMachine(config.state)
        v = self.validity.by_name
        self._body, self._wheel, self._act = v[BODY_ACC], v[WHEEL_NODE], v[ACT_DRIVE]
        self._drive_fault_invalid = config.command.drive_fault_is_invalid
        lo, hi = codec.frames[CMD_FRAME].ranges[SIG_SPEED_CMD]
        # The largest wire value not above the limit: cantools rounds to the nearest code, so a
        # clamp between two codes could otherwise go out on the wire above the limit.
        scale = codec.database.get_message_by_name(CMD_FRAME).get_signal_by_name(SIG_SPEED_CMD).scale
        limit = min(config.command.max_sl_speed_radps, hi, -lo)
        self.speed_limit_radps = math.floor(limit / scale + WIRE_GRID_TOL) * scale
        if self.speed_limit_radps <= 0:
            raise DbcError(f"{codec.source}: {CMD_FRAME}.{SIG_SPEED_CMD} range [{lo}, {hi}] does not contain 0")
        exo_deg = config.command.exo_angle_deg if exo_angle_deg is None else exo_angle_deg
        self.exo_angle_rad = math.radians(exo_deg)
        a_lo, a_hi = codec.frames[CMD_FRAME].ranges[SIG_ANGLE_CMD]
        if not a_lo <= self.exo_angle_rad <= a_hi:   # also refuses NaN
            raise ConfigError(source, "ecu.command.exo_angle_deg",
                              f"{exo_deg} deg is outside the DBC range of {CMD_FRAME}.{SIG_ANGLE_CMD} "
                              f"[{a_lo}, {a_hi}] rad")
        self._status_period = config.status.period_cycles
        status_ranges = codec.frames[STATUS_FRAME].ranges
        self._status_max = {sig: status_ranges[sig][1] for sig in (SIG_WAKE_P99, SIG_WAKE_MAX, SIG_S2C_P99)}
        self._overrun_modulo = int(status_ranges[SIG_OVERRUNS][1]) + 1
        self._status_bits = tuple((s, tuple(f"{p}{STATUS_SUFFIX[s.name]}" for p in FAULT_PREFIXES))
                                  for s in self.validity.inputs)
        # reused signal dictionaries (codec.encode reads them; nothing keeps them)
        self._cmd = {SIG_MODE: int(State.INIT), SIG_SPEED_CMD: 0.0, SIG_ANGLE_CMD: self.exo_angle_rad}
        self._status = dict.fromkeys(codec.frames[STATUS_FRAME].signal_names, 0)
        self._cmd_counter = 0
        self._status_counter = 0
        self._cycle_index = 0
        self._last_now_s = -math.inf
        self._last_step_s = math.nan
        self._updated = False
        self._window_clamped = False
        self.newest_input_timestamp_s = math.nan
        self.stepped = False            # the controller ran in the last cycle
        self.last_speed_cmd_radps = 0.0
        self.cmd_clamped = 0
        self.control_faults = 0
        self.internal_faults = 0
        self.clock_faults = 0
        self.drive_fault_cycles = 0
        self.commands_built = 0
        self.status_built = 0

    @property
    def state(self) -> State:
        return self.machine.state

    def cycle(self, now_s: float, frames: Sequence[can.Message]) -> list[can.Message]:
        """One control cycle at time ``now_s`` with the frames received since the last one
        (oldest first). Returns SAVGS_CMD, plus SAVGS_STATUS on status cycles."""
        self._updated = False
        try:
            return self._cycle(now_s, frames)
        except Exception:  # never raise out of a cycle: SAFE, counted, zero speed
            self.internal_faults += 1
            return self._fail_safe(now_s)

    def shutdown(self, now_s: float) -> list[can.Message]:
        """Final frames on a clean stop: SAFE, zero speed, and a status frame."""
        self.machine.force_safe(after_update=False)
        self.stepped = False
        try:
            return [self._command(now_s, 0.0), self._status_frame(now_s)]
        except Exception:
            self.internal_faults += 1
            return []

    def _fail_safe(self, now_s: float) -> list[can.Message]:
        self.machine.force_safe(after_update=self._updated)
        self.stepped = False
        self._cycle_index += 1
        try:
            return [self._command(now_s if math.isfinite(now_s) else 0.0, 0.0)]
        except Exception:
            return []

    def _cycle(self, now_s: float, frames: Sequence[can.Message]) -> list[can.Message]:
        validity = self.validity
        ingest = validity.ingest
        for msg in frames:
            ingest(msg, now_s)
        clock_ok = now_s > self._last_now_s and now_s < math.inf
        if not clock_ok:
            self.clock_faults += 1
        if math.isfinite(now_s):
            self._last_now_s = now_s
        ok = validity.update(now_s) and clock_ok
        act = self._act
        if self._drive_fault_invalid and act.valid and act.signals[SIG_DRIVE_FAULT]:
            self.drive_fault_cycles += 1
            ok = False
        action = self.machine.update(ok)
        self._updated = True
        speed = 0.0
        self.stepped = False
        if action is not Action.ZERO:
            speed = self._run_law(now_s, action)
        self.newest_input_timestamp_s = validity.newest_timestamp_s()
        out = [self._command(now_s, speed)]
        if self._cycle_index % self._status_period == 0:
            out.append(self._status_frame(now_s))
        self._cycle_index += 1
        return out

    def _run_law(self, now_s: float, action: Action) -> float:
        body, wheel = self._body.signals, self._wheel.signals
        reset = action is Action.RESET
        dt_s = self.period_s if reset else now_s - self._last_step_s
        inputs = ControlInputs(body[SIG_SPRUNG_ACC], wheel[SIG_UNSPRUNG_ACC], wheel[SIG_DEFLECTION],
                               self._act.signals[SIG_SL_ANGLE], dt_s)
        try:
            if reset:
                self._law.reset(inputs, self.exo_angle_rad)
            raw = float(self._law.step(inputs, self.exo_angle_rad))
        except Exception:
            raw = math.nan
        if not math.isfinite(raw):
            self.control_faults += 1
            self.machine.force_safe()
            return 0.0
        self._last_step_s = now_s
        self.stepped = True
        limit = self.speed_limit_radps
        if raw > limit or raw < -limit:
            self.cmd_clamped += 1
            self._window_clamped = True
            raw = limit if raw > 0 else -limit
        return raw

    def _command(self, now_s: float, speed_radps: float) -> can.Message:
        cmd = self._cmd
        cmd[SIG_MODE] = int(self.machine.state)
        cmd[SIG_SPEED_CMD] = speed_radps if self.machine.state is State.ACTIVE else 0.0
        msg = self._codec.encode(CMD_FRAME, cmd, self._cmd_counter, now_s)
        self._cmd_counter = next_counter(self._cmd_counter)
        self.last_speed_cmd_radps = cmd[SIG_SPEED_CMD]
        self.commands_built += 1
        return msg

    def _status_frame(self, now_s: float) -> can.Message:
        st = self._status
        st[SIG_STATE] = int(self.machine.state)
        for inp, (timeout, crc, counter, rng) in self._status_bits:
            st[timeout] = int(inp.window_timeout)
            st[crc] = int(inp.window_crc)
            st[counter] = int(inp.window_counter)
            st[rng] = int(inp.window_range)
        st[SIG_CMD_CLAMPED] = int(self._window_clamped)
        timing = self._timing.status if self._timing is not None else NO_STATUS_TIMING
        top = self._status_max
        st[SIG_WAKE_P99] = min(max(timing.wake_late_p99_us, 0.0), top[SIG_WAKE_P99])
        st[SIG_WAKE_MAX] = min(max(timing.wake_late_max_us, 0.0), top[SIG_WAKE_MAX])
        st[SIG_S2C_P99] = min(max(timing.sensor_to_cmd_p99_us, 0.0), top[SIG_S2C_P99])
        st[SIG_OVERRUNS] = timing.overrun_count % self._overrun_modulo
        msg = self._codec.encode(STATUS_FRAME, st, self._status_counter, now_s)
        self._status_counter = next_counter(self._status_counter)
        self.validity.clear_window()
        self._window_clamped = False
        self.status_built += 1
        return msg

    def summary(self) -> dict[str, Any]:
        """Counters of the run so far (the daemon's run summary JSON)."""
        m = self.machine
        return {
            "state": m.state.name,
            "cycles": self._cycle_index,
            "cycles_in_state": {s.name: m.cycles_in_state[s] for s in State},
            "transitions": m.transitions,
            "hard_faults": m.hard_faults,
            "control_faults": self.control_faults,
            "internal_faults": self.internal_faults,
            "clock_faults": self.clock_faults,
            "drive_fault_cycles": self.drive_fault_cycles,
            "cmd_clamped": self.cmd_clamped,
            "commands": self.commands_built,
            "status_frames": self.status_built,
            "speed_limit_radps": self.speed_limit_radps,
            "exo_angle_rad": self.exo_angle_rad,
            **self.validity.counts(),
        }


WIRE_GRID_TOL = 1e-9  # a limit that is already a whole number of wire steps stays as it is


def _check_outputs(codec: Codec) -> None:
    for frame, needed in ((CMD_FRAME, {SIG_MODE, SIG_SPEED_CMD, SIG_ANGLE_CMD}),
                          (STATUS_FRAME, {SIG_STATE, SIG_CMD_CLAMPED, SIG_WAKE_P99, SIG_WAKE_MAX,
                                          SIG_S2C_P99, SIG_OVERRUNS}
                           | {f"{p}{s}" for p in FAULT_PREFIXES for s in STATUS_SUFFIX.values()})):
        if frame not in codec.frames:
            raise DbcError(f"{codec.source}: the ECU's output frame {frame} is missing")
        have = set(codec.frames[frame].signal_names)
        if needed - have:
            raise DbcError(f"{codec.source}: frame {frame} lacks signal(s) {', '.join(sorted(needed - have))}")
    expected = {s.value: s.name for s in State}
    for frame, sig in ((CMD_FRAME, SIG_MODE), (STATUS_FRAME, SIG_STATE)):
        if codec.choices(frame, sig) != expected:
            raise DbcError(f"{codec.source}: {frame}.{sig} value table must be {expected}")


def check_ecu_wiring(config: EcuConfig, codec: Codec, source: str) -> None:
    """The config's inputs and the ECU's outputs must exist in the DBC with the signals the
    cycle uses: checked before anything slow (the control law) is loaded."""
    _check_inputs(config.inputs, codec, source)
    _check_outputs(codec)


def _check_inputs(inputs: Mapping[str, InputConfig], codec: Codec, source: str) -> None:
    """The configured inputs must be exactly the frames the control law reads, with the
    signals it needs, all present in the DBC."""
    for name in inputs:
        if name not in codec.frames:
            raise ConfigError(source, f"ecu.inputs.{name}",
                              f"no such frame in {codec.source} (known: {', '.join(codec.frames)})")
        if name not in INPUT_SIGNALS:
            raise ConfigError(source, f"ecu.inputs.{name}",
                              f"not an input of the ECU (inputs: {', '.join(INPUT_SIGNALS)})")
    for name, signals in INPUT_SIGNALS.items():
        if name not in inputs:
            raise ConfigError(source, f"ecu.inputs.{name}", f"missing (the controller reads {', '.join(signals)})")
        if name not in codec.frames:
            raise DbcError(f"{codec.source}: the ECU's input frame {name} is missing")
        have = set(codec.frames[name].signal_names)
        lacking = [s for s in signals if s not in have]
        if lacking:
            raise DbcError(f"{codec.source}: frame {name} lacks signal(s) {', '.join(lacking)}")
