"""What a lockstep replay reports: the JSON object, the readable diff, and what the log itself says.

One job: turn a ``LockstepResult`` into ``savgs replay``'s output (``result_json``: DESIGN.md §8
keys first; ``diff_text``), and the figures beside it: the command RMS [rad/s] and % time per ECU
state recorded vs replayed (``recorded_metrics``, ``replay_metrics``), the frames the recorder
lost by E2E counter gaps (``recorder_gaps``) and the daemon-summary counters the replay does not
reproduce (``summary_differences``).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

from daemon.state import State
from dbc.codec import Codec
from dbc.e2e import lost_between
from savgs.replay.contract import BODY_ACC, CMD_FRAME, SHIPPED_NETWORK, STATUS_FRAME
from savgs.replay.lockstep import LockstepResult
from savgs.replay.log import RecordedLog

_CORNER = SHIPPED_NETWORK.corners[0]   # the recorded quarter car's signals, by role (dbc.contract)
SIG_SPEED = _CORNER.command["sl_speed_cmd_rad_s"].signal
SIG_MODE = _CORNER.command["mode"].signal
SIG_SPRUNG = _CORNER.inputs["sprung_acc_m_s2"].signal
PERCENT = 100.0


def mode_percent(modes: Sequence[int]) -> dict[str, float]:
    n = len(modes)
    c = Counter(modes)
    return {s.name: (PERCENT * c.get(int(s), 0) / n if n else 0.0) for s in State}


def rms(values: Sequence[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else 0.0


def recorded_metrics(log: RecordedLog, codec: Codec) -> dict[str, Any]:
    """What the log itself says: recorded command RMS, % time per mode, sprung-acc RMS seen by the sensor."""
    speeds, modes, acc = [], [], []
    for msg, name in zip(log.messages, log.names, strict=True):
        if name == CMD_FRAME:
            d = codec.decode(msg)
            if d.usable:
                speeds.append(d.signals[SIG_SPEED])
                modes.append(int(d.signals[SIG_MODE]))
        elif name == BODY_ACC:
            d = codec.decode(msg)
            if d.usable:
                acc.append(d.signals[SIG_SPRUNG])
    return {"command_rms_radps": rms(speeds), "command_peak_radps": max((abs(v) for v in speeds), default=0.0),
            "mode_percent": mode_percent(modes), "sprung_acc_rms_mps2": rms(acc)}


def replay_metrics(result: LockstepResult) -> dict[str, Any]:
    return {"command_rms_radps": rms(result.speeds_radps),
            "command_peak_radps": max((abs(v) for v in result.speeds_radps), default=0.0),
            "mode_percent": mode_percent(result.modes)}


def recorder_gaps(log: RecordedLog, consumption_order: bool = False) -> dict[str, Any]:
    """E2E alive-counter gaps per frame in the log: frames the recorder (or the bus) lost. A lost
    sensor frame the daemon did receive cannot be replayed; a lost command is rebuilt as a cycle.
    ``consumption_order`` (a daemon-recorded log): the daemon's own frames are counted as sent,
    the others as drained (its echoes are skipped), so a gap is a frame the daemon never got."""
    last: dict[str, int] = {}
    gaps: dict[str, int] = {}
    first: dict[str, float] = {}
    for i, (msg, name) in enumerate(zip(log.messages, log.names, strict=True)):
        if name is None or (consumption_order and msg.is_rx == (name in (CMD_FRAME, STATUS_FRAME))):
            continue
        counter = log.counter(i)
        if counter is None:
            continue
        prev = last.get(name)
        if prev is not None and (lost := lost_between(prev, counter, log.modulo(name))):
            gaps[name] = gaps.get(name, 0) + lost
            first.setdefault(name, msg.timestamp - log.start_s)
        last[name] = counter
    return {"lost_frames": dict(sorted(gaps.items())), "first_gap_time_s": dict(sorted(first.items()))}


def result_json(result: LockstepResult) -> dict[str, Any]:
    """DESIGN §8 keys first, then what the replay adds."""
    return {
        "frames": result.frames, "commands_compared": result.commands_compared, "mismatches": result.mismatches,
        "max_abs_diff": result.max_abs_diff, "realtime_factor": result.realtime_factor,
        "cycles": result.cycles, "status_compared": result.status_compared,
        "mismatched_cycles": result.mismatched_cycles, "resolved_cycles": result.resolved_cycles,
        "lost_commands": result.lost_commands, "nominal_cycles": result.nominal_cycles,
        "duration_s": result.duration_s, "wall_s": result.wall_s,
        "by_signal": {k: {"count": v["count"], "first": v["first"].as_dict(), "largest": v["largest"].as_dict()}
                      for k, v in result.by_signal.items()},
        "mismatch_list": [m.as_dict() for m in result.mismatch_list],
    }


def diff_text(result: LockstepResult, limit: int = 20) -> str:
    """The readable diff: per signal, first and largest change; then the first mismatches."""
    if not result.mismatches:
        return (f"replay matches: {result.commands_compared} commands and {result.status_compared} status frames "
                f"within tolerance ({result.resolved_cycles} cycles placed by evidence)")
    lines = [f"replay MISMATCH: {result.mismatches} signal mismatches in {result.mismatched_cycles} of "
             f"{result.cycles} cycles (max |change| {result.max_abs_diff:.6g})"]
    for key, row in result.by_signal.items():
        first, big = row["first"], row["largest"]
        unit = f" {big.unit}" if big.unit else ""
        lines.append(f"  {key}: {row['count']} mismatches, first at t={first.time_s:.4f} s ({first.position}), "
                     f"largest change {big.diff:+.6g}{unit} at t={big.time_s:.4f} s ({big.position})")
    lines.extend(f"  {m.line()}" for m in result.mismatch_list[:limit])
    return "\n".join(lines)


def summary_differences(replayed: Mapping[str, Any], recorded: Mapping[str, Any]) -> dict[str, Any]:
    """Counters of the daemon's own summary that the replay does not reproduce (the virtual-clock check)."""
    diffs: dict[str, Any] = {}
    for key in ("cycles_in_state", "transitions", "hard_faults", "cmd_clamped", "inputs"):
        if key in recorded and replayed.get(key) != recorded[key]:
            diffs[key] = {"daemon": recorded[key], "replay": replayed.get(key)}
    return diffs

