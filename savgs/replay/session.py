"""What ``savgs replay`` does with a log, as library calls: lockstep with its report, real time, play.

One job: resolve a ``ReplayRequest`` against the log's metadata (exogenous angle [deg], drain-to-send
latency [s], own-frame echo) and the daemon's configuration, pick the control law (the daemon's, or
another artifact refused when stale; the recorded controller's drain schedule reused for it), and
answer the report object of ``savgs replay --json`` (DESIGN.md §8 keys first,
``savgs.replay.report.result_json``) with the ``LockstepResult``. ``realtime`` runs the daemon in
real time on a real bus (``savgs.hil``) with ``savgs replay --mode play`` in the simulator's place
and checks what comes back in lockstep; ``play`` only sends the sensor frames.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.config import ConfigError, file_sha256
from common.paths import resolve_portable
from common.units import US_PER_S
from daemon.corner import ControlLaw
from daemon.firmware import check_firmware
from daemon.main import DaemonConfig, ecu_codec, load_daemon_config, load_network, make_control_laws
from dbc.bus import BusSetupError, load_bus_config, open_bus
from dbc.codec import Codec
from dbc.logs import read_meta
from firmware_model.artifact import controller_config_hash, load_artifact
from firmware_model.step import FirmwareController, load_firmware_params
from firmware_model.vehicle import corner_design, load_vehicle
from savgs.errors import UserError
from savgs.hil import HilError, HilRequest, run_hil, work_directory
from savgs.paths import (
    DEFAULT_ARTIFACT,
    DEFAULT_BUS_CONFIG,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_DAEMON_CONFIG,
    DEFAULT_FIRMWARE_CONFIG,
    DEFAULT_SIM_CONFIG,
    DEFAULT_VEHICLE_CONFIG,
)
from savgs.record import HIL_RECORD_NAME
from savgs.replay.contract import CMD_FRAME, SENSOR_FRAMES
from savgs.replay.harness import DEFAULT_TOL, DEFAULT_WINDOW_S, HIL_CYCLE_LATENCY_S, ReplaySetup
from savgs.replay.lockstep import LockstepResult, lockstep
from savgs.replay.log import RecordedLog, read_log
from savgs.replay.play import PlayReport, play_sensor_frames
from savgs.replay.report import recorded_metrics, recorder_gaps, replay_metrics, result_json, summary_differences
from savgs.runners.request import DEFAULT_CORNER

REALTIME_MARGIN_S = 2.0      # s; the daemon runs this much longer than the played log


@dataclass(frozen=True)
class ReplayRequest:
    """One replay of ``log``. ``None`` means "from the log's metadata, else the default"."""

    log: Path
    controller: Path | None = None            # replay against this artifact instead of the daemon's law
    controller_config: Path | None = None     # the YAML ``controller`` was made from (None: the one it names)
    vehicle_config: Path = DEFAULT_VEHICLE_CONFIG
    corner: str = DEFAULT_CORNER
    firmware_config: Path = DEFAULT_FIRMWARE_CONFIG
    daemon_config: Path = DEFAULT_DAEMON_CONFIG
    tol: float = DEFAULT_TOL
    exo_angle_deg: float | None = None
    cycle_latency_s: float | None = None      # s; drain-to-send time of a bus recording
    window_s: float = DEFAULT_WINDOW_S        # s; how far before a command a frame may have missed its cycle
    evidence: bool = True                     # the drain-time search (savgs.replay.inference)
    consumption_order: bool = False           # True: the daemon recorded the log (else: as the metadata says)
    own_frames_received: bool | None = None   # does the daemon read its own frames back (None: metadata)
    bus: str = "isolated"                     # realtime: vcan0 | isolated | auto
    bus_config: Path = DEFAULT_BUS_CONFIG     # realtime, play
    interface: str | None = None              # play: override the bus YAML's interface
    out_dir: Path | None = None               # realtime: keep the run's files here
    firmware: str | None = None               # python | c (daemon/firmware.py); None: the daemon YAML's


def daemon_config(req: ReplayRequest) -> DaemonConfig:
    """The daemon YAML of ``req`` with ``req.firmware`` in place of its ``firmware`` (if given)."""
    cfg = load_daemon_config(req.daemon_config)
    if req.firmware is None:
        return cfg
    return dataclasses.replace(cfg, firmware=check_firmware(req.firmware, "--firmware", ""))


def firmware_build(cfg: DaemonConfig, make_law: Callable[[], FirmwareController], firmware_config: Path
                   ) -> Callable[[], ControlLaw]:
    """``make_law`` as the firmware build of ``cfg`` runs it: the Python step, or its compiled twin (c)."""
    if cfg.firmware != "c":
        return make_law
    from firmware_model.c_law import CFirmwareController, load_extension

    try:
        extension = load_extension(load_firmware_params(firmware_config).dtype)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    return lambda: CFirmwareController(make_law(), extension)


def exo_angle_deg(req: ReplayRequest, meta: dict | None, log: RecordedLog, codec: Codec, cfg: DaemonConfig) -> float:
    """The exogenous SL angle [deg]: the request's, the metadata's, else the one the first command
    carries (the configured one when that is within half a quantisation step of it)."""
    if req.exo_angle_deg is not None:
        return req.exo_angle_deg
    if meta and meta.get("exo_angle_deg") is not None:
        return float(meta["exo_angle_deg"])
    first = next((m for m, n in zip(log.messages, log.names, strict=True) if n == CMD_FRAME), None)
    if first is None:
        return cfg.ecu.command.exo_angle_deg
    angle = load_network(cfg)[1].corners[0].command["sl_angle_cmd_rad"].signal
    recorded = codec.decode(first).signals[angle]
    scale = codec.database.get_message_by_name(CMD_FRAME).get_signal_by_name(angle).scale
    configured = math.radians(cfg.ecu.command.exo_angle_deg)
    return cfg.ecu.command.exo_angle_deg if abs(configured - recorded) <= scale / 2 else math.degrees(recorded)


def replay_setup(req: ReplayRequest, meta: dict | None, log: RecordedLog, codec: Codec,
                 cfg: DaemonConfig) -> ReplaySetup:
    """The ``ReplaySetup`` of a lockstep replay (request, else metadata, else defaults)."""
    own = req.own_frames_received
    if own is None:
        own = bool(meta and meta.get("daemon_receives_own_frames"))
    if req.cycle_latency_s is not None:
        latency = req.cycle_latency_s
    elif meta and meta.get("cycle_latency_s") is not None:
        latency = float(meta["cycle_latency_s"])
    else:
        latency = HIL_CYCLE_LATENCY_S
    if not (req.tol > 0 and math.isfinite(req.tol)):
        raise UserError(f"--tol must be a finite number > 0, got {req.tol}")
    return ReplaySetup(cfg.ecu, cfg.rate_hz, cfg.max_frames_per_cycle, exo_angle_deg(req, meta, log, codec, cfg),
                       own_frames_received=own, tol=req.tol, resolve=req.evidence,
                       cycle_latency_s=latency, window_s=req.window_s, network=load_network(cfg)[1])


def daemon_law(cfg: DaemonConfig, source: str) -> ControlLaw | dict[str, ControlLaw]:
    """The laws as the daemon builds them: the single corner's law, or one per corner of a vehicle."""
    _, network = load_network(cfg)
    laws = make_control_laws(cfg, network, source)
    return laws if len(laws) > 1 else next(iter(laws.values()))


