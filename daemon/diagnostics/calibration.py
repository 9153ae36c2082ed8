"""Calibration a tester may write (WriteDataByIdentifier): the exogenous SL angle command
θ_SL^(e) (paper §2, eq. 23's reference angle) and the state machine's debounces
(daemon/state.py N, R, M, I).

One job: the calibration set as a value, its validation (the NRC a tester gets for a bad
value), its non-volatile copy (JSON, written atomically, read at start) and its application
to the ECU core between two cycles. The loop applies a whole set at once, so a cycle never
sees half of a write.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from common.atomic import write_text
from common.config import ConfigError
from daemon.diagnostics.config import CalibrationLimits
from daemon.ecu import EcuCore
from daemon.state import StateConfig

DEBOUNCE_FIELDS = ("safe_after_cycles", "degraded_recover_cycles", "recover_debounce_cycles", "init_debounce_cycles")


class CalibrationRejected(ValueError):
    """A value outside what may be written (UDS NRC 0x31 requestOutOfRange)."""


@dataclass(frozen=True)
class CalibrationSet:
    """Every calibration value; the order of ``values()`` is the command slots' (handoff.COMMAND_FLOATS)."""

    exo_angle_deg: float
    safe_after_cycles: int
    degraded_recover_cycles: int
    recover_debounce_cycles: int
    init_debounce_cycles: int

    def values(self) -> tuple[float, ...]:
        return tuple(float(getattr(self, f.name)) for f in fields(self))

    @classmethod
    def from_values(cls, values: tuple[float, ...]) -> CalibrationSet:
        exo, *debounces = values
        return cls(exo, *(int(v) for v in debounces))

    def state_config(self) -> StateConfig:
        return StateConfig(**{name: getattr(self, name) for name in DEBOUNCE_FIELDS})

    def with_value(self, name: str, value: float) -> CalibrationSet:
        return replace(self, **{name: value})


def from_ecu(exo_angle_deg: float, state: StateConfig) -> CalibrationSet:
    return CalibrationSet(exo_angle_deg, *(getattr(state, name) for name in DEBOUNCE_FIELDS))


def validate(cal: CalibrationSet, limits: CalibrationLimits, exo_range_deg: tuple[float, float]) -> None:
    """Raise ``CalibrationRejected`` (one line) unless every value may be applied:
    the angle inside the configured limits and the command signal's DBC range, each debounce
    in 1..``max_debounce_cycles``, and R < N (daemon/state.py)."""
    lo = max(limits.exo_angle_min_deg, exo_range_deg[0])
    hi = min(limits.exo_angle_max_deg, exo_range_deg[1])
    if not (math.isfinite(cal.exo_angle_deg) and lo <= cal.exo_angle_deg <= hi):
        raise CalibrationRejected(f"exo_angle_deg {cal.exo_angle_deg} outside [{lo:g}, {hi:g}] deg")
    for name in DEBOUNCE_FIELDS:
        value = getattr(cal, name)
        if not 1 <= value <= limits.max_debounce_cycles:
            raise CalibrationRejected(f"{name} {value} outside [1, {limits.max_debounce_cycles}] cycles")
    try:
        cal.state_config()
    except ValueError as exc:
        raise CalibrationRejected(str(exc)) from None


def load(path: str | Path, limits: CalibrationLimits, exo_range_deg: tuple[float, float]) -> CalibrationSet | None:
    """The persisted set, or None when there is none; a corrupt or invalid file is a
    ``ConfigError`` naming the file (the daemon then refuses to start rather than guess)."""
    p = Path(path)
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
        cal = CalibrationSet(float(data["exo_angle_deg"]), *(_int(data[name], name) for name in DEBOUNCE_FIELDS))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(str(p), "", f"unreadable calibration: {exc}") from None
    try:
        validate(cal, limits, exo_range_deg)
    except CalibrationRejected as exc:
        raise ConfigError(str(p), "", f"invalid calibration: {exc}") from None
    return cal


def _int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return value


def save(path: str | Path, cal: CalibrationSet) -> None:
    write_text(path, json.dumps(asdict(cal), indent=1) + "\n")


def apply(core: EcuCore, cal: CalibrationSet) -> None:
    """Put ``cal`` into the running core (call between two cycles)."""
    rad = math.radians(cal.exo_angle_deg)
    state = cal.state_config()
    core.exo_angle_rad = rad
    for corner in core.corners:
        corner.exo_angle_rad = rad
        corner.machine.configure(state)
