"""A recorded log as an ASAM MDF 4 measurement: its raw frames, the DBC and the ECU's internal signals.

One job: write ``OUT.mf4`` from a log the lockstep replay reproduces exactly (a daemon-side log,
``savgs daemon --record`` / ``savgs record --hil``, or a SIL recording): the log's frames as they
are (python-can's MF4 layout, the DBC embedded: ``dbc.mf4``) plus, as named channels with units,
what the daemon computed inside each cycle and never put on the wire, taken from the replay
(``savgs.replay.session.replay_lockstep``, the default drain rule only, no search) with the
control law observed through ``step_detail``:

- ``ECU`` group, one sample per cycle at its instant ``now_s``: ``ECU.State`` (INIT/ACTIVE/DEGRADED/
  SAFE as value names), ``ECU.SlSpeedCmd`` [rad/s] (the command after the wire-limit clamp),
  ``ECU.FramesDrained``, ``ECU.CycleInterval`` [s] (to the previous cycle), ``ECU.InputAge.<FRAME>``
  [s] (the cycle's instant minus the newest logged frame of that input at or before it).
- ``<corner>.Controller`` group, one sample per cycle the law stepped (ACTIVE): ``u`` [m/s] (the
  H-inf output, an equivalent linear speed), ``alpha`` [m/rad] (eq. 5 from measured travel and SL
  angle, clamped at alpha_min, §4.1), ``SlSpeedCmd`` [rad/s] (eq. 24: u / alpha within the firmware's
  limits), ``Clamped``, and the inputs as the law saw them (``SprungAcc``, ``UnsprungAcc`` [m/s^2],
  ``Deflection`` [m], ``SlAngle`` [rad]).
- The wire signals are not copied: asammdf (and other MDF tools) decode the raw frames with the
  embedded DBC when the file is opened (``SAVGS_STATUS.WakeLateP99_us`` [us], the fault flags, the
  sensors, the command).

A log the replay does not reproduce (any mismatch) is refused: its internal signals would not be the
daemon's. ``OUT.meta.json`` is the log's metadata with ``log``/``format`` updated, so
``savgs replay OUT.mf4`` replays the export as it replayed the log.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from daemon.corner import ControlLaw
from daemon.state import State
from dbc.codec import Codec
from dbc.logs import atomic_log, meta_path, read_meta, write_meta
from dbc.mf4 import Channel, Mf4LogWriter
from firmware_model.step import ControlInputs
from savgs.errors import UserError
from savgs.replay import ReplayError
from savgs.replay.contract import SENSOR_FRAMES, SHIPPED_NETWORK
from savgs.replay.lockstep import LockstepResult
from savgs.replay.log import RecordedLog, read_log
from savgs.replay.session import ReplayRequest, replay_lockstep

INPUT_UNITS = {"sprung_acc_m_s2": ("SprungAcc", "m/s^2", "sprung-mass acceleration z_s'' as the law read it, z down"),
               "unsprung_acc_m_s2": ("UnsprungAcc", "m/s^2", "wheel acceleration z_u'' as the law read it, z down"),
               "deflection_m": ("Deflection", "m", "LVDT suspension deflection (= z_H), extension positive"),
               "sl_angle_rad": ("SlAngle", "rad", "encoder SL angle theta_SL - theta_SL^(min)")}


@dataclass
class StepProbe:
    """Wraps a control law: every step goes through ``step_detail`` and is kept (inputs, u, alpha, command)."""

    rows: list[tuple[ControlInputs, float, float, float, bool]] = field(default_factory=list)

    def attach(self, law: ControlLaw) -> ControlLaw:
        if not callable(getattr(law, "step_detail", None)):
            raise UserError(f"the control law {type(law).__name__} has no step_detail(): its u and alpha "
                            "cannot be observed")
        return _Observed(law, self.rows)


class _Observed:
    """The law as the ECU uses it (``daemon.corner.ControlLaw``), its steps recorded."""

    def __init__(self, law: Any, rows: list) -> None:
        self._law, self._rows = law, rows
        self.max_speed_rad_s = law.max_speed_rad_s
        self.rate_hz = getattr(law, "rate_hz", None)

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None:
        self._law.reset(inputs, exo_angle_rad)

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
        out = self._law.step_detail(inputs, exo_angle_rad)
        self._rows.append((inputs, out.zlin_speed_cmd_m_s, out.alpha_m_per_rad, out.sl_speed_cmd_rad_s, out.clamped))
        return out.sl_speed_cmd_rad_s


def default_out(log_path: Path) -> Path:
    """``run.daemon.log`` -> ``run.daemon.mf4`` (an .mf4 log -> ``<stem>.export.mf4``)."""
    return log_path.with_name(log_path.stem + (".export.mf4" if log_path.suffix.lower() == ".mf4" else ".mf4"))


def _cycle_channels(result: LockstepResult, log: RecordedLog) -> list[Channel]:
    now = np.array([d.now_s for d in result.decisions])
    interval = np.concatenate(([math.nan], np.diff(now))) if len(now) else now
    states = {int(s): s.name for s in State}
    chans = [
        Channel("ECU.State", "", "ECU state machine state after the cycle (daemon/state.py)", now,
                np.array(result.modes, dtype=np.uint8), states),
        Channel("ECU.SlSpeedCmd", "rad/s", "SL speed command of the cycle after the wire-limit clamp (0 unless ACTIVE)",
                now, np.array(result.speeds_radps)),
        Channel("ECU.FramesDrained", "", "frames the cycle consumed", now,
                np.array([d.n_frames for d in result.decisions], dtype=np.uint16)),
        Channel("ECU.CycleInterval", "s", "time since the previous cycle's instant", now, interval),
    ]
    for frame in SENSOR_FRAMES:
        stamps = sorted(m.timestamp for m, n in zip(log.messages, log.names, strict=True) if n == frame)
        ages = [t - stamps[i - 1] if (i := bisect_right(stamps, t)) else math.nan for t in now]
        chans.append(Channel(f"ECU.InputAge.{frame}", "s",
                             f"cycle instant minus the newest logged {frame} frame at or before it", now,
                             np.array(ages)))
    return chans


def _controller_channels(result: LockstepResult, probe: StepProbe, corner: str) -> list[Channel]:
    stepped = [d.now_s for d, mode in zip(result.decisions, result.modes, strict=True) if mode == State.ACTIVE]
    if len(stepped) != len(probe.rows):
        raise UserError(f"the replay stepped the law {len(probe.rows)} times in {len(stepped)} ACTIVE cycles: "
                        "the steps cannot be placed in time")
    t = np.array(stepped)
    cols = list(zip(*probe.rows, strict=True)) if probe.rows else [(), (), (), (), ()]
    inputs, u, alpha, cmd, clamped = cols
    p = f"{corner}.Controller"
    chans = [
        Channel(f"{p}.u", "m/s", "H-inf controller output u: equivalent linear speed (eq. 24 numerator)", t,
                np.array(u, dtype=float)),
        Channel(f"{p}.alpha", "m/rad", "alpha (eq. 5) from measured travel and SL angle, clamped >= alpha_min (4.1)",
                t, np.array(alpha, dtype=float)),
        Channel(f"{p}.SlSpeedCmd", "rad/s", "u / alpha within the firmware's speed and angle limits (eq. 24)", t,
                np.array(cmd, dtype=float)),
        Channel(f"{p}.Clamped", "", "1: the firmware limited u / alpha", t, np.array(clamped, dtype=np.uint8)),
    ]
    for name, (short, unit, comment) in INPUT_UNITS.items():
        chans.append(Channel(f"{p}.{short}", unit, comment, t,
                             np.array([getattr(i, name) for i in inputs], dtype=float)))
    return chans


def export_mf4(req: ReplayRequest, out: Path, codec: Codec) -> dict[str, Any]:
    """Write ``out`` (atomically, with its metadata) from ``req.log``; the report object."""
    if out.suffix.lower() != ".mf4":
        raise UserError(f"{out}: the export is an ASAM MDF 4 file: its name must end in .mf4")
    req = replace(req, evidence=False)          # the default rule or the log's own order; nothing searched
    probe = StepProbe()
    try:
        report, result = replay_lockstep(req, codec, law_wrapper=probe.attach)
        log = read_log(req.log, codec)
    except ReplayError as exc:
        raise UserError(str(exc)) from None
    if result.mismatches:
        raise UserError(f"{req.log}: the replay does not reproduce the recorded commands ({result.mismatches} "
                        "mismatches): its internal signals would not be the daemon's (export a daemon-side log: "
                        "savgs daemon --record, savgs record --hil)")
    corner = SHIPPED_NETWORK.corners[0].name
    groups = [("ECU cycle: one sample per daemon cycle", _cycle_channels(result, log)),
              (f"{corner} controller step: one sample per cycle the law ran",
               _controller_channels(result, probe, corner))]
    meta = read_meta(req.log)
    with atomic_log(out) as tmp:
        writer = Mf4LogWriter(str(tmp), database=str(SHIPPED_NETWORK.dbc_path))
        try:
            for msg in log.messages:
                writer.on_message_received(msg)
            for comment, chans in groups:
                writer.add_channels(chans, comment)
        finally:
            writer.stop()
    meta_file = None
    if meta is not None:
        meta_file = write_meta(out, {**meta, "log": out.name, "format": "mf4", "exported_from": Path(req.log).name})
    elif meta_path(out).exists():
        meta_path(out).unlink()                  # a stale one would describe another log
    channels = [{"name": c.name, "unit": c.unit, "samples": len(c.samples)} for _, chans in groups for c in chans]
    return {"log": str(req.log), "out": str(out), "meta": str(meta_file) if meta_file else None,
            "frames": len(log.messages), "cycles": result.cycles, "controller_steps": len(probe.rows),
            "commands_compared": report["commands_compared"], "mismatches": result.mismatches,
            "consumption_order": report["consumption_order"], "channels": channels}
