"""What ``savgs record`` does, as library calls: a SIL run, a HIL run or a live bus recorded to a log.

One job: make the recording (``savgs.record`` writes the log atomically, format by suffix) and build
its ``<log>.meta.json`` object (``dbc.logs``): a SIL run (``record_sil``: every frame put
on the virtual bus, deterministic), a HIL run (``record_hil``: the bus recorded as it goes, the
daemon's consumption-order log kept beside it as ``<stem>.daemon.log``) or a live bus
(``record_live_bus``: until ``duration_s`` [s] or ``max_frames``). Each returns the report fields
``frames``, ``duration_s`` [s], ``realtime_factor`` (simulated / wall seconds) and ``meta``.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from daemon.main import load_daemon_config
from dbc.bus import BusSetupError, bus_kwargs, load_bus_config, open_bus
from dbc.codec import load_codec
from dbc.logs import RunFiles, atomic_log, build_meta, open_writer
from savgs.controller_source import obtain_controller
from savgs.errors import UserError
from savgs.hil import HilError, run_hil, work_directory
from savgs.paths import DEFAULT_ARTIFACT, DEFAULT_DBC
from savgs.record import (
    HIL_CYCLE_LATENCY_S,
    HIL_RECORD_NAME,
    SIL_CYCLE_LATENCY_S,
    convert_log,
    keep_daemon_log,
    record_bus,
)
from savgs.runners import ConfigPaths, RunRequest, load_controller, load_setup
from savgs.runners.level_hil import hil_request
from savgs.runners.level_sil import run_sil_pair


def run_files(configs: ConfigPaths, artifact: str | None) -> RunFiles:
    """The configuration a recording came from (hashed into its metadata)."""
    return RunFiles(daemon_config=str(configs.daemon), bus_config=str(configs.bus), sim_config=str(configs.sim),
                    dbc=str(DEFAULT_DBC), artifact=artifact, controller_config=str(configs.controller))


def frames_by_name(path: Path) -> dict[str, int]:
    """Frames of a log per DBC frame name ("other" for frames not of the contract)."""
    codec = load_codec()
    reader = can.LogReader(str(path))
    try:
        c = Counter(codec.decode(m).name or "other" for m in reader)
    finally:
        reader.stop()
    return dict(sorted(c.items()))


def record_sil(req: RunRequest, out: Path) -> dict[str, Any]:
    """The SIL run of ``req`` recorded into ``out``."""
    setup = load_setup(req)
    controller = load_controller(req, setup.corner)
    inputs = setup.inputs
    with atomic_log(out) as tmp:
        logger = open_writer(tmp, DEFAULT_DBC)
        try:
            sil = run_sil_pair(req, setup, controller, listener=logger)
        finally:
            logger.stop()
    result = sil.result
    frames = result.frames_to_ecu + result.frames_to_sim
    meta = build_meta(out, run_files(req.configs, str(req.controller or DEFAULT_ARTIFACT)), source="sil",
                      frames=frames, scenario=req.scenario, rate_hz=sil.daemon.rate_hz,
                      exo_angle_deg=inputs.theta_e_offset_deg, bus={"interface": "virtual", "channel": "savgs-sil"},
                      cycle_latency_s=SIL_CYCLE_LATENCY_S,
                      extra={"seed": req.seed, "duration_s": inputs.duration_s, "daemon_summary": result.ecu_summary})
    return {"frames": frames, "duration_s": inputs.duration_s,
            "realtime_factor": inputs.duration_s / result.wall_s if result.wall_s > 0 else None, "meta": meta}


def record_hil(req: RunRequest, out: Path) -> dict[str, Any]:
    """The HIL run of ``req`` (on ``req.bus``) recorded into ``out``, the daemon's own log beside it."""
    setup = load_setup(req)
    inputs = setup.inputs
    obtain_controller(req.controller, config_path=req.configs.controller, vehicle_path=req.configs.vehicle,
                      corner_name=req.corner)   # the default artifact is rebuilt if stale
    artifact_path = str(req.controller or DEFAULT_ARTIFACT)
    daemon_cfg = load_daemon_config(req.configs.daemon)
    try:
        with work_directory(None, prefix="savgs-record-") as work:
            t0 = time.monotonic()
            run = run_hil(hil_request(req, setup, work, record=True))
            wall = time.monotonic() - t0
            recorded = run.record_path or work / HIL_RECORD_NAME
            frames = convert_log(recorded, out)
            daemon_log = None
            if run.daemon_record_path is not None and run.daemon_record_path.is_file():
                daemon_log = keep_daemon_log(run.daemon_record_path, out)
            interface = "socketcan" if run.bus == "vcan0" else "udp_multicast"
            meta = build_meta(out, run_files(req.configs, artifact_path), source="hil", frames=frames,
                              scenario=req.scenario, rate_hz=daemon_cfg.rate_hz,
                              exo_angle_deg=inputs.theta_e_offset_deg,
                              bus={"interface": interface, "kind": run.bus}, cycle_latency_s=HIL_CYCLE_LATENCY_S,
                              extra={"seed": req.seed, "duration_s": inputs.duration_s,
                                     "daemon_summary": run.daemon_summary.get("ecu"),
                                     "daemon_timing": run.daemon_summary.get("timing")})
    except HilError as exc:
        raise UserError(str(exc)) from None
    return {"frames": frames, "duration_s": inputs.duration_s, "realtime_factor": inputs.duration_s / wall,
            "meta": meta, "daemon_log": str(daemon_log) if daemon_log else None}


def record_live_bus(out: Path, configs: ConfigPaths, *, interface: str | None, duration_s: float | None,
                    max_frames: int | None, scenario: str | None, artifact: Path | None,
                    on_ready: Callable[[], None] | None = None) -> dict[str, Any]:
    """The bus of ``configs.bus`` (``interface`` overrides its interface) recorded into ``out``."""
    if duration_s is None and max_frames is None:
        raise UserError("recording a bus needs --duration S or --frames N")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise UserError(f"--duration must be a finite number > 0, got {duration_s}")
    config = load_bus_config(configs.bus)
    try:
        kwargs = bus_kwargs(config, interface)
        bus = open_bus(config, interface)
    except BusSetupError as exc:
        raise UserError(str(exc)) from None
    t0 = time.monotonic()
    try:
        frames = record_bus(bus, out, duration_s=duration_s, max_frames=max_frames, on_ready=on_ready)
    finally:
        bus.shutdown()
    wall = time.monotonic() - t0
    meta = build_meta(out, run_files(configs, str(artifact) if artifact else None), source="bus", frames=frames,
                      scenario=scenario, rate_hz=None, exo_angle_deg=None,
                      bus={"interface": kwargs["interface"], "channel": kwargs.get("channel")},
                      cycle_latency_s=HIL_CYCLE_LATENCY_S)
    return {"frames": frames, "duration_s": wall, "realtime_factor": 1.0, "meta": meta}
