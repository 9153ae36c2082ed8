"""Shared fixtures: the project's real configuration files."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.config import load_yaml
from firmware_model import hinf
from firmware_model.linear_model import LinearCornerParams
from firmware_model.vehicle import CornerDesign, VehicleParams, corner_design, load_vehicle
from sim_bridge.actuator import ActuatorParams, load_actuator

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"
CONTROLLER_YAML = CONFIG / "controller.yaml"


def nominal_input_signals(sl_angle_rad: float) -> dict[str, dict[str, float]]:
    """Plausible physical values for the three ECU input frames (the daemon tests' baseline)."""
    return {
        "BODY_ACC": {"SprungAccZ_mps2": 0.5},
        "WHEEL_NODE": {"UnsprungAccZ_mps2": -1.0, "SuspDeflection_m": 0.01},
        "ACT_DRIVE": {"DriveEnabled": 1, "TorqueLimited": 0, "PowerLimited": 0, "SpeedLimited": 0,
                      "SlAngle_rad": sl_angle_rad, "SlSpeed_radps": 0.0, "OverTemp": 0, "DriveFault": 0},
    }

# The brief's nominal rear corner (50 kg unsprung): the synthesis tests' fixed reference point,
# independent of the kinematics (the project's own corner is the ``rear`` fixture).
NOMINAL = LinearCornerParams(sprung_mass_kg=377.6, unsprung_mass_kg=50.0, k_eq_n_m=47000.0, c_eq_n_s_m=3117.0,
                             tyre_stiffness_n_m=275000.0, tyre_damping_n_s_m=150.0)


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
    from savgs.synthesis import synthesise_artifact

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


@pytest.fixture(scope="session")
def cfg() -> hinf.HinfConfig:
    return load_yaml(hinf.HinfConfig, CONTROLLER_YAML, "hinf")


@pytest.fixture(scope="session")
def design(cfg: hinf.HinfConfig) -> hinf.HinfDesign:
    """The H-inf design of the NOMINAL corner (once per session)."""
    return hinf.synthesise(NOMINAL, cfg)


@pytest.fixture(scope="session")
def axle_artifacts(tmp_path_factory):
    """Front and rear controllers synthesised from the project's config (§4.3: front with the rear weights)."""
    from firmware_model.artifact import write_artifact
    from savgs.synthesis import synthesise_artifact

    d = tmp_path_factory.mktemp("full_car_controllers")
    paths = {}
    for axle in ("front", "rear"):
        art = synthesise_artifact(CONTROLLER_YAML, CONFIG / "vehicle.yaml", axle).artifact
        paths[axle] = str(write_artifact(d / f"controller_{axle}.json", art))
    return paths
