"""The SL drive's command side: command frames in, the speed the drive follows per plant step.

One job: the drive node's receiver (paper §3.4's SL drive as a bus node). A received command
frame (the corner's ``command`` roles of ``dbc.contract``) is used only if it decodes cleanly
(E2E profile 2 CRC, DLC, range) and passes the alive-counter check (``dbc.e2e``: the first frame,
and the first after a watchdog trip, is used; a repeated counter is rejected; a jump beyond
``max_delta_counter`` is rejected and resynchronises). It acts from the first plant step at or
after its bus timestamp, k = ceil(t_c / dt), so the actuator sees the latency the command
really had; one that arrives after that step was integrated acts from the next and is counted
``late``. The command is held (ZOH) until the next one. The drive follows the speed command in
the modes of ``follow_modes`` and holds (zero speed) otherwise. Watchdog: no valid command for
``watchdog_timeout_s`` (from the last valid frame's timestamp) -> zero speed, the SAVGS
fail-safe (paper §1: the SL holds its angle); until the first valid command the drive holds too.

Authenticated commands (a network with SecOC, ``dbc.secoc``): a command frame whose MAC does not
match, or whose freshness is not newer than the last accepted one, is rejected before anything else
looks at it (``auth``, ``freshness``): a forged or replayed command never acts and does not use up
the command's rate budget.

Spoofed commands: a second sender of the command frame with a valid CRC and its own counter
passes E2E on its own. The drive therefore also checks the command frame's rate
(``dbc.e2e.FrameRateCheck``: one per GenMsgCycleTime, a burst of ``rate_burst_frames``) and
treats the commands due at one plant step as one cycle: if any of them fails its counter or rate
check, none of them acts, the drive holds (zero speed) and follows again only after
``recover_commands`` consecutive clean commands (``fault_holds`` counts the faulty steps).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence

import can

from common.config import ConfigError, bounded
from dbc.codec import Codec
from dbc.contract import CornerWiring, SignalRef
from dbc.e2e import COUNTER_MODULO, AliveCounterCheck, CounterVerdict, FrameRateCheck
from dbc.secoc import AuthVerdict, SecOc, auth_check

GRID_TOL_STEPS = 1e-6  # float slack, in plant steps, when an instant is mapped onto the step grid
REJECT_REASONS = ("error", "crc", "auth", "freshness", "range", "counter_repeated", "counter_sequence", "rate")


@dataclasses.dataclass(frozen=True)
class DriveCommandParams:
    """The drive's command interface: watchdog, E2E counter tolerance, modes it follows."""

    watchdog_timeout_s: float = bounded(gt=0.0, unit="s")
    max_delta_counter: int = bounded(ge=1, lt=COUNTER_MODULO)
    follow_modes: tuple[str, ...]
    rate_burst_frames: float = bounded(ge=1, unit="frames")    # FrameRateCheck bucket of the command frame
    recover_commands: int = bounded(ge=1)                      # clean commands before following again


@dataclasses.dataclass
class _Pending:
    step: int
    time_s: float
    counter: int
    mode: int
    speed_rad_s: float
    rate_ok: bool = True


