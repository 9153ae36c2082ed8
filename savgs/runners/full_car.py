"""The full car (§4.3) at SIL and HIL: passive vs SAVGS on the CAN FD vehicle network.

One job: run a ``FullLevelRequest``: the passive car at MIL (every SL locked: no bus in it), and
the SAVGS car with the real ECU (all four corners in one ``EcuCore`` cycle, laws from the
daemon config's factory, one per corner by axle) and the real full-car simulator node
(``sim_bridge.full_car_node``) — at SIL in one process over python-can's virtual bus on a
virtual clock (``savgs.sil.run_sil``), at HIL as two OS processes on udp_multicast in the
isolated namespace or vcan0 (``savgs.hil.run_hil``) — and answer the DESIGN §8 full-car object:
the MIL keys (``savgs.full_car_mil.full_car_metrics``: CM and pitch acceleration, axle tyre
forces, CM height, pitch angle, total power) plus ``ecu`` (the daemon summary: per corner its
cycles in each state) and, at HIL, ``timing`` and ``bus``.

A one-corner fault (``CornerFault``: a corner's frames dropped, "silent", or its CRC broken,
"crc", inside a time window) can be injected on the simulator's side of the SIL bus; the
supervisor's fault domain can be overridden (``fault_domain``) for the policy comparison.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np

from common.paths import CONFIG_DIR
from daemon.main import DaemonConfig, load_daemon_config, load_network, make_control_laws
from daemon.state import State
from dbc.contract import control_rate_hz
from dbc.secoc import load_secoc
from firmware_model.full_car import FullCarDesign, load_full_car
from savgs import full_car_mil as fcm
from savgs.errors import UserError
from savgs.hil import STARTUP_GRACE_S, HilError, HilRequest, run_hil
from savgs.sil import run_sil
from sim_bridge import full_car_plant as fc
from sim_bridge.actuator import load_actuator
from sim_bridge.full_car_node import FullCarNode, FullCarTruth
from sim_bridge.full_car_roads import FullCarInputs, full_car_inputs
from sim_bridge.node import load_sim_config
from sim_bridge.sensors import load_sensors

DEFAULT_SIM_FULL_CONFIG = CONFIG_DIR / "sim_full.yaml"
DEFAULT_DAEMON_FULL_CONFIG = CONFIG_DIR / "daemon_full.yaml"
DEFAULT_BUS_FULL_CONFIG = CONFIG_DIR / "bus_full.yaml"
FULL_LEVELS = ("sil", "hil")
FAULT_KINDS = ("silent", "crc")
CRC_FLIP_BYTE = 0      # the fault "crc" flips bit 0 of the first CRC byte (profile 5: bytes 0-1)
RAD_TO_DEG = 180.0 / np.pi
# The full car's simulator compiles four corners' plant (numba, ~5 s quiet, over a minute on this
# loaded 2-core VM) and, after a kill, again: two more start-up allowances than the quarter car's.
FULL_CAR_EXTRA_STARTUP_S = 2 * STARTUP_GRACE_S


@dataclasses.dataclass(frozen=True)
class CornerFault:
    """One corner's sensor frames broken on the wire for ``start_s`` <= t < ``end_s`` (virtual s)."""

    corner: str
    kind: str = "silent"
    start_s: float = 0.0
    end_s: float = float("inf")


@dataclasses.dataclass(frozen=True)
class FullLevelRequest:
    """A full-car run at SIL or HIL: the MIL request's scenario, limits, duration, seed and
    config files, the level, the HIL bus and where to keep its files, the simulator, daemon
    and bus configs, an optional one-corner fault (SIL) and fault-domain override."""

    car: fcm.FullCarRequest
    level: str = "sil"
    bus: str = "auto"
    out_dir: Path | None = None
    sim_config: Path = DEFAULT_SIM_FULL_CONFIG
    daemon_config: Path = DEFAULT_DAEMON_FULL_CONFIG
    bus_config: Path = DEFAULT_BUS_FULL_CONFIG
    fault: CornerFault | None = None
    fault_domain: str | None = None
    record: bool = False


@dataclasses.dataclass(frozen=True, eq=False)
class FullLevelResult:
    """The answer: the car, its inputs, the passive MIL run, the SAVGS run from the level's
    ground truth, its level keys, the max command and the wall time of the SAVGS run."""

    request: FullLevelRequest
    car: FullCarDesign
    inputs: FullCarInputs
    passive: fcm.FullCarRun
    savgs: fcm.FullCarRun
    level_report: dict[str, Any]
    max_command_rad_s: float

    def report(self) -> dict[str, Any]:
        """The DESIGN §8 full-car object at this level."""
        two = self.inputs.two_track
        passive = fcm.full_car_metrics(self.car, self.passive, two)
        active = fcm.full_car_metrics(self.car, self.savgs, two)
        rep: dict[str, Any] = {"scenario": self.inputs.name, "level": self.request.level, "vehicle": "full",
                               "duration_s": self.savgs.duration_s, "limits": self.inputs.limits,
                               "passive": passive, **self.level_report, "savgs": active,
                               "ratio": fcm.ratios(active, passive)}
        rep["limits_respected"] = all(fcm.limits_respected(r, self.max_command_rad_s)
                                      for r in (self.passive, self.savgs))
        rep["energy_residual_rel"] = max(r.energy_residual_rel() for r in (self.passive, self.savgs))
        rep["realtime_factor"] = self.savgs.duration_s / self.savgs.wall_s if self.savgs.wall_s > 0 else None
        return rep