def other_law(req: ReplayRequest, cfg: DaemonConfig) -> Callable[[], FirmwareController]:
    """``req.controller``: the artifact, refused if stale against the YAML it was made from."""
    try:
        art_raw = load_artifact(req.controller)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    config = req.controller_config or (resolve_portable(art_raw.config_files[0]) if art_raw.config_files else None)
    if config is None or not Path(config).is_file():
        raise UserError(f"{req.controller}: its controller YAML {str(config) if config else None!r} is gone; "
                        f"pass --controller-config")
    expected = controller_config_hash(config, req.vehicle_config, req.corner)
    art = load_artifact(req.controller, expected)
    if not math.isclose(art.rate_hz, cfg.rate_hz):
        raise UserError(f"{req.controller}: discretised at {art.rate_hz:g} Hz, the daemon runs at {cfg.rate_hz:g} Hz")
    design = corner_design(load_vehicle(req.vehicle_config), req.corner)
    params = load_firmware_params(req.firmware_config)
    return lambda: FirmwareController(art, design, params)


def recorded_law(meta: dict | None, req: ReplayRequest) -> Callable[[], FirmwareController] | None:
    """The controller the log was recorded with, if its artifact is still there unchanged."""
    ctl = (meta or {}).get("controller") or {}
    path = ctl.get("artifact")
    if not path or not Path(path).is_file() or file_sha256(path) != ctl.get("artifact_sha256"):
        return None
    try:
        art = load_artifact(path)
    except ConfigError:
        return None
    design = corner_design(load_vehicle(req.vehicle_config), req.corner)
    params = load_firmware_params(req.firmware_config)
    return lambda: FirmwareController(art, design, params)


