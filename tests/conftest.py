"""Shared fixtures: the project's real configuration files."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_model.vehicle import CornerDesign, VehicleParams, corner_design, load_vehicle
from sim_bridge.actuator import ActuatorParams, load_actuator

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"


@pytest.fixture(scope="session")
def vehicle() -> VehicleParams:
    return load_vehicle(CONFIG / "vehicle.yaml")


@pytest.fixture(scope="session")
def rear(vehicle: VehicleParams) -> CornerDesign:
    return corner_design(vehicle, "rear")


@pytest.fixture(scope="session")
def front(vehicle: VehicleParams) -> CornerDesign:
    return corner_design(vehicle, "front")


@pytest.fixture(scope="session")
def actuator_params() -> ActuatorParams:
    return load_actuator(CONFIG / "actuator.yaml")


@pytest.fixture(scope="session")
def artifact(tmp_path_factory):
    """The controller synthesised from the project's own config (once per test session)."""
    from firmware_model.artifact import load_artifact, write_artifact
    from savgs.commands.synth import synthesise_artifact

    art = synthesise_artifact(CONFIG / "controller.yaml", CONFIG / "vehicle.yaml", "rear").artifact
    path = tmp_path_factory.mktemp("controller") / "controller.json"
    write_artifact(path, art)
    return load_artifact(path, art.config_sha256)


@pytest.fixture(scope="session")
def firmware_params():
    from firmware_model.step import load_firmware_params

    return load_firmware_params(CONFIG / "firmware.yaml")


@pytest.fixture(scope="session")
def artifact_path(artifact, tmp_path_factory):
    """The session controller as a file (for the daemon process)."""
    from firmware_model.artifact import write_artifact

    path = tmp_path_factory.mktemp("controller_file") / "controller.json"
    write_artifact(path, artifact)
    return path