def safe_cycles(ecu_summary: dict[str, Any]) -> dict[str, int]:
    """Per corner, the cycles it spent in SAFE (the daemon summary's ``corners``)."""
    return {name: int(c["cycles_in_state"][State.SAFE.name]) for name, c in ecu_summary["corners"].items()}


def excursions(run: fcm.FullCarRun) -> dict[str, float]:
    """Body attitude excursions of a run: max |pitch| and |roll| angle [deg], roll acceleration
    RMS and peak [rad/s²] (the fault-policy figures)."""
    b = run.out_b
    return {"pitch_angle_max_deg": float(np.max(np.abs(b[:, fc.BO_TH])) * RAD_TO_DEG),
            "roll_angle_max_deg": float(np.max(np.abs(b[:, fc.BO_PHI])) * RAD_TO_DEG),
            "roll_acc_rms": float(np.sqrt(np.mean(np.square(b[:, fc.BO_ACC_PHI])))),
            "roll_acc_peak": float(np.max(np.abs(b[:, fc.BO_ACC_PHI])))}


def axle_artifacts(req: FullLevelRequest, car: FullCarDesign) -> dict[str, str]:
    """Each axle's controller artifact: the request's override, else config/full_car.yaml's (the
    same files the full-car MIL runs), as absolute paths."""
    return {axle: str(Path(req.car.artifacts.get(axle, a.controller_artifact)).resolve())
            for axle, a in car.params.axles.items()}


def _daemon_config(req: FullLevelRequest, car: FullCarDesign) -> DaemonConfig:
    cfg = load_daemon_config(req.daemon_config)
    law = dataclasses.replace(cfg.control_law, args={**cfg.control_law.args, "artifacts": axle_artifacts(req, car)})
    cfg = dataclasses.replace(cfg, control_law=law)
    if req.fault_domain is not None:
        sup = dataclasses.replace(cfg.ecu.supervisor, fault_domain=req.fault_domain)
        cfg = dataclasses.replace(cfg, ecu=dataclasses.replace(cfg.ecu, supervisor=sup))
    return cfg


def _fault_filter(fault: CornerFault, frame_id: int) -> Callable[[can.Message], can.Message | None]:
    if fault.kind not in FAULT_KINDS:
        raise UserError(f"fault kind {fault.kind!r}: one of {', '.join(FAULT_KINDS)}")

    def apply(msg: can.Message) -> can.Message | None:
        if msg.arbitration_id != frame_id or not fault.start_s <= msg.timestamp < fault.end_s:
            return msg
        if fault.kind == "silent":
            return None
        data = bytearray(msg.data)
        data[CRC_FLIP_BYTE] ^= 1
        msg.data = data
        return msg

    return apply


def _as_run(truth: FullCarTruth, setup: fc.FullCarSetup, wall_s: float, ecu: dict[str, Any],
            corners: tuple[str, ...]) -> fcm.FullCarRun:
    if truth.corners != corners:
        raise UserError(f"ground truth corners {truth.corners} are not the car's {corners}")
    clamped = tuple(int(ecu["corners"][c]["cmd_clamped"]) for c in corners)
    return fcm.FullCarRun(setup, truth.out_c, truth.out_b, truth.x_start, truth.x_end, truth.dt_s, wall_s,
                          truth.omega_cmd_rad_s, clamped)


def _run_sil(req: FullLevelRequest, car: FullCarDesign, inputs: FullCarInputs) -> tuple[fcm.FullCarRun, dict]:
    sim_cfg = load_sim_config(req.sim_config)
    daemon_cfg = _daemon_config(req, car)
    codec, network = load_network(daemon_cfg)
    rate_hz = control_rate_hz(codec, network)
    node = FullCarNode(car, load_actuator(req.car.actuator_path), inputs, load_sensors(req.car.sensors_path, rate_hz),
                       codec, sim_cfg.drive, network, sensor_seed=req.car.seed, secoc=load_secoc(codec, network))
    laws = make_control_laws(daemon_cfg, network, str(req.daemon_config))
    fault = None
    if req.fault is not None:
        wiring = network.corner(req.fault.corner)
        fault = _fault_filter(req.fault, codec.frame(wiring.input_frames[0]).frame_id)
    res = run_sil(node, daemon_cfg, codec, laws, inputs.theta_e_offset_deg, sensor_fault=fault)
    names = tuple(c.name for c in car.corners)
    report = {"ecu": res.ecu_summary, "safe_cycles": safe_cycles(res.ecu_summary),
              "bus": {"interface": "virtual", "fd": True, "frames_to_ecu": res.frames_to_ecu,
                      "frames_to_sim": res.frames_to_sim, "commands": res.metrics["commands"]}}
    if req.fault is not None:
        report["fault"] = dataclasses.asdict(req.fault)
        report["fault_domain"] = daemon_cfg.ecu.supervisor.fault_domain
    return _as_run(node.ground_truth(), node.setup, res.wall_s, res.ecu_summary, names), report


