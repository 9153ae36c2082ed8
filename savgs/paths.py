"""Default locations of every configuration file and output the ``savgs`` tools read or write.

One job: name each default path once, for the library and the commands alike. The YAML files
are the shipped ``config/`` (``common.paths``); the controller artifact is written under ``out/`` relative
to the working directory (``make demo`` and every command share it).
"""

from __future__ import annotations

from pathlib import Path

from common.paths import CONFIG_DIR
from dbc.codec import DEFAULT_DBC_PATH
from firmware_model.step import DEFAULT_ARTIFACTS, DEFAULT_FIRMWARE_PATH
from firmware_model.vehicle import DEFAULT_ACTUATOR_PATH, DEFAULT_VEHICLE_PATH

DEFAULT_CONTROLLER_CONFIG = CONFIG_DIR / "controller.yaml"
DEFAULT_SCENARIOS_CONFIG = CONFIG_DIR / "scenarios.yaml"
DEFAULT_SENSORS_CONFIG = CONFIG_DIR / "sensors.yaml"
DEFAULT_SIM_CONFIG = CONFIG_DIR / "sim.yaml"
DEFAULT_DAEMON_CONFIG = CONFIG_DIR / "daemon.yaml"
DEFAULT_BUS_CONFIG = CONFIG_DIR / "bus.yaml"
DEFAULT_VEHICLE_CONFIG = Path(DEFAULT_VEHICLE_PATH)
DEFAULT_ACTUATOR_CONFIG = Path(DEFAULT_ACTUATOR_PATH)
DEFAULT_FIRMWARE_CONFIG = Path(DEFAULT_FIRMWARE_PATH)
DEFAULT_DBC = Path(DEFAULT_DBC_PATH)
DEFAULT_ARTIFACT = Path(DEFAULT_ARTIFACTS["rear"])   # relative: the working directory's out/


def where(path: str | Path) -> str:
    """``path`` as messages show it ("wrote ...", notes): absolute, because the outputs' default ``out/``
    is under the working directory, which need not be the project's."""
    return str(Path(path).resolve())


def default_artifact_path(axle: str) -> Path:
    """The axle's artifact the daemon flashes (``firmware_model.step.DEFAULT_ARTIFACTS``: rear
    out/controller.json, front out/controller_front.json), out/controller_<axle>.json otherwise."""
    return Path(DEFAULT_ARTIFACTS.get(axle, f"out/controller_{axle}.json"))
