"""The ECU cycle: frames in, command and status frames out, one call per cycle.

One job: compose read -> update -> write (openpilot's CarState/CarController split,
ros2_control's read/update/write) over the corners of the wire contract (``dbc.contract``):
``daemon.inputs`` turns the frames received since the last cycle into typed per-corner
inputs, ``daemon.corner`` runs each corner's state machine and control law, and
``daemon.supervisor`` widens a corner's fault to its fault domain (corner, axle or
vehicle) and ``daemon.outputs`` encodes the commands every cycle and the status frame every status
period. Pure and clock-free: time comes only from ``now_s`` and the frames' own
timestamps, so SIL and replay drive it with a virtual clock and get identical outputs for
identical inputs. It never raises: an exception inside a cycle forces SAFE, is counted,
and the cycle still returns zero-speed SAFE commands.

Timebase: ``now_s`` is the timebase of the frames' ``timestamp`` — in HIL ``time.time()``
(socketcan and udp_multicast stamp frames with CLOCK_REALTIME; SIL preserves the sender's
virtual timestamps). A cycle time that does not increase is a clock fault (not ok).

Command limits: the law's command is clamped to its own actuator speed limit
(``max_speed_rad_s``, from config/actuator.yaml through the firmware) and to the DBC range of
the speed signal, rounded down to the wire grid (cantools rounds to the nearest code, so a
limit between two codes could otherwise go out above it), and slew-limited: it changes by at
most ``a_max * period`` between two cycles, a_max = T / (N² J_rotor + J_link) of the actuator's
``ecu.command.slew_limit_set`` (``firmware_model.vehicle.load_max_sl_accel_rad_s2``; 637 rad/s²
with peak limits, 0.64 rad/s per 1 ms cycle): a faster change is one the drive cannot follow.
The zero speed of a non-ACTIVE state is not slew-limited (the fail-safe acts at once).

ECU-level faults, besides each corner's inputs (``daemon.inputs``): a non-increasing cycle time
(clock fault); a frame of an own ID the ECU did not send (``daemon.ownframes``: masquerade, every
corner not ok in that cycle); and the ECU's own stall: a cycle more than the shortest input
timeout after the previous one starts an own stall (OwnStall): until the drained frames reach back
to within that timeout of ``now_s`` (the backlog is consumed), an input that is not fresh is
reported as the ECU's stall, not as that input's Timeout. The reaction is the inputs' own (stale
values are not fresh, so not ok; fresh ones from the backlog are used).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from common.config import ConfigError, bounded
from daemon.corner import ControlLaw, CornerController
from daemon.inputs import CornerInputs, InputAdapter, InputConfig, ValidityConfig
from daemon.outputs import OutputAdapter, StatusTimingSource
from daemon.ownframes import OwnFrameWatch
from daemon.plausibility import PlausibilityRule, compile_rules
from daemon.state import State, StateConfig
from daemon.supervisor import Supervisor, SupervisorConfig
from dbc.codec import Codec, DbcError
from dbc.contract import Network
from dbc.secoc import SecOc
from firmware_model.vehicle import DEFAULT_ACTUATOR_PATH, load_max_sl_accel_rad_s2

DEFAULT_SOURCE = "config/daemon.yaml"
# Worst state first: what the status frame reports for the ECU as a whole.
STATE_SEVERITY = (State.SAFE, State.DEGRADED, State.INIT, State.ACTIVE)


@dataclass(frozen=True)
class CommandConfig:
    """``ecu.command`` section of config/daemon.yaml."""

    exo_angle_deg: float = bounded(ge=0, le=180, unit="deg")   # exogenous SL angle command θ_SL^(e)
    drive_fault_is_invalid: bool = True                        # a drive fault counts as invalid input
    slew_limit_set: str = "peak"          # limit set of the actuator file whose torque bounds the slew
    actuator: str | None = None           # the actuator file; None: the shipped config/actuator.yaml


@dataclass(frozen=True)
class OwnFramesConfig:
    """``ecu.own_frames``: masquerade detection on the ECU's own IDs (daemon/ownframes.py)."""

    echo_window_frames: int = bounded(ge=1)   # echoes of one ID expected at most (udp_multicast)


@dataclass(frozen=True)
class EcuConfig:
    """``ecu`` section of config/daemon.yaml: everything the cycle core needs."""

    inputs: dict[str, InputConfig]
    validity: ValidityConfig
    state: StateConfig
    command: CommandConfig
    supervisor: SupervisorConfig
    own_frames: OwnFramesConfig = OwnFramesConfig(echo_window_frames=4)
    plausibility: dict[str, PlausibilityRule] = field(default_factory=dict)