class DriveLink:
    """Command reception, counter check and watchdog of one corner's drive (module docstring)."""

    def __init__(self, codec: Codec, wiring: CornerWiring, params: DriveCommandParams, dt_s: float,
                 secoc: SecOc | None = None) -> None:
        self.codec = codec
        self.params = params
        self.dt_s = dt_s
        self._mode_ref = wiring.command["mode"]
        self._speed_ref = wiring.command["sl_speed_cmd_rad_s"]
        self._follow = _mode_codes(codec, self._mode_ref, params.follow_modes)
        spec = codec.frame(self._mode_ref.frame)
        self._alive = AliveCounterCheck(params.max_delta_counter, spec.e2e.counter_modulo)
        if not spec.cycle_time_s:
            raise ConfigError(codec.source, f"{spec.name}.GenMsgCycleTime", "missing: the drive's rate check needs it")
        self._rate = FrameRateCheck(spec.cycle_time_s, params.rate_burst_frames)
        self.auth = auth_check(secoc, spec.frame_id)
        self._clean_streak = params.recover_commands
        self.fault_holds = 0
        self._pending: list[_Pending] = []
        self.omega_cmd_rad_s = 0.0
        self.live = False
        self.watchdog_step = 0
        self.log: list[tuple[int, float, int, int, float, float]] = []   # step, t, counter, mode, cmd, applied
        self.trips: list[int] = []
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)
        self.ignored_frames = 0
        self.late_commands = 0
        self.received_commands = 0

    def receive(self, received: Iterable[can.Message]) -> None:
        """Queue the usable command frames among ``received`` (timestamps in virtual time)."""
        batch: list[_Pending] = []
        for msg in received:
            decoded = self.codec.decode(msg)
            if decoded.name != self._mode_ref.frame:
                self.ignored_frames += 1
                continue
            self.received_commands += 1
            t_c = float(msg.timestamp)
            if decoded.error is None and decoded.crc_ok and self.auth is not None:
                verdict = self.auth.check(msg.data, t_c)
                if verdict is not AuthVerdict.OK:
                    self.rejected["auth" if verdict is AuthVerdict.MAC_FAIL else "freshness"] += 1
                    continue
            if not decoded.usable:
                reason = "error" if decoded.error else ("crc" if not decoded.crc_ok else "range")
                self.rejected[reason] += 1
                continue
            step = math.ceil(t_c / self.dt_s - GRID_TOL_STEPS)
            sig = decoded.signals
            batch.append(_Pending(step, t_c, int(decoded.counter), int(sig[self._mode_ref.signal]),
                                  float(sig[self._speed_ref.signal]), self._rate.take(t_c)))
        if batch:
            self._pending.extend(batch)
            self._pending.sort(key=lambda p: (p.step, p.time_s))  # stable: arrival order among equals

    def prepare(self, k: int) -> None:
        """Apply the commands due at plant step ``k`` (none if any of them is faulty), then the watchdog."""
        due = []
        fault = False
        while self._pending and self._pending[0].step <= k:
            cmd = self._pending.pop(0)
            if cmd.step < k:
                self.late_commands += 1
            if not cmd.rate_ok:
                self.rejected["rate"] += 1
                fault = True
            elif not self._counter_ok(cmd.counter):
                fault = True
            else:
                due.append(cmd)
        if fault:
            self.fault_holds += 1
            self._clean_streak = 0
            self.omega_cmd_rad_s = 0.0
            due = []
        for cmd in due:
            self._clean_streak += 1
            if self._clean_streak < self.params.recover_commands:
                continue
            self.omega_cmd_rad_s = cmd.speed_rad_s if cmd.mode in self._follow else 0.0
            self.live = True
            self.watchdog_step = math.ceil((cmd.time_s + self.params.watchdog_timeout_s) / self.dt_s
                                           - GRID_TOL_STEPS)
            self.log.append((k, cmd.time_s, cmd.counter, cmd.mode, cmd.speed_rad_s, self.omega_cmd_rad_s))
        if self.live and k >= self.watchdog_step:
            self.omega_cmd_rad_s = 0.0
            self.live = False
            self._alive.reset()
            self.trips.append(k)

    def next_event_step(self, k: int, k_end: int) -> int:
        """The first step after ``k`` (at most ``k_end``) where the followed speed may change."""
        nxt = k_end
        if self._pending:
            nxt = min(nxt, max(self._pending[0].step, k + 1))
        if self.live:
            nxt = min(nxt, max(self.watchdog_step, k + 1))
        return nxt

    def counts(self) -> dict[str, object]:
        return {"received": self.received_commands, "applied": len(self.log), "late": self.late_commands,
                "rejected": dict(self.rejected), "ignored_frames": self.ignored_frames,
                "watchdog_trips": len(self.trips), "fault_holds": self.fault_holds}

    def _counter_ok(self, counter: int) -> bool:
        verdict = self._alive.check(counter)
        if verdict is CounterVerdict.REPEATED:
            self.rejected["counter_repeated"] += 1
            return False
        if verdict is CounterVerdict.WRONG_SEQUENCE:
            self.rejected["counter_sequence"] += 1
            return False
        return True


def _mode_codes(codec: Codec, mode: SignalRef, names: Sequence[str]) -> frozenset[int]:
    choices = {v: k for k, v in codec.choices(mode.frame, mode.signal).items()}
    unknown = [n for n in names if n not in choices]
    if unknown:
        raise ConfigError("sim", "drive.follow_modes", f"unknown mode {unknown[0]!r} (DBC {mode}: "
                          f"{', '.join(choices)})")
    return frozenset(choices[n] for n in names)
