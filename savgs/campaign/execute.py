"""What a campaign worker does with one run spec (``savgs.campaign.spec``): pure in, record out.

One job: turn a scenario spec into the ``savgs.runners`` call it stands for (paper §4: passive vs
SAVGS at MIL or SIL, the Table 1-2 ratios) with the spread applied to the plant only (the
controller and the firmware keep the nominal design: the ECU does not know the car changed), the
exogenous angle Δθ_e set on the scenario's inputs (Fig. 24) and the given controller artifact; a
replay spec into ``savgs.replay.session.replay_lockstep``; and a weight variant into its
resynthesised artifact (§3, ``savgs.fidelity.build_controller``). A run's record holds its spec, its
``status`` (``ok``, or ``failed`` with the one-line error of a user mistake), the result, its wall
time and its CPU time [s]. Nothing is written here: the client streams the records (``savgs.campaign.store``).
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

from common.config import ConfigError
from firmware_model.artifact import ControllerArtifact
from firmware_model.hinf import HinfConfig
from firmware_model.step import FirmwareController, load_firmware_params
from firmware_model.vehicle import corner_design, load_vehicle
from savgs import fidelity, runners
from savgs.campaign.spec import spread_actuator, spread_vehicle
from savgs.errors import UserError
from savgs.runners import ConfigPaths, RunRequest, ScenarioSetup

USER_ERRORS = (UserError, ConfigError)   # a bad run: recorded as failed, not retried


def synthesise_variant(cfg: HinfConfig, configs: ConfigPaths, corner: str, label: str) -> ControllerArtifact | str:
    """The artifact of one weight variant (H-inf synthesis and Tustin discretisation, §3.5-3.6), or
    the one-line reason there is none (no γ accepted, rank condition): its runs then fail with it."""
    _, dcfg = fidelity.load_controller_configs(configs.controller)
    design = corner_design(load_vehicle(configs.vehicle), corner)
    try:
        return fidelity.build_controller(cfg, dcfg, design, label).artifact
    except ConfigError as exc:
        return str(exc)


def _scenario(spec: dict[str, Any], artifact: ControllerArtifact, configs: ConfigPaths) -> dict[str, Any]:
    req = RunRequest(scenario=spec["scenario"], level=spec["level"], limits=spec["limits"],
                     duration_s=spec["duration_s"], seed=spec["seed"], corner=spec["corner"], configs=configs)
    setup = runners.load_setup(req)
    vehicle = load_vehicle(configs.vehicle)
    nominal = corner_design(vehicle, spec["corner"])
    factors = spec["spread"]
    plant_corner = corner_design(spread_vehicle(vehicle, spec["corner"], factors, "spread"), spec["corner"]) \
        if factors else nominal
    inputs = setup.inputs if spec["exo_angle_deg"] is None else \
        dataclasses.replace(setup.inputs, theta_e_offset_deg=float(spec["exo_angle_deg"]))
    setup = ScenarioSetup(plant_corner, spread_actuator(setup.actuator, factors, "spread"), inputs)
    controller = FirmwareController(artifact, nominal, load_firmware_params(configs.firmware))
    return runners.run(req, setup=setup, controller=controller).to_json()


def _replay(spec: dict[str, Any], configs: ConfigPaths) -> dict[str, Any]:
    from dbc.codec import DEFAULT_DBC_PATH, load_codec
    from savgs.replay import ReplayError, session

    req = session.ReplayRequest(log=Path(spec["log"]), controller=Path(spec["controller"]) if spec["controller"]
                                else None,
                                controller_config=Path(spec["controller_config"]) if spec["controller_config"]
                                else None, vehicle_config=configs.vehicle, corner=spec["corner"],
                                firmware_config=configs.firmware, daemon_config=configs.daemon, tol=spec["tol"])
    try:
        report, _ = session.replay_lockstep(req, load_codec(DEFAULT_DBC_PATH))
    except ReplayError as exc:
        raise UserError(str(exc)) from None
    keys = ("frames", "commands_compared", "mismatches", "max_abs_diff", "realtime_factor", "change")
    return {k: report[k] for k in keys if k in report}


def execute(spec: dict[str, Any], artifact: ControllerArtifact | str | None, configs: ConfigPaths) -> dict[str, Any]:
    """The record of one run (module docstring); a user mistake is a ``failed`` record, anything
    else raises (and the engine retries it)."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    record: dict[str, Any] = {"key": spec["key"], "spec": spec, "pid": os.getpid()}
    try:
        if spec["kind"] == "replay":
            result = _replay(spec, configs)
        else:
            if not isinstance(artifact, ControllerArtifact):
                raise UserError(f"controller variant {spec['weights']}: {artifact}")
            result = _scenario(spec, artifact, configs)
        record.update(status="ok", result=result)
    except USER_ERRORS as exc:
        record.update(status="failed", error=str(exc))
    record["wall_s"] = time.perf_counter() - t0
    record["cpu_s"] = time.process_time() - cpu0     # the run's CPU time: its cost, whatever else loads the machine
    return record
