"""Where the daemon's cycles are in a recorded log, and (for a daemon-recorded log) what each drained.

One job: rebuild the cycle plan (``CyclePlan``: one ``CycleSlot`` per daemon cycle, the shutdown
frame apart).

From a bus recording (``plan_cycles``): every SAVGS_CMD in the log was produced by one daemon
cycle, so the commands place the cycles; cycle k runs at ``now_k = t_cmd(k) - cycle_latency_s``
[s] (just before its command; 0 for SIL, whose commands carry their cycle's instant). A command
lost by the recorder shows as a gap in SAVGS_CMD's E2E alive counter; each lost one is still a
cycle (its instant interpolated between its neighbours, nothing to compare). A log without
commands gets cycles at the nominal rate and nothing is compared. The daemon's shutdown frame
(a command plus a status frame off the status phase) is replayed with ``EcuCore.shutdown``, not
as a cycle. Which frames each cycle drained is not in such a log: ``savgs.replay.harness`` (the
default rule) and ``savgs.replay.inference`` (the evidence search) decide it.

From a consumption-order log (``plan_consumption``; ``savgs daemon --record``, metadata
``consumption_order``): the daemon wrote, per cycle, every frame it drained (received,
``is_rx``) and then the frames it produced (``is_rx`` False, stamped with the cycle's
``now_s``). The cycles are the produced SAVGS_CMD frames, cycle k drains exactly the received
frames logged between command k-1 and command k (its own echoed frames included, on buses that
echo them: they counted towards the daemon's drain too) and runs at ``now_k = t_cmd(k)``; nothing
is inferred. The last produced command is the shutdown frame when the metadata says
``final_shutdown``.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass

from dbc.e2e import lost_between
from savgs.replay.contract import CMD_FRAME, STATUS_FRAME
from savgs.replay.log import RecordedLog, ReplayError


@dataclass(frozen=True)
class Decision:
    """How one cycle is replayed: how many of the pending frames it drains, and its instant [s]."""

    n_frames: int
    now_s: float


@dataclass(frozen=True)
class CycleSlot:
    """One daemon cycle rebuilt from the log."""

    t_cmd_s: float                  # recorded command's timestamp (interpolated if lost)
    cmd_index: int | None           # index in the log of the recorded SAVGS_CMD (None: lost by the recorder)
    status_index: int | None        # index of the SAVGS_STATUS recorded right after it, if any
    prev_t_cmd_s: float             # the previous cycle's command time (-inf for the first)


@dataclass(frozen=True)
class CyclePlan:
    slots: tuple[CycleSlot, ...]
    shutdown: CycleSlot | None      # the daemon's final frames on stop (EcuCore.shutdown)
    lost_commands: int
    nominal: bool                   # no recorded commands: cycles at the nominal rate, nothing compared


def plan_cycles(log: RecordedLog, rate_hz: float, status_period_cycles: int) -> CyclePlan:
    """The daemon's cycles from the recorded commands (module docstring)."""
    cmd_idx: list[int] = []
    status_after: dict[int, int] = {}       # command index -> the first status frame before the next command
    for i, n in enumerate(log.names):
        if n == CMD_FRAME:
            cmd_idx.append(i)
        elif n == STATUS_FRAME and cmd_idx and cmd_idx[-1] not in status_after:
            status_after[cmd_idx[-1]] = i
    if not cmd_idx:
        period = 1.0 / rate_hz
        n = math.floor(log.duration_s / period) + 1
        t0 = log.start_s + period
        slots = tuple(CycleSlot(t0 + k * period, None, None, t0 + (k - 1) * period if k else -math.inf)
                      for k in range(n))
        return CyclePlan(slots, None, 0, True)
    times: list[tuple[float, int | None]] = []
    lost_total = 0
    prev_counter = None
    for i in cmd_idx:
        counter = log.counter(i)
        t = log.arrival_s[i]
        if prev_counter is not None and counter is not None:
            lost = lost_between(prev_counter, counter, log.modulo(CMD_FRAME))
            if lost:
                t_prev = times[-1][0]
                times.extend((t_prev + (t - t_prev) * (j + 1) / (lost + 1), None) for j in range(lost))
                lost_total += lost
        prev_counter = counter if counter is not None else prev_counter
        times.append((t, i))
    slots = []
    prev = -math.inf
    for t, i in times:
        slots.append(CycleSlot(t, i, status_after.get(i) if i is not None else None, prev))
        prev = t
    shutdown = _split_shutdown(slots, status_period_cycles)
    return CyclePlan(tuple(slots), shutdown, lost_total, False)


def _split_shutdown(slots: list[CycleSlot], status_period_cycles: int) -> CycleSlot | None:
    """Pop and return the daemon's shutdown frame if the last slot's status frame is off the
    status phase of the others (None: the last slot is an ordinary cycle)."""
    phases = Counter(k % status_period_cycles for k, s in enumerate(slots) if s.status_index is not None)
    if phases and len(slots) > 1:
        phase = phases.most_common(1)[0][0]
        last_k = len(slots) - 1
        if slots[-1].status_index is not None and last_k % status_period_cycles != phase:
            return slots.pop()
    return None


@dataclass(frozen=True)
class ConsumptionPlan:
    """The cycles of a consumption-order log and what each drained (module docstring)."""

    plan: CyclePlan
    schedule: tuple[Decision, ...]   # per cycle: received frames drained, and now_s = the command's timestamp
    rx_indices: tuple[int, ...]      # log indices of the received (drained) frames, in order


def plan_consumption(log: RecordedLog, status_period_cycles: int,
                     final_shutdown: bool | None = None) -> ConsumptionPlan:
    """Cycles, drains and instants straight from a daemon-recorded log. ``final_shutdown``:
    the last produced command is the shutdown frame (True), is a cycle (False), or guess
    from the status phase (None)."""
    slots: list[CycleSlot] = []
    counts: list[int] = []
    rx: list[int] = []
    pending = 0
    prev = -math.inf
    for i, (msg, name) in enumerate(zip(log.messages, log.names, strict=True)):
        if msg.is_rx:
            rx.append(i)
            pending += 1
        elif name == CMD_FRAME:
            slots.append(CycleSlot(msg.timestamp, i, None, prev))
            counts.append(pending)
            prev, pending = msg.timestamp, 0
        elif name == STATUS_FRAME and slots and slots[-1].status_index is None:
            slots[-1] = dataclasses.replace(slots[-1], status_index=i)
    if not slots:
        raise ReplayError(f"{log.path}: not a consumption-order log: no {CMD_FRAME} frame recorded as sent "
                          f"(T/Tx) among its {len(log.messages)} frames")
    if final_shutdown is None:
        shutdown = _split_shutdown(slots, status_period_cycles)
    else:
        shutdown = slots.pop() if final_shutdown and len(slots) > 1 else None
    schedule = tuple(Decision(n, slot.t_cmd_s) for n, slot in zip(counts, slots, strict=False))
    return ConsumptionPlan(CyclePlan(tuple(slots), shutdown, 0, False), schedule, tuple(rx))