def replay_lockstep(req: ReplayRequest, codec: Codec, law_wrapper: Callable[[ControlLaw], ControlLaw] | None = None,
                    started_s: float | None = None) -> tuple[dict[str, Any], LockstepResult]:
    """Lockstep replay of ``req.log``: the report object and the result. ``law_wrapper`` wraps the
    law the compared replay runs (e.g. to observe its steps, ``savgs.mf4_export``). ``realtime_factor``
    is the log's duration over the wall time from ``started_s`` (``time.perf_counter``; default: this
    call) to the finished report: configuration, codec, log reading, law construction and the replay."""
    started_s = time.perf_counter() if started_s is None else started_s
    wrap = law_wrapper or (lambda law: law)
    cfg = daemon_config(req)
    try:
        codec = ecu_codec(cfg, codec, str(req.daemon_config) if req.firmware is None else "--firmware")
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    log_path = Path(req.log)
    log = read_log(log_path, codec)
    meta = read_meta(log_path)
    setup = replay_setup(req, meta, log, codec, cfg)
    consumption = bool(req.consumption_order or (meta and meta.get("consumption_order")))
    final_shutdown = meta.get("final_shutdown") if meta else None
    order = {"consumption_order": consumption, "final_shutdown": final_shutdown}
    extra: dict[str, Any] = {"log": str(log_path), "metadata": meta is not None, "exo_angle_deg": setup.exo_angle_deg,
                             "cycle_latency_s": 0.0 if consumption else setup.cycle_latency_s,
                             "own_frames_received": setup.own_frames_received, "consumption_order": consumption,
                             "recorder_gaps": recorder_gaps(log, consumption)}
    if req.controller:
        make_law = firmware_build(cfg, other_law(req, cfg), req.firmware_config)
        recorded = None if consumption else recorded_law(meta, req)
        baseline = firmware_build(cfg, recorded, req.firmware_config) if recorded is not None else None
        schedule = None
        if baseline is not None:
            schedule = lockstep(log, codec, setup, baseline).decisions
        extra["controller"] = str(req.controller)
        extra["schedule"] = ("from the log's consumption order" if consumption else
                             "from the recorded controller's replay" if schedule else "default rule only")
        result = lockstep(log, codec, setup, lambda: wrap(make_law()), schedule, **order)
        before, after = recorded_metrics(log, codec), replay_metrics(result)
        extra["change"] = {
            "recorded": before, "replayed": after,
            "command_rms_change_radps": after["command_rms_radps"] - before["command_rms_radps"],
            "command_rms_ratio": (after["command_rms_radps"] / before["command_rms_radps"]
                                  if before["command_rms_radps"] > 0 else None),
            "mode_percent_change": {k: after["mode_percent"][k] - before["mode_percent"][k]
                                    for k in before["mode_percent"]},
            "note": "open loop: the sensors (e.g. sprung_acc_rms_mps2) are the recorded ones",
        }
    else:
        try:
            make_law_default = daemon_law(cfg, str(req.daemon_config))
        except ConfigError as exc:
            raise UserError(str(exc)) from None
        first = [make_law_default]

        def make_law() -> ControlLaw | dict[str, ControlLaw]:
            return wrap(first.pop() if first else daemon_law(cfg, str(req.daemon_config)))

        result = lockstep(log, codec, setup, make_law, **order)
        ctl = (meta or {}).get("controller") or {}
        artifact = cfg.control_law.args.get("artifact", str(DEFAULT_ARTIFACT))
        if Path(artifact).is_file() and ctl.get("artifact_sha256"):
            extra["controller_changed_since_recording"] = file_sha256(artifact) != ctl["artifact_sha256"]
    if meta and isinstance(meta.get("daemon_summary"), dict):
        extra["daemon_summary_differences"] = summary_differences(result.ecu_summary, meta["daemon_summary"])
    extra["firmware"] = cfg.firmware
    if meta is None:
        extra["assumed_without_metadata"] = assumed_defaults(req, setup, consumption)
    report = {**result_json(result), **extra}
    wall_s = time.perf_counter() - started_s
    report.update(realtime_factor=result.duration_s / wall_s, wall_s=wall_s, lockstep_wall_s=result.wall_s,
                  lockstep_realtime_factor=result.realtime_factor)
    return report, result


