"""The ECU state machine: INIT -> ACTIVE -> DEGRADED -> SAFE with debounced recovery.

One job: from "are all inputs valid this cycle?" (and a hard-fault request) decide, once
per cycle, a corner's state and what the cycle may do with its controller (DESIGN.md §5-§6).
The SAVGS fail-safe of the paper's introduction is "SL speed zero": in
every state but ACTIVE the command is exactly 0 rad/s and the controller is not stepped,
so stale or invalid data never reach it.

``ok`` = every input valid (validity.py), no drive fault, cycle clock increasing.
N = ``safe_after_cycles``, R = ``degraded_recover_cycles``, M = ``recover_debounce_cycles``,
I = ``init_debounce_cycles`` (start-up: nothing has failed yet, so it may be shorter than M).

| state    | this cycle                              | next     | controller / command          |
|----------|-----------------------------------------|----------|-------------------------------|
| INIT     | ok for I consecutive cycles             | ACTIVE   | reset, then step              |
| INIT     | otherwise                               | INIT     | not stepped, speed 0          |
| ACTIVE   | ok                                      | ACTIVE   | step                          |
| ACTIVE   | not ok                                  | DEGRADED | frozen (not stepped), speed 0 |
| DEGRADED | ok for R consecutive cycles             | ACTIVE   | resumed without reset, step   |
| DEGRADED | N-th cycle in DEGRADED and not recovered| SAFE     | frozen, speed 0               |
| DEGRADED | otherwise                               | DEGRADED | frozen, speed 0               |
| SAFE     | ok for M consecutive cycles             | ACTIVE   | reset, then step              |
| SAFE     | otherwise                               | SAFE     | not stepped, speed 0 (latched)|
| any      | hard fault (exception, bad command)     | SAFE     | speed 0                       |

The cycle that enters DEGRADED counts as its first cycle, so SAFE follows the first
invalid cycle after N - 1 more cycles. R < N is required (else DEGRADED could never
recover). SAFE is latched: it never returns to DEGRADED, only to ACTIVE through the full
debounce with a controller reset.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from common.config import bounded


class State(IntEnum):
    """ECU state; the values are the DBC value table of SAVGS_CMD.Mode / SAVGS_STATUS.State
    (the ECU core checks them against the DBC at start)."""

    INIT = 0
    ACTIVE = 1
    DEGRADED = 2
    SAFE = 3


class Action(IntEnum):
    """What the cycle may do with the controller."""

    ZERO = 0    # do not step; command exactly zero speed
    STEP = 1    # step the controller with the current inputs
    RESET = 2   # reset the controller from the current inputs, then step it


@dataclass(frozen=True)
class StateConfig:
    """``ecu.state`` section of config/daemon.yaml (cycle counts at the daemon rate)."""

    safe_after_cycles: int = bounded(ge=1)           # N
    degraded_recover_cycles: int = bounded(ge=1)     # R
    recover_debounce_cycles: int = bounded(ge=1)     # M
    init_debounce_cycles: int = bounded(ge=1)        # I

    def __post_init__(self) -> None:
        if self.degraded_recover_cycles >= self.safe_after_cycles:
            raise ValueError(f"degraded_recover_cycles {self.degraded_recover_cycles} must be < "
                             f"safe_after_cycles {self.safe_after_cycles}")


class StateMachine:
    """The table of the module docstring; ``update`` once per cycle."""

    __slots__ = ("_debounce", "_init_debounce", "_n_safe", "_r_recover", "cycles_in_state", "degraded_cycles",
                 "hard_faults", "ok_streak", "state", "transitions")

    def __init__(self, config: StateConfig) -> None:
        self._n_safe = config.safe_after_cycles
        self._r_recover = config.degraded_recover_cycles
        self._debounce = config.recover_debounce_cycles
        self._init_debounce = config.init_debounce_cycles
        self.state = State.INIT
        self.ok_streak = 0           # consecutive ok cycles (including this one)
        self.degraded_cycles = 0     # cycles spent in the current DEGRADED episode
        self.transitions = 0
        self.hard_faults = 0
        self.cycles_in_state = [0] * len(State)

    def update(self, ok: bool) -> Action:
        """Advance one cycle with the inputs' verdict; returns the controller action."""
        self.ok_streak = self.ok_streak + 1 if ok else 0
        state = self.state
        action = Action.ZERO
        if state is State.ACTIVE:
            if ok:
                action = Action.STEP
            else:
                self._enter(State.DEGRADED)
                self.degraded_cycles = 1
        elif state is State.DEGRADED:
            if self.ok_streak >= self._r_recover:
                self._enter(State.ACTIVE)
                action = Action.STEP
            else:
                self.degraded_cycles += 1
                if self.degraded_cycles >= self._n_safe:
                    self._enter(State.SAFE)
        elif self.ok_streak >= (self._init_debounce if state is State.INIT else self._debounce):  # INIT, SAFE
            self._enter(State.ACTIVE)
            action = Action.RESET
        self.cycles_in_state[self.state] += 1
        return action

    def configure(self, config: StateConfig) -> None:
        """New debounce counts (a calibration write, applied between two cycles): the streaks
        already counted carry on against the new limits."""
        self._n_safe = config.safe_after_cycles
        self._r_recover = config.degraded_recover_cycles
        self._debounce = config.recover_debounce_cycles
        self._init_debounce = config.init_debounce_cycles

    def restart(self) -> None:
        """Back to INIT, as at power-up (ECU re-initialisation, between two cycles): zero speed
        until ``init_debounce_cycles`` valid cycles, then a controller reset."""
        self.ok_streak = 0
        self.degraded_cycles = 0
        if self.state is not State.INIT:
            self._enter(State.INIT)

    def force_safe(self, after_update: bool = True) -> None:
        """Hard fault in this cycle: SAFE now, the debounce restarts. ``after_update``: this
        cycle's ``update`` already ran (its cycle is then re-accounted to SAFE)."""
        self.hard_faults += 1
        self.ok_streak = 0
        if after_update:
            self.cycles_in_state[self.state] -= 1
        self.cycles_in_state[State.SAFE] += 1
        if self.state is not State.SAFE:
            self._enter(State.SAFE)

    def _enter(self, state: State) -> None:
        self.state = state
        self.transitions += 1
