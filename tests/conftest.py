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
