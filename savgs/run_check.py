"""What the ECU did in a scenario run, and whether the run's figure measures the control or the fail-safe.

One job: the ``drive`` and ``run_check`` keys of ``savgs simulate`` / ``savgs demo`` (SIL, HIL; MIL has no
ECU). ``drive_view`` counts, from the simulator's ground truth, the commands the drive applied while the
scenario ran per ECU state (the Mode signal of SAVGS_CMD, ``daemon.state.State``), the control cycles of
the scenario without a command and the drive's watchdog trips. ``check`` holds these, the daemon's
overruns per million cycles and the RT setup warnings of both processes against the limits of
config/run_check.yaml: a run in which the ECU spent cycles in DEGRADED/SAFE (zero speed), or stalled,
measures the fail-safe on a noisy machine rather than the control law (DESIGN.md §6), and says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.config import bounded, load_yaml
from common.paths import config_file
from common.units import PERCENT
from daemon.state import State

DEFAULT_RUN_CHECK_CONFIG = config_file("run_check.yaml")
PER_MILLION = 1e6
MEASURES_CONTROL = "control"
MEASURES_FAIL_SAFE = "fail-safe"


@dataclass(frozen=True)
class RunCheckLimits:
    """config/run_check.yaml: when a run is flagged (cycles of the scenario unless said otherwise)."""

    max_degraded_cycles: int = bounded(ge=0)
    max_safe_cycles: int = bounded(ge=0)
    max_init_cycles: int = bounded(ge=0)
    max_cycles_without_command_percent: float = bounded(ge=0.0, le=100.0, unit="%")
    max_watchdog_trips: int = bounded(ge=0)
    max_overruns_per_million: float = bounded(ge=0.0)   # of the whole daemon run


def load_run_check_limits(path: str | Path = DEFAULT_RUN_CHECK_CONFIG) -> RunCheckLimits:
    return load_yaml(RunCheckLimits, path)


def drive_view(cmd_mode: np.ndarray, watchdog_trips: int, duration_s: float, rate_hz: float) -> dict[str, Any]:
    """The ECU as the drive saw it during the scenario: ``control_cycles`` (duration × rate),
    ``commands_applied``, ``cycles_in_state`` (commands per ECU state), ``cycles_without_command``,
    ``watchdog_trips``. ``cmd_mode``: the Mode of every command the drive applied (ground truth)."""
    cycles = math.floor(duration_s * rate_hz + 1e-9)
    modes = np.asarray(cmd_mode, dtype=np.int64)
    counts = {s.name: int(np.count_nonzero(modes == s.value)) for s in State}
    return {"control_cycles": cycles, "commands_applied": int(modes.size), "cycles_in_state": counts,
            "cycles_without_command": max(0, cycles - int(modes.size)), "watchdog_trips": int(watchdog_trips)}


def rt_warnings(level_report: dict[str, Any]) -> list[str]:
    """The RT setup warnings of the run's processes (HIL), each prefixed with its process."""
    rt = level_report.get("rt") or {}
    return [f"{proc}: {w}" for proc in ("daemon", "sim") for w in (rt.get(proc) or {}).get("warnings", [])]


def check(level_report: dict[str, Any], limits: RunCheckLimits | None = None) -> dict[str, Any]:
    """``run_check`` of a run from its level keys (MIL has none: it measures the control): ``measures``
    (``control`` or ``fail-safe``), ``reasons`` (one sentence per limit exceeded) and ``rt_warnings``
    (which widen the timing but flag nothing by themselves)."""
    limits = limits or load_run_check_limits()
    reasons: list[str] = []
    drive = level_report.get("drive")
    if drive is not None:
        states = drive["cycles_in_state"]
        if states["SAFE"] > limits.max_safe_cycles:
            reasons.append(f"{states['SAFE']} SAFE cycles during the scenario (zero speed, latched: the car was "
                           f"the passive suspension; limit {limits.max_safe_cycles})")
        if states["DEGRADED"] > limits.max_degraded_cycles:
            reasons.append(f"{states['DEGRADED']} DEGRADED cycles during the scenario (zero speed, controller "
                           f"frozen; limit {limits.max_degraded_cycles})")
        if states["INIT"] > limits.max_init_cycles:
            reasons.append(f"{states['INIT']} INIT cycles during the scenario (the controller started late; "
                           f"limit {limits.max_init_cycles})")
        missing_pct = PERCENT * drive["cycles_without_command"] / drive["control_cycles"] if drive["control_cycles"] \
            else 0.0
        if missing_pct > limits.max_cycles_without_command_percent:
            reasons.append(f"{drive['cycles_without_command']} of {drive['control_cycles']} control cycles "
                           f"({missing_pct:.1f} %) without a command (the daemon stalled; limit "
                           f"{limits.max_cycles_without_command_percent:g} %)")
        if drive["watchdog_trips"] > limits.max_watchdog_trips:
            reasons.append(f"{drive['watchdog_trips']} drive watchdog trips (commands stopped; limit "
                           f"{limits.max_watchdog_trips})")
    timing = (level_report.get("timing") or {}).get("daemon")
    if timing and timing.get("cycles"):
        per_million = PER_MILLION * timing["overruns"] / timing["cycles"]
        if per_million > limits.max_overruns_per_million:
            reasons.append(f"daemon overran {timing['overruns']} of {timing['cycles']} cycles "
                           f"({per_million:.0f} per million; limit {limits.max_overruns_per_million:g})")
    return {"measures": MEASURES_FAIL_SAFE if reasons else MEASURES_CONTROL, "reasons": reasons,
            "rt_warnings": rt_warnings(level_report)}