class EcuCore:
    """The per-cycle ECU logic (module docstring); one instance per run."""

    def __init__(self, config: EcuConfig, codec: Codec, network: Network, laws: Mapping[str, ControlLaw], *,
                 rate_hz: float, timing: StatusTimingSource | None = None, source: str = DEFAULT_SOURCE,
                 exo_angle_deg: float | None = None, own_frames_echoed: bool = False,
                 secoc: SecOc | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(source, "rate_hz", f"must be a finite number > 0, got {rate_hz!r}")
        if network.secoc is not None and secoc is None:   # fail closed: no unauthenticated ECU on it
            raise ConfigError(network.source, "secoc", "the network authenticates its frames: the ECU needs "
                              "its key (dbc.secoc.load_secoc)")
        check_ecu_wiring(config, codec, network, source)
        self.period_s = 1.0 / rate_hz
        rules = compile_rules(config.plausibility, codec, network, source)
        self.own = OwnFrameWatch((codec.frames[f].frame_id for f in network.output_frames),
                                 echoed=own_frames_echoed, echo_window_frames=config.own_frames.echo_window_frames)
        self.reader = InputAdapter(codec, network, config.inputs, config.validity,
                                   drive_fault_is_invalid=config.command.drive_fault_is_invalid, source=source,
                                   rules=rules, own=self.own, secoc=secoc)
        self.validity = self.reader.validity
        accel_rad_s2 = _max_accel(config.command, source)
        self.slew_step_rad_s = accel_rad_s2 * self.period_s
        self._stall_s = min(s.timeout_s for s in self.validity.inputs)
        self._stalled = False
        self.own_stalls = 0
        self.masquerade_cycles = 0
        self.left_active_causes: dict[str, int] = {}
        self.left_active_unexplained = 0
        self._window_stall = False
        exo_deg = config.command.exo_angle_deg if exo_angle_deg is None else exo_angle_deg
        exo_rad = math.radians(exo_deg)
        self.corners: tuple[CornerController, ...] = tuple(
            CornerController(c.name, laws[c.name], config.state,
                             speed_limit_rad_s=wire_speed_limit(codec, c.command["sl_speed_cmd_rad_s"].frame,
                                                                c.command["sl_speed_cmd_rad_s"].signal,
                                                                laws[c.name].max_speed_rad_s),
                             slew_step_rad_s=self.slew_step_rad_s,
                             exo_angle_rad=_checked_exo(codec, c.command["sl_angle_cmd_rad"].frame,
                                                        c.command["sl_angle_cmd_rad"].signal, exo_deg, exo_rad,
                                                        source))
            for c in network.corners)
        self.supervisor = Supervisor([c.axle for c in network.corners], config.supervisor)
        self.writer = OutputAdapter(codec, network, self.reader.frames, timing, secoc)
        self.status_period_cycles = status_period_cycles(codec, network, rate_hz)
        self.exo_angle_rad = exo_rad
        self._cycle_index = 0
        self._last_now_s = -math.inf
        self._updated = False
        self.newest_input_timestamp_s = math.nan
        self.stepped = False            # a controller ran in the last cycle
        self.last_inputs: tuple[CornerInputs, ...] = ()
        self.internal_faults = 0
        self.clock_faults = 0

    @property
    def state(self) -> State:
        """The worst corner state (the ECU's state as the status frame reports it)."""
        states = {c.state for c in self.corners}
        return next(s for s in STATE_SEVERITY if s in states)

    @property
    def last_speed_cmd_radps(self) -> float:
        return self.corners[0].last_speed_cmd_rad_s

    def cycle(self, now_s: float, frames: Sequence[can.Message]) -> list[can.Message]:
        """One control cycle at ``now_s`` with the frames received since the last one (oldest
        first). Returns the command frames, plus the status frame on status cycles."""
        self._updated = False
        try:
            return self._cycle(now_s, frames)
        except Exception:  # never raise out of a cycle: SAFE, counted, zero speed
            self.internal_faults += 1
            return self._fail_safe(now_s)

    def shutdown(self, now_s: float) -> list[can.Message]:
        """Final frames on a clean stop: SAFE, zero speed, and a status frame."""
        commands = [c.force_safe(after_update=False) for c in self.corners]
        self.stepped = False
        try:
            out = [*self.writer.commands(now_s, commands), *self._status(now_s)]
        except Exception:
            self.internal_faults += 1
            return []
        self.own.sent(out)
        return out

    def _fail_safe(self, now_s: float) -> list[can.Message]:
        commands = [c.force_safe(after_update=self._updated) for c in self.corners]
        self.stepped = False
        self._cycle_index += 1
        try:
            out = self.writer.commands(now_s if math.isfinite(now_s) else 0.0, commands)
        except Exception:
            return []
        self.own.sent(out)
        return out

    def _cycle(self, now_s: float, frames: Sequence[can.Message]) -> list[can.Message]:
        own = self.own
        own.cycle_masquerade = False
        ingest = self.reader.ingest
        for msg in frames:
            ingest(msg, now_s)
        clock_ok = now_s > self._last_now_s and now_s < math.inf
        if not clock_ok:
            self.clock_faults += 1
        if now_s - self._last_now_s > self._stall_s:   # the ECU itself did not run for a timeout
            if self._last_now_s > -math.inf:
                self._stalled = True
                self.own_stalls += 1
                self._window_stall = True
        elif self._stalled and frames and frames[-1].timestamp >= now_s - self._stall_s:
            self._stalled = False   # the backlog is consumed: staleness from now on is the inputs' own
        self.validity.own_stall = self._stalled
        if math.isfinite(now_s):
            self._last_now_s = now_s
        inputs = self.reader.read(now_s)
        self.last_inputs = inputs
        if own.cycle_masquerade:
            self.masquerade_cycles += 1
            clock_ok = False
        allowed = self.supervisor.allowed([clock_ok and i.valid for i in inputs])
        commands = []
        stepped = False
        for k, corner in enumerate(self.corners):   # inputs and allowed: one entry per corner, in order
            was_active = corner.machine.state is State.ACTIVE
            commands.append(corner.update(inputs[k], allowed[k]))
            if corner.stepped:
                stepped = True
            elif was_active and corner.machine.state is not State.ACTIVE:
                self._note_left_active(inputs[k], allowed[k], clock_ok, corner.machine.state is State.SAFE)
        self._updated = True
        self.stepped = stepped
        self.newest_input_timestamp_s = self.reader.newest_timestamp_s()
        out = self.writer.commands(now_s, commands)
        if self._cycle_index % self.status_period_cycles == 0:
            out.extend(self._status(now_s))
        self._cycle_index += 1
        if own.echoed:
            own.sent(out)
        return out

    def _note_left_active(self, inputs: CornerInputs, allowed: bool, clock_ok: bool, hard: bool) -> None:
        """Why a corner left ACTIVE in this cycle (the run summary's ``left_active_causes``; a change
        with none is counted in ``left_active_unexplained``)."""
        causes = self.left_active_causes
        n = 0
        for s in self.validity.inputs:
            if not s.valid:
                cause = ("own_stall" if self.validity.own_stall else "timeout") if s.timed_out else (
                    "latched" if s.latched else "degrade_rule")
                key = f"{cause}:{s.name}"
                causes[key] = causes.get(key, 0) + 1
                n += 1
        for cause, on in (("drive_fault", inputs.drive_fault), ("masquerade", self.own.cycle_masquerade),
                          ("clock", not clock_ok and not self.own.cycle_masquerade),
                          ("fault_domain", inputs.valid and not allowed),
                          ("hard_fault", hard)):   # ACTIVE -> SAFE directly: the law failed (corner.py)
            if on:
                causes[cause] = causes.get(cause, 0) + 1
                n += 1
        if n == 0:
            self.left_active_unexplained += 1

    def _status(self, now_s: float) -> list[can.Message]:
        """The status frame(s); the ECU-level cause flags of the window are cleared."""
        clamped = any(c.clamped_in_window for c in self.corners)
        out = self.writer.status(now_s, self.state, clamped, masquerade=self.own.window_masquerade,
                                 own_stall=self._window_stall)
        for c in self.corners:
            c.clamped_in_window = False
        self.own.window_masquerade = False
        self._window_stall = False
        return out

    def summary(self) -> dict[str, Any]:
        """Counters of the run so far (the daemon's run summary JSON); per corner under ``corners``."""
        first = self.corners[0]
        m = first.machine
        corners = {c.name: {"state": c.state.name, "cycles_in_state": {s.name: c.machine.cycles_in_state[s]
                                                                        for s in State},
                            "transitions": c.machine.transitions, "hard_faults": c.machine.hard_faults,
                            "control_faults": c.control_faults, "cmd_clamped": c.cmd_clamped,
                            "held_by_supervisor_cycles": held,
                            "speed_limit_radps": c.speed_limit_rad_s}
                   for c, held in zip(self.corners, self.supervisor.held_cycles, strict=True)}
        return {
            "state": self.state.name,
            "cycles": self._cycle_index,
            "cycles_in_state": {s.name: m.cycles_in_state[s] for s in State},
            "transitions": m.transitions,
            "hard_faults": m.hard_faults,
            "control_faults": sum(c.control_faults for c in self.corners),
            "internal_faults": self.internal_faults,
            "clock_faults": self.clock_faults,
            "drive_fault_cycles": self.reader.drive_fault_cycles,
            "cmd_clamped": sum(c.cmd_clamped for c in self.corners),
            "cmd_slewed": sum(c.cmd_slewed for c in self.corners),
            "slew_step_radps": self.slew_step_rad_s,
            "own_stalls": self.own_stalls,
            "masquerade_cycles": self.masquerade_cycles,
            "left_active_causes": dict(self.left_active_causes),
            "left_active_unexplained": self.left_active_unexplained,
            "commands": self.writer.commands_built,
            "status_frames": self.writer.status_built,
            "speed_limit_radps": first.speed_limit_rad_s,
            "exo_angle_rad": self.exo_angle_rad,
            "corners": corners,
            **self.validity.counts(),
        }


def _max_accel(command: CommandConfig, source: str) -> float:
    path = command.actuator if command.actuator is not None else DEFAULT_ACTUATOR_PATH
    try:
        return load_max_sl_accel_rad_s2(path, command.slew_limit_set)
    except ConfigError as exc:
        raise ConfigError(source, "ecu.command.slew_limit_set", str(exc)) from None


WIRE_GRID_TOL = 1e-9  # a limit that is already a whole number of wire steps stays as it is


def wire_speed_limit(codec: Codec, frame: str, signal: str, max_speed_rad_s: float) -> float:
    """The largest wire value not above the actuator limit nor outside the signal's range."""
    lo, hi = codec.frames[frame].ranges[signal]
    scale = codec.database.get_message_by_name(frame).get_signal_by_name(signal).scale
    limit = math.floor(min(max_speed_rad_s, hi, -lo) / scale + WIRE_GRID_TOL) * scale
    if limit <= 0:
        raise DbcError(f"{codec.source}: {frame}.{signal} range [{lo}, {hi}] does not contain 0")
    return limit


def _checked_exo(codec: Codec, frame: str, signal: str, exo_deg: float, exo_rad: float, source: str) -> float:
    lo, hi = codec.frames[frame].ranges[signal]
    if not lo <= exo_rad <= hi:   # also refuses NaN
        raise ConfigError(source, "ecu.command.exo_angle_deg",
                          f"{exo_deg} deg is outside the DBC range of {frame}.{signal} [{lo}, {hi}] rad")
    return exo_rad


def status_period_cycles(codec: Codec, network: Network, rate_hz: float) -> int:
    """Cycles between status frames: the status frame's GenMsgCycleTime at ``rate_hz``."""
    cycle_s = codec.frames[network.status.frame].cycle_time_s
    if not cycle_s:
        raise DbcError(f"{codec.source}: {network.status.frame} has no GenMsgCycleTime")
    n = round(cycle_s * rate_hz)
    if n < 1 or not math.isclose(n / rate_hz, cycle_s, rel_tol=1e-9):
        raise DbcError(f"{codec.source}: {network.status.frame} cycle time {cycle_s} s is not a whole number of "
                       f"control periods at {rate_hz:g} Hz")
    return n


def check_ecu_wiring(config: EcuConfig, codec: Codec, network: Network, source: str) -> None:
    """The config's inputs must be exactly the contract's input frames, and the state value
    tables of the command and status frames must be the ECU's states: checked before
    anything slow (the control law) is loaded."""
    needed = network.input_frames
    for name in config.inputs:
        if name not in needed:
            raise ConfigError(source, f"ecu.inputs.{name}",
                              f"not an input frame of {network.source} (inputs: {', '.join(needed)})")
    for name in needed:
        if name not in config.inputs:
            raise ConfigError(source, f"ecu.inputs.{name}", f"missing (an input frame of {network.source})")
    expected = {s.value: s.name for s in State}
    refs = [c.command["mode"] for c in network.corners] + [network.status.state]
    for ref in refs:
        if codec.choices(ref.frame, ref.signal) != expected:
            raise DbcError(f"{codec.source}: {ref} value table must be {expected}")
