"""What a scenario run is asked (``RunRequest``) and what it answers (``RunResult``), at any level.

One job: the typed contract between the commands and the level runners (MIL, SIL, HIL, paper §4
and DESIGN.md §1). ``RunResult.to_json`` is the one JSON schema of ``savgs simulate`` (DESIGN.md
§8): ``scenario``, ``level``, ``duration_s`` [s], ``limits``, ``passive`` and ``savgs`` metric
objects (``sim_bridge.groundtruth.METRIC_KEYS``: m/s², N, m, W), ``ratio`` (SAVGS / passive, the
quantity of the paper's Tables 1-2), ``limits_respected``, ``energy_residual_rel`` (plant energy
balance, dimensionless), ``realtime_factor`` (simulated / wall seconds), and the level's own keys
between the passive and the SAVGS objects (MIL ``commands_clamped``; SIL ``ecu``, ``bus``; HIL
``timing``, ``ecu``, ``bus``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from savgs import mil
from savgs.paths import (
    DEFAULT_ACTUATOR_CONFIG,
    DEFAULT_BUS_CONFIG,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_DAEMON_CONFIG,
    DEFAULT_FIRMWARE_CONFIG,
    DEFAULT_SCENARIOS_CONFIG,
    DEFAULT_SENSORS_CONFIG,
    DEFAULT_SIM_CONFIG,
    DEFAULT_VEHICLE_CONFIG,
)

LEVELS = ("mil", "sil", "hil")
LIMIT_SETS = ("peak", "continuous")        # the actuator's two limit sets (§4, Table 1)
BUSES = ("vcan0", "isolated", "auto")      # HIL bus choice (savgs.hil.choose_bus)
DEFAULT_CORNER = "rear"                    # the quarter car of §4 is the rear corner
SIMULATE_KEYS = ("scenario", "level", "duration_s", "limits", "passive", "savgs", "ratio", "limits_respected",
                 "energy_residual_rel", "realtime_factor")   # DESIGN.md §8 (``savgs`` and ``ratio``: not passive-only)


@dataclass(frozen=True)
class ConfigPaths:
    """The YAML files a run reads (defaults: the checkout's config/, savgs.paths)."""

    vehicle: Path = DEFAULT_VEHICLE_CONFIG         # corner geometry and masses (firmware_model.vehicle)
    actuator: Path = DEFAULT_ACTUATOR_CONFIG       # drive limit sets (sim_bridge.actuator)
    scenarios: Path = DEFAULT_SCENARIOS_CONFIG     # §4 scenarios (sim_bridge.scenarios)
    sensors: Path = DEFAULT_SENSORS_CONFIG         # sensor models (sim_bridge.sensors)
    firmware: Path = DEFAULT_FIRMWARE_CONFIG       # firmware step (firmware_model.step)
    controller: Path = DEFAULT_CONTROLLER_CONFIG   # H-inf weights the artifact is synthesised from
    sim: Path = DEFAULT_SIM_CONFIG                 # simulator node (SIL, HIL)
    daemon: Path = DEFAULT_DAEMON_CONFIG           # ECU daemon (SIL, HIL)
    bus: Path = DEFAULT_BUS_CONFIG                 # CAN bus (HIL)


@dataclass(frozen=True)
class RunRequest:
    """One scenario run, passive vs SAVGS. ``None`` means "the scenario's own" (limits,
    duration, seed); ``controller`` None means the default artifact, rebuilt when stale."""

    scenario: str
    level: str = "mil"
    limits: str | None = None
    duration_s: float | None = None
    seed: int | None = None
    passive_only: bool = False
    corner: str = DEFAULT_CORNER
    controller: Path | None = None     # controller artifact (JSON)
    bus: str = "auto"                  # HIL: vcan0 | isolated | auto
    out_dir: Path | None = None        # HIL: keep the run's files here (None: a temporary directory)
    firmware: str | None = None        # python | c (c_law); None: python at MIL, the daemon YAML's at SIL/HIL
    configs: ConfigPaths = field(default_factory=ConfigPaths)


@dataclass(frozen=True, eq=False)
class RunResult:
    """The answer to a ``RunRequest``; ``runs`` holds the MIL plant runs for figures (not in the JSON)."""

    scenario: str
    level: str
    duration_s: float
    limits: str
    passive: dict[str, float]
    limits_respected: bool
    energy_residual_rel: float
    realtime_factor: float
    savgs: dict[str, float] | None = None           # None: passive only
    ratio: dict[str, float | None] | None = None
    level_report: dict[str, Any] = field(default_factory=dict)
    runs: dict[str, mil.PlantRun] = field(default_factory=dict, repr=False)

    def to_json(self) -> dict[str, Any]:
        """The ``savgs simulate --json`` object (module docstring), keys in their shipped order."""
        obj: dict[str, Any] = {"scenario": self.scenario, "level": self.level, "duration_s": self.duration_s,
                               "limits": self.limits, "passive": self.passive, **self.level_report}
        if self.savgs is not None:
            obj.update(savgs=self.savgs, ratio=self.ratio)
        obj.update(limits_respected=self.limits_respected, energy_residual_rel=self.energy_residual_rel,
                   realtime_factor=self.realtime_factor)
        return obj


@dataclass(frozen=True, eq=False)
class ActiveRun:
    """What a level runner returns for the SAVGS run: the plant's outputs and the drive's limit
    vector (``sim_bridge.plant``), the commands sent [rad/s], wall time [s], energy residual and
    the level's own JSON keys (``RunResult.level_report``)."""

    out: Any                          # (steps, plant.OUT_SIZE) array
    dv: Any                           # plant.PlantSetup.dv of the active (unlocked) plant
    commands_rad_s: Any               # one per control cycle
    wall_s: float
    energy_residual_rel: float
    level_report: dict[str, Any]
    plant_run: mil.PlantRun | None = None   # MIL: the run itself (figures)
