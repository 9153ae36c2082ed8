"""The RT loop's side of the diagnostics: publish the ECU's state, apply the server's commands.

One job: ``LoopLink.tick`` is called once at the end of every cycle (a cycle boundary: the
cycle's frames are sent). Every ``publish_period_cycles`` it writes the snapshot (handoff.py)
from the counters the core keeps anyway, and applies a pending command (calibration set or
re-initialisation) before the next cycle. It never waits, takes no lock, and keeps no
container that grows: the only objects it makes are the transient numbers of the arithmetic,
and a ``StateConfig`` when a calibration arrives.
"""

from __future__ import annotations

import math

from daemon.diagnostics import calibration
from daemon.diagnostics.calibration import CalibrationSet
from daemon.diagnostics.handoff import CommandKind, SharedRegion
from daemon.ecu import EcuCore
from daemon.state import State
from daemon.timing import CycleTiming


class LoopLink:
    """Loop side of the shared region (module docstring)."""

    __slots__ = ("_applied", "_cmd_d", "_cmd_q", "_core", "_corners", "_d", "_inputs", "_left", "_period", "_q",
                 "_timing", "applied_commands", "faults", "on_calibration", "publishes")

    def __init__(self, region: SharedRegion, core: EcuCore, timing: CycleTiming, publish_period_cycles: int) -> None:
        self._q, self._d = region.snap_q, region.snap_d
        self._cmd_q, self._cmd_d = region.cmd_q, region.cmd_d
        self._core, self._timing = core, timing
        lay = region.layout
        self._corners = tuple((lay.corner_base(k), c) for k, c in enumerate(core.corners))
        self._inputs = tuple((lay.input_base(i), s) for i, s in enumerate(core.validity.inputs))
        self._period = publish_period_cycles
        self._left = 1                       # publish after the first cycle
        self._applied = 0
        self.applied_commands = 0
        self.publishes = 0
        self.faults = 0
        self.on_calibration: CalibrationSet | None = None   # the last set applied (run summary)

    def tick(self) -> None:
        """Once per cycle, after the cycle's frames went out."""
        self._left -= 1
        if self._left:
            return
        self._left = self._period
        try:
            if self._cmd_q[0] != self._applied:
                self._apply()
            self.publish()
        except Exception:   # a diagnostics fault never reaches the control loop
            self.faults += 1

    def publish(self) -> None:
        q, d, core, timing = self._q, self._d, self._core, self._timing
        q[0] += 1                                         # odd: writing
        q[1] = timing.cycles
        q[2] = timing.overruns
        q[3] = core.internal_faults
        q[4] = core.clock_faults
        q[5] = self._applied
        q[6] = core.reader.drive_fault_cycles
        status = timing.status
        d[0] = status.wake_late_p99_us
        d[1] = status.wake_late_max_us
        d[2] = status.sensor_to_cmd_p99_us
        d[3] = core.exo_angle_rad * _DEG_PER_RAD
        inputs = core.last_inputs
        for k, (base, c) in enumerate(self._corners):
            m = c.machine
            q[base] = m.state
            q[base + 1] = m.cycles_in_state[_DEGRADED]
            q[base + 2] = m.cycles_in_state[_SAFE]
            q[base + 3] = 1 if k < len(inputs) and inputs[k].drive_fault else 0
            q[base + 4] = m.transitions
        for base, s in self._inputs:
            q[base] = s.valid
            q[base + 1] = s.timed_out
            q[base + 2] = s.latched
            q[base + 3] = s.frames_accepted
            q[base + 4] = s.timeout_events
            q[base + 5] = s.crc_faults
            q[base + 6] = s.counter_faults
            q[base + 7] = s.range_faults
            q[base + 8] = s.format_faults
            q[base + 9] = s.time_faults
        q[0] += 1                                         # even: complete
        self.publishes += 1

    def _apply(self) -> None:
        seq = self._cmd_q[0]
        kind = self._cmd_q[1]
        if kind == CommandKind.CALIBRATE:
            cal = CalibrationSet.from_values(tuple(self._cmd_d))
            calibration.apply(self._core, cal)
            self.on_calibration = cal
        elif kind == CommandKind.REINIT:
            for c in self._core.corners:
                c.machine.restart()
        self._applied = seq
        self.applied_commands += 1


_DEG_PER_RAD = 180.0 / math.pi
_DEGRADED = State.DEGRADED
_SAFE = State.SAFE
