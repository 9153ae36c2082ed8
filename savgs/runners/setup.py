"""What every level needs before it runs: the corner, the drive, the scenario's inputs and the controller.

One job: turn a ``RunRequest`` into the loaded ``ScenarioSetup`` (corner design of eqs. 1-8, the
actuator's limit set, the §4 road/force inputs on the plant grid ``PLANT_STEP_S``) and the firmware
controller (the §3 artifact in ``firmware_model.step``). Bad input is a ``UserError`` or the
loaders' ``ConfigError``, naming the file and field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from common.config import ConfigError
from firmware_model.step import FirmwareController, load_firmware_params
from firmware_model.vehicle import CornerDesign, corner_design, load_vehicle
from savgs.controller_source import obtain_controller
from savgs.errors import UserError
from savgs.runners.request import RunRequest
from sim_bridge.actuator import ActuatorParams, load_actuator
from sim_bridge.scenarios import ScenarioInputs, load_scenario, scenario_inputs

PLANT_STEP_S = 2.5e-4  # s; DESIGN §3: random roads at 100 km/h carry content to ~280 Hz


@dataclass(frozen=True)
class ScenarioSetup:
    """The loaded plant side of a run."""

    corner: CornerDesign
    actuator: ActuatorParams
    inputs: ScenarioInputs     # on the PLANT_STEP_S grid, limit set resolved


def load_setup(req: RunRequest) -> ScenarioSetup:
    """Corner, actuator and scenario inputs of ``req`` (``limits`` overrides the scenario's)."""
    if req.duration_s is not None and not req.duration_s > 0:
        raise UserError(f"--duration must be > 0, got {req.duration_s}")
    corner = corner_design(load_vehicle(req.configs.vehicle), req.corner)
    actuator = load_actuator(req.configs.actuator)
    scenario = load_scenario(req.configs.scenarios, req.scenario)
    try:
        inputs = scenario_inputs(scenario, PLANT_STEP_S, req.duration_s, req.seed)
    except ValueError as exc:
        raise UserError(f"scenario {req.scenario}: {exc}") from None
    if req.limits:
        inputs = dataclasses.replace(inputs, limits=req.limits)
    return ScenarioSetup(corner, actuator, inputs)


def load_controller(req: RunRequest, corner: CornerDesign) -> FirmwareController:
    """The firmware step with the controller artifact of ``req`` (the default one rebuilt if stale), as
    ``req.firmware`` builds it (c: the compiled twin; None: the Python step, the level may still
    swap it for the daemon YAML's build)."""
    artifact = obtain_controller(req.controller, config_path=req.configs.controller,
                                 vehicle_path=req.configs.vehicle, corner_name=req.corner)
    return firmware_step(FirmwareController(artifact, corner, load_firmware_params(req.configs.firmware)),
                         req.firmware or "python")


def firmware_step(controller: FirmwareController, firmware: str) -> FirmwareController:
    """``controller`` as build ``firmware`` runs it (``firmware_model.c_law.as_firmware``); a missing or
    stale C build is a ``UserError`` naming the extension."""
    from firmware_model.c_law import as_firmware

    try:
        return as_firmware(controller, firmware)   # type: ignore[return-value]  (same interface)
    except (ConfigError, ValueError) as exc:
        raise UserError(f"--firmware {firmware}: {exc}") from None
