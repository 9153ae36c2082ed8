"""Lockstep replay: a recorded log's sensor frames back through the daemon's cycle code, compared.

One job: replay a ``RecordedLog`` through ``daemon.ecu.EcuCore`` on a virtual clock taken from the
log (cycles from ``savgs.replay.plan``, drains by the default rule of ``savgs.replay.harness`` or,
for a bus recording, corrected by ``savgs.replay.inference``; a daemon-recorded log replays exactly
as it drained), compare every replayed SAVGS_CMD and SAVGS_STATUS with the recorded one
(``Harness.rows``) and count the mismatches per signal (``LockstepResult``; DESIGN.md §8 keys
``frames``, ``commands_compared``, ``mismatches``, ``max_abs_diff``, ``realtime_factor``).

Limits: frames lost by the recorder but seen by the daemon (E2E counter gaps,
``savgs.replay.report.recorder_gaps``) cannot be replayed; a log that starts after the daemon
did cannot reproduce its controller state; more than 15 consecutive lost commands alias in the
4-bit counter.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from daemon.corner import ControlLaw
from daemon.ecu import EcuCore, status_period_cycles
from dbc.codec import Codec
from savgs.replay.contract import CMD_FRAME, STATUS_FRAME
from savgs.replay.harness import Harness, ReplaySetup
from savgs.replay.inference import DrainSearch
from savgs.replay.log import RecordedLog, ReplayError, gc_paused
from savgs.replay.plan import Decision, plan_consumption, plan_cycles

MAX_LISTED_MISMATCHES = 100      # mismatch rows kept in the result (all are counted)


@dataclass(frozen=True)
class Mismatch:
    """One signal out of tolerance: where (time from the log's first frame [s], file position, cycle)."""

    time_s: float          # from the log's first frame
    position: str          # "line 1234" / "frame 1234" of the recorded frame
    cycle: int
    frame: str
    signal: str
    recorded: float
    replayed: float
    unit: str

    @property
    def diff(self) -> float:
        return self.replayed - self.recorded

    def line(self) -> str:
        u = f" {self.unit}" if self.unit else ""
        return (f"{self.frame}.{self.signal} at t={self.time_s:.4f} s ({self.position}, cycle {self.cycle}): "
                f"recorded {self.recorded:.6g}{u}, replayed {self.replayed:.6g}{u}, change {self.diff:+.6g}{u}")

    def as_dict(self) -> dict[str, Any]:
        return {"time_s": self.time_s, "position": self.position, "cycle": self.cycle, "frame": self.frame,
                "signal": self.signal, "recorded": self.recorded, "replayed": self.replayed, "diff": self.diff,
                "unit": self.unit}



@dataclass
class LockstepResult:
    """The counts of one replay (DESIGN.md §8 keys and the per-signal detail)."""

    frames: int
    cycles: int
    commands_compared: int
    status_compared: int
    mismatches: int
    mismatched_cycles: int
    max_abs_diff: float
    mismatch_list: list[Mismatch]
    by_signal: dict[str, dict[str, Any]]
    resolved_cycles: int
    lost_commands: int
    wall_s: float
    duration_s: float
    ecu_summary: dict[str, Any]
    decisions: list[Decision] = field(repr=False)
    speeds_radps: list[float] = field(repr=False)
    modes: list[int] = field(repr=False)
    nominal_cycles: bool = False

    @property
    def realtime_factor(self) -> float:
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf


def _run(h: Harness, schedule: Sequence[Decision] | None,
         observe: Callable[[EcuCore], None] | None = None) -> LockstepResult:
    """The replay loop over ``h``'s plan; ``schedule``: drains given per cycle (no search)."""
    t_wall = time.perf_counter()
    plan, log, rx = h.plan, h.log, h.rx
    core = h.new_core()
    if observe is not None:
        observe(core)
    search = DrainSearch(h, core) if h.setup.resolve and schedule is None else None
    decisions: list[Decision] = []
    p = 0
    resolved = compared = status_compared = total = bad_cycles = 0
    max_abs = 0.0
    mismatches: list[Mismatch] = []
    by_signal: dict[str, dict[str, Any]] = {}
    speeds: list[float] = []
    modes: list[int] = []
    t0 = log.start_s

    def record(k: int, frame: str, index: int, rows: list[tuple[str, float, float]]) -> None:
        nonlocal total, max_abs
        t = log.arrival_s[index] - t0
        for sig, rec, rep in rows:
            total += 1
            d = abs(rep - rec) if math.isfinite(rep) else math.inf
            max_abs = max(max_abs, d)
            m = Mismatch(t, log.where(index), k, frame, sig, rec, rep, h.units.get((frame, sig), ""))
            if len(mismatches) < MAX_LISTED_MISMATCHES:
                mismatches.append(m)
            row = by_signal.setdefault(f"{frame}.{sig}", {"count": 0, "first": m, "largest": m})
            row["count"] += 1
            if d > abs(row["largest"].diff):
                row["largest"] = m

    n_scheduled = len(schedule) if schedule is not None else 0
    for k, slot in enumerate(plan.slots):
        decision = schedule[k] if k < n_scheduled else h.default(k, p)
        if search is not None:
            search.before_cycle(k, p, core)
        out = core.cycle(decision.now_s, rx[p:p + decision.n_frames])
        cmd_index = slot.cmd_index
        rows = h.rows(CMD_FRAME, out[0], cmd_index) if cmd_index is not None else []
        if search is not None:
            found = search.after_cycle(k, p, decision, decisions, cmd_index is not None, bool(rows))
            if found is not None:
                core, decision, out = found
                resolved += 1
                rows = []
        decisions.append(decision)
        p += decision.n_frames
        speeds.append(core.last_speed_cmd_radps)
        modes.append(int(core.state))
        cycle_bad = False
        if cmd_index is not None:
            compared += 1
            if rows:
                cycle_bad = True
                record(k, CMD_FRAME, cmd_index, rows)
        if slot.status_index is not None and len(out) > 1:
            status_compared += 1
            rows = h.rows(STATUS_FRAME, out[1], slot.status_index)
            if rows:
                cycle_bad = True
                record(k, STATUS_FRAME, slot.status_index, rows)
        bad_cycles += cycle_bad
    if plan.shutdown is not None:
        last_now = plan.shutdown.t_cmd_s - h.setup.cycle_latency_s
        out = core.shutdown(last_now)
        sd = plan.shutdown
        if sd.cmd_index is not None and out:
            compared += 1
            rows = h.rows(CMD_FRAME, out[0], sd.cmd_index)
            if rows:
                bad_cycles += 1
                record(len(plan.slots), CMD_FRAME, sd.cmd_index, rows)
    wall = time.perf_counter() - t_wall
    return LockstepResult(
        frames=len(log.messages), cycles=len(plan.slots), commands_compared=compared,
        status_compared=status_compared, mismatches=total, mismatched_cycles=bad_cycles, max_abs_diff=max_abs,
        mismatch_list=mismatches, by_signal=by_signal, resolved_cycles=resolved,
        lost_commands=plan.lost_commands, wall_s=wall, duration_s=log.duration_s, ecu_summary=core.summary(),
        decisions=decisions, speeds_radps=speeds, modes=modes, nominal_cycles=plan.nominal)


def lockstep(log: RecordedLog, codec: Codec, setup: ReplaySetup, make_law: Callable[[], ControlLaw],
             schedule: Sequence[Decision] | None = None, *, consumption_order: bool = False,
             final_shutdown: bool | None = None, observe: Callable[[EcuCore], None] | None = None) -> LockstepResult:
    """Replay ``log`` through a fresh ``EcuCore`` with the law ``make_law()`` builds (module docstring).
    ``schedule``: the drain decisions of an earlier replay of the same log (no search).
    ``consumption_order``: a daemon-recorded log; its own schedule is used (``plan_consumption``,
    ``final_shutdown`` passed on) and ``schedule`` is ignored. ``observe(core)``: sees the one core of
    such a replay before its first cycle (a bench's probe: no search, so no copies of it)."""
    if observe is not None and not consumption_order:
        raise ValueError("observe: only for a consumption-order replay (the drain search copies cores)")
    with gc_paused():
        if consumption_order:
            cp = plan_consumption(log, status_period_cycles(codec, setup.network, setup.rate_hz), final_shutdown)
            exact = dataclasses.replace(setup, resolve=False, cycle_latency_s=0.0)
            return _run(Harness(log, cp.plan, codec, exact, make_law, cp.rx_indices), cp.schedule, observe)
        plan = plan_cycles(log, setup.rate_hz, status_period_cycles(codec, setup.network, setup.rate_hz))
        if not plan.slots:
            raise ReplayError(f"{log.path}: no daemon cycle to replay")
        return _run(Harness(log, plan, codec, setup, make_law), schedule)