def assumed_defaults(req: ReplayRequest, setup: ReplaySetup, consumption: bool) -> dict[str, Any]:
    """What a replay of a log without ``.meta.json`` assumed that the command line did not give:
    ``cycle_latency_us`` (the HIL default: frames received that long before each command count for
    its cycle), ``exo_angle_deg`` (decoded from the log's first command, quantised on the wire),
    ``own_frames_received`` (the daemon reads its own frames back: udp_multicast)."""
    assumed: dict[str, Any] = {}
    if req.cycle_latency_s is None and not consumption:
        assumed["cycle_latency_us"] = setup.cycle_latency_s * US_PER_S
    if req.exo_angle_deg is None:
        assumed["exo_angle_deg"] = setup.exo_angle_deg
    if req.own_frames_received is None:
        assumed["own_frames_received"] = setup.own_frames_received
    return assumed


def replay_realtime(req: ReplayRequest, codec: Codec) -> tuple[dict[str, Any], LockstepResult]:
    """The daemon in real time on ``req.bus`` fed by ``savgs replay --mode play``; what came back, in lockstep."""
    log_path = Path(req.log)
    log = read_log(log_path, codec)
    meta = read_meta(log_path) or {}
    cfg = daemon_config(req)
    keep = req.out_dir is not None
    template = (sys.executable, "-m", "savgs", "replay", str(log_path.resolve()), "--mode", "play",
                "--bus-config", "{bus_yaml}")
    exo = exo_angle_deg(req, meta, log, codec, cfg)
    try:
        with work_directory(req.out_dir, prefix="savgs-replay-") as work:
            hil_req = HilRequest(
                scenario=meta.get("scenario") or "replay", duration_s=log.duration_s + REALTIME_MARGIN_S,
                bus=req.bus, exo_angle_deg=exo, artifact_path=str(req.controller or DEFAULT_ARTIFACT),
                controller_config=str(req.controller_config or DEFAULT_CONTROLLER_CONFIG),
                vehicle_path=str(req.vehicle_config), corner=req.corner, sim_config=str(DEFAULT_SIM_CONFIG),
                daemon_config=str(req.daemon_config), bus_config=str(req.bus_config), workdir=work,
                record=True, sim_cmd_template=template, firmware=req.firmware)
            run = run_hil(hil_req)
            returned = run.record_path or work / HIL_RECORD_NAME
            back = read_log(returned, codec)
    except HilError as exc:
        raise UserError(str(exc)) from None
    setup = ReplaySetup(cfg.ecu, cfg.rate_hz, cfg.max_frames_per_cycle, exo,
                        own_frames_received=run.bus != "vcan0", tol=req.tol, resolve=req.evidence,
                        cycle_latency_s=HIL_CYCLE_LATENCY_S, window_s=req.window_s)
    law = (daemon_law(cfg, str(req.daemon_config)) if not req.controller
           else firmware_build(cfg, other_law(req, cfg), req.firmware_config)())
    check = lockstep(back, ecu_codec(cfg, codec, "--firmware"), setup, lambda: law)
    played = sum(1 for n in log.names if n in SENSOR_FRAMES)
    report = {**result_json(check), "frames": played, "realtime_factor": 1.0,
              "returned_log": str(returned) if keep else None, "bus": run.bus,
              "original": recorded_metrics(log, codec), "returned": recorded_metrics(back, codec),
              "daemon_summary": run.daemon_summary.get("ecu")}
    return report, check


def play(req: ReplayRequest, codec: Codec) -> PlayReport:
    """The log's sensor frames onto the bus of ``req.bus_config`` (``req.interface`` overrides it)."""
    log = read_log(Path(req.log), codec)
    try:
        bus = open_bus(load_bus_config(req.bus_config), req.interface)
    except BusSetupError as exc:
        raise UserError(str(exc)) from None
    try:
        return play_sensor_frames(log, bus, codec)
    finally:
        bus.shutdown()
