"""Update: one corner's state machine and control law for one cycle, pure and clock-free.

One job: from a corner's typed inputs (``daemon.inputs.CornerInputs``) and the cycle time,
run the state machine (``daemon.state``: INIT/ACTIVE/DEGRADED/SAFE with debounced recovery)
and, when it allows, the corner's control law (the firmware step, ``firmware_model.step``,
eq. 23-24), then clamp the SL speed command to the wire-representable actuator limit and limit
its change from the last command sent to ``slew_step_rad_s`` per cycle (the actuator's
acceleration limit, ``daemon.ecu``). The command is exactly 0 rad/s in every state but ACTIVE
(not slew-limited: the fail-safe acts at once). A non-finite command or an exception of the law
is a hard fault (SAFE); every clamp and every slew-limited cycle is counted.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

from daemon.inputs import CornerInputs
from daemon.state import Action, State, StateConfig, StateMachine
from firmware_model.step import ControlInputs


class ControlLaw(Protocol):
    """The firmware step as the ECU uses it (firmware_model.step.FirmwareController)."""

    @property
    def max_speed_rad_s(self) -> float: ...  # the actuator's SL speed limit the law clamps to

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None: ...

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float: ...  # SL speed command, rad/s


class CornerCommand(NamedTuple):
    """What the write side sends for one corner."""

    corner: str
    state: State
    sl_speed_cmd_rad_s: float       # 0 unless ACTIVE
    sl_angle_cmd_rad: float         # the exogenous SL angle θ_SL^(e)


class CornerController:
    """State machine + law + clamp of one corner (module docstring)."""

    def __init__(self, name: str, law: ControlLaw, state: StateConfig, *, speed_limit_rad_s: float,
                 exo_angle_rad: float, slew_step_rad_s: float = math.inf) -> None:
        self.name = name
        self.law = law
        self.machine = StateMachine(state)
        self.speed_limit_rad_s = speed_limit_rad_s
        self.slew_step_rad_s = slew_step_rad_s
        self.cmd_slewed = 0
        self.exo_angle_rad = exo_angle_rad
        self.stepped = False
        self.clamped_in_window = False
        self.cmd_clamped = 0
        self.control_faults = 0
        self.last_speed_cmd_rad_s = 0.0

    @property
    def state(self) -> State:
        return self.machine.state

    def update(self, inputs: CornerInputs, ok: bool) -> CornerCommand:
        """One cycle: ``ok`` is the corner's validity and the cycle's own health (clock)."""
        action = self.machine.update(ok and inputs.valid)
        self.stepped = False
        speed = 0.0
        if action is not Action.ZERO and inputs.values is not None:
            speed = self._run_law(inputs.values, action)
        return self.command(speed)

    def command(self, speed_rad_s: float) -> CornerCommand:
        state = self.machine.state
        speed = speed_rad_s if state is State.ACTIVE else 0.0
        self.last_speed_cmd_rad_s = speed
        return CornerCommand(self.name, state, speed, self.exo_angle_rad)

    def force_safe(self, after_update: bool = True) -> CornerCommand:
        self.machine.force_safe(after_update=after_update)
        self.stepped = False
        return self.command(0.0)

    def _run_law(self, values: ControlInputs, action: Action) -> float:
        try:
            if action is Action.RESET:
                self.law.reset(values, self.exo_angle_rad)
            raw = float(self.law.step(values, self.exo_angle_rad))
        except Exception:
            raw = math.nan
        if not math.isfinite(raw):
            self.control_faults += 1
            self.machine.force_safe()
            return 0.0
        self.stepped = True
        limit = self.speed_limit_rad_s
        if raw > limit or raw < -limit:
            self.cmd_clamped += 1
            self.clamped_in_window = True
            raw = limit if raw > 0 else -limit
        last = self.last_speed_cmd_rad_s
        step = self.slew_step_rad_s
        if raw > last + step:
            raw = last + step
            self.cmd_slewed += 1
        elif raw < last - step:
            raw = last - step
            self.cmd_slewed += 1
        return raw