def hil_request(req: FullLevelRequest, inputs: FullCarInputs, workdir: Path) -> HilRequest:
    """The two-process run of ``req`` in ``workdir`` (the daemon's laws: its factory's defaults
    per axle, checked against the car's vehicle and controller YAML)."""
    car = load_full_car(req.car.full_car_path)
    rear = car.params.axles["rear"]
    law_args = {"vehicle": str(Path(car.vehicle_path).resolve()),
                "controller_config": str(car.config_path(rear.controller_config).resolve()),
                "artifacts": axle_artifacts(req, car)}
    return HilRequest(scenario=req.car.scenario, duration_s=inputs.duration_s, bus=req.bus,
                      exo_angle_deg=inputs.theta_e_offset_deg, artifact_path="", controller_config="",
                      vehicle_path=str(car.vehicle_path), corner="", sim_config=str(req.sim_config),
                      daemon_config=str(req.daemon_config), bus_config=str(req.bus_config), workdir=workdir,
                      seed=req.car.seed, limits=inputs.limits, record=req.record, law_args=law_args,
                      fault_domain=req.fault_domain, extra_startup_s=FULL_CAR_EXTRA_STARTUP_S)


def _run_hil(req: FullLevelRequest, car: FullCarDesign, inputs: FullCarInputs) -> tuple[fcm.FullCarRun, dict]:
    if req.fault is not None:
        raise UserError("a corner fault is injected at SIL; at HIL the fault tests use their own sensor side")
    keep = req.out_dir is not None
    workdir = Path(req.out_dir) if keep else Path(tempfile.mkdtemp(prefix="savgs-hil-full-"))
    try:
        run = run_hil(hil_request(req, inputs, workdir))
        truth = FullCarTruth.load(run.ground_truth_path)
    except HilError as exc:
        raise UserError(str(exc)) from None
    finally:
        if not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    summary, sim = run.daemon_summary, run.sim_metrics
    setup = fc.full_car_setup(car, load_actuator(req.car.actuator_path), inputs.limits, locked=False)
    names = tuple(c.name for c in car.corners)
    report = {"timing": {"daemon": summary["timing"], "sim": sim["timing"],
                         "daemon_cpu_percent": summary["cpu_percent"]},
              "ecu": summary["ecu"], "safe_cycles": safe_cycles(summary["ecu"]),
              "bus": {"kind": run.bus, **summary["bus"], "fd": True, "load_worst_case": summary["bus_load_worst_case"],
                      "commands": sim["commands"]}}
    if run.daemon_record_path is not None:
        report["record"] = {"bus_log": str(run.record_path), "daemon_log": str(run.daemon_record_path)}
    return _as_run(truth, setup, sim["timing"]["wall_s"], summary["ecu"], names), report


def run_full(req: FullLevelRequest) -> FullLevelResult:
    """Passive (MIL) and SAVGS (``req.level``) runs of one full-car request."""
    if req.level not in FULL_LEVELS:
        raise UserError(f"--level {req.level}: the full car runs at mil (savgs.full_car_mil) or "
                        f"{', '.join(FULL_LEVELS)}")
    c = req.car
    if c.duration_s is not None and not c.duration_s > 0:
        raise UserError(f"--duration must be > 0, got {c.duration_s}")
    car = load_full_car(c.full_car_path)
    actuator = load_actuator(c.actuator_path)
    try:
        inputs = full_car_inputs(car, c.scenarios_path, c.scenario, fcm.PLANT_STEP_S, c.duration_s, c.seed)
    except ValueError as exc:
        raise UserError(f"scenario {c.scenario}: {exc}") from None
    if c.limits is not None:
        inputs = dataclasses.replace(inputs, limits=c.limits)
    passive = fcm.run_passive(car, actuator, inputs)
    active, report = (_run_sil if req.level == "sil" else _run_hil)(req, car, inputs)
    max_cmd = min(float(v["speed_limit_radps"]) for v in report["ecu"]["corners"].values())
    return FullLevelResult(req, car, inputs, passive, active, report, max_cmd)
