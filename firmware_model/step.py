"""The per-cycle controller step the ECU runs: pure, no I/O, no clock (§4.1, eq. 23–24).

Each cycle, from the four measurements (sprung and unsprung accelerometers, LVDT, encoder):

1. condition them into the synthesis measurements y = [Δl̇_s, z̈_u, z̈_s, e] (eq. 14):
   Δl̇_s by a band-limited differentiator of the LVDT reading (Tustin of s/(s/ω_d + 1)),
   e = (z_lin^(max)/(π/2))·(θ_e − θ_SL) per eq. 23 (the 200 Hz filter of eq. 23 is the
   encoder node's own measurement filter, so it is not applied twice);
2. one stacked matrix-vector product [x⁺; u] = [A B; C D]·[x; y] (Tustin adds feedthrough,
   so u uses the current y before x is updated — DESIGN §4);
3. α from the measured travel and SL angle through the offline α map (eq. 5), clamped to
   ≥ 0.001 m/rad (§4.1), and θ̇*_SL = u/α (eq. 24);
4. clamp θ̇*_SL to the actuator's speed and to the SL angle range.

``dtype`` selects float64 or float32 arithmetic for the controller state and matrices
(what a single-precision ECU would run); a test bounds their difference.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from common.config import ConfigError, bounded, build, read_yaml
from common.paths import config_file
from firmware_model.alpha import AlphaMap
from firmware_model.artifact import ControllerArtifact, controller_config_hash, load_artifact
from firmware_model.vehicle import (
    DEFAULT_ACTUATOR_PATH,
    DEFAULT_VEHICLE_PATH,
    CornerDesign,
    corner_design,
    load_max_sl_speed_rad_s,
    load_vehicle,
)

DEFAULT_FIRMWARE_PATH = config_file("firmware.yaml")
DEFAULT_CONTROLLER_CONFIG = config_file("controller.yaml")
# Relative to the working directory, as `savgs synth [--corner front]` writes them.
DEFAULT_ARTIFACT = "out/controller.json"
DEFAULT_ARTIFACTS = {"rear": DEFAULT_ARTIFACT, "front": "out/controller_front.json"}


class ControlInputs(NamedTuple):
    """One cycle's measurements as they arrive on the wire (DBC units and signs)."""

    sprung_acc_m_s2: float      # z̈_s, z down
    unsprung_acc_m_s2: float    # z̈_u, z down
    deflection_m: float         # Δl_s = z_H, extension positive, zero at nominal ride height
    sl_angle_rad: float         # encoder: θ_SL − θ_SL^(min) at nominal, in [0, 2π)


@dataclass(frozen=True)
class FirmwareParams:
    alpha_min_m_per_rad: float = bounded(gt=0, unit="m/rad")
    lvdt_derivative_cutoff_hz: float = bounded(gt=0, unit="Hz")
    max_sl_speed_rad_s: float = bounded(gt=0, unit="rad/s")   # not in the file: actuator.yaml's limit
    alpha_map_travel_points: int = bounded(ge=2)
    alpha_map_angle_points: int = bounded(ge=2)
    dtype: str = "float64"

    def __post_init__(self) -> None:
        if self.dtype not in ("float64", "float32"):
            raise ValueError(f"dtype: must be float64 or float32, got {self.dtype!r}")


def load_firmware_params(path: str | Path = DEFAULT_FIRMWARE_PATH,
                         actuator: str | Path = DEFAULT_ACTUATOR_PATH) -> FirmwareParams:
    """config/firmware.yaml, with the SL speed limit from the actuator's file (its one place)."""
    data = read_yaml(path)
    if isinstance(data, dict) and "max_sl_speed_rad_s" in data:
        raise ConfigError(str(path), "max_sl_speed_rad_s", f"set by {actuator} (max_output_speed_rpm), not here")
    speed = load_max_sl_speed_rad_s(actuator)
    return build(FirmwareParams, {**data, "max_sl_speed_rad_s": speed} if isinstance(data, dict) else data, str(path))


class StepOutput(NamedTuple):
    sl_speed_cmd_rad_s: float
    zlin_speed_cmd_m_s: float
    alpha_m_per_rad: float
    clamped: bool


class StepConstants(NamedTuple):
    """Every constant the step computes with, exactly as it holds them (for code generators)."""

    stacked: np.ndarray               # [[A, B], [C, D]] in the step's dtype
    n_states: int
    deriv_a: float                    # LVDT differentiator y[k] = a y[k-1] + b (x[k] − x[k-1])
    deriv_b_per_s: float
    error_scale_m_per_rad: float      # eq. 23
    alpha_min_m_per_rad: float        # §4.1
    speed_max_rad_s: float
    theta_sl_min0_rad: float          # encoder angle → absolute θ_SL for the α map
    angle_lo_rad: float               # SL angle range (encoder angle)
    angle_hi_rad: float
    alpha_map: AlphaMap


class FirmwareController:
    """The discretised H-inf controller with its measurement conditioning and eq. 24."""

    def __init__(self, artifact: ControllerArtifact, corner: CornerDesign, params: FirmwareParams) -> None:
        dtype = np.float32 if params.dtype == "float32" else np.float64
        self._stacked = artifact.stacked.astype(dtype)
        self._n = artifact.order
        self._xy = np.zeros(self._n + artifact.discrete.n_inputs, dtype=dtype)
        self._out = np.zeros(self._n + artifact.discrete.n_outputs, dtype=dtype)
        self._rate_hz = artifact.rate_hz
        self._theta_min0 = corner.theta_sl_min0_rad
        lo_deg, hi_deg = corner.params.sl_range_deg
        self._offset_lo_rad, self._offset_hi_rad = math.radians(lo_deg), math.radians(hi_deg)
        # eq. 23: z_lin^(max)/(π/2) is the SL angle → equivalent displacement scale, ≈ α at 90 deg.
        self._error_scale_m_per_rad = corner.alpha_nominal_m_per_rad
        self._alpha_min = params.alpha_min_m_per_rad
        self._speed_max = params.max_sl_speed_rad_s
        self._alpha_map = AlphaMap.build(corner, params.alpha_map_travel_points, params.alpha_map_angle_points,
                                         (corner.theta_sl_from_offset(0.0), corner.theta_sl_from_offset(180.0)))
        # Tustin of ω_d s/(s + ω_d) at the controller rate: y[k] = a y[k-1] + b (x[k] − x[k-1]).
        w_d = 2.0 * math.pi * params.lvdt_derivative_cutoff_hz
        two_fs = 2.0 * self._rate_hz
        self._deriv_a = (two_fs - w_d) / (two_fs + w_d)
        self._deriv_b = two_fs * w_d / (two_fs + w_d)
        self._last_deflection = 0.0
        self._deflection_rate = 0.0

    @property
    def rate_hz(self) -> float:
        return self._rate_hz

    @property
    def max_speed_rad_s(self) -> float:
        return self._speed_max

    def constants(self) -> StepConstants:
        """The step's constants (read-only view) for a generated twin of this step."""
        return StepConstants(self._stacked, self._n, self._deriv_a, self._deriv_b, self._error_scale_m_per_rad,
                             self._alpha_min, self._speed_max, self._theta_min0, self._offset_lo_rad,
                             self._offset_hi_rad, self._alpha_map)

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None:
        """Zero the controller state and prime the differentiator with the current reading."""
        self._xy[:] = 0.0
        self._last_deflection = inputs.deflection_m
        self._deflection_rate = 0.0

    def alpha(self, deflection_m: float, sl_angle_rad: float) -> float:
        """α (eq. 5) from measured travel and encoder angle, clamped at alpha_min (§4.1)."""
        a = self._alpha_map.lookup(deflection_m, self._theta_min0 + sl_angle_rad)
        return a if a > self._alpha_min else self._alpha_min

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
        """SL speed command for this cycle, rad/s, within the actuator's limits."""
        return self.step_detail(inputs, exo_angle_rad).sl_speed_cmd_rad_s

    def step_detail(self, inputs: ControlInputs, exo_angle_rad: float) -> StepOutput:
        n = self._n
        xy = self._xy
        d = inputs.deflection_m
        self._deflection_rate = self._deriv_a * self._deflection_rate + self._deriv_b * (d - self._last_deflection)
        self._last_deflection = d
        angle = inputs.sl_angle_rad
        xy[n] = self._deflection_rate
        xy[n + 1] = inputs.unsprung_acc_m_s2
        xy[n + 2] = inputs.sprung_acc_m_s2
        xy[n + 3] = self._error_scale_m_per_rad * (exo_angle_rad - angle)
        out = np.dot(self._stacked, xy, out=self._out)
        xy[:n] = out[:n]
        u = float(out[n])
        alpha = self.alpha(d, angle)
        cmd = u / alpha
        limited = cmd
        if limited > self._speed_max:
            limited = self._speed_max
        elif limited < -self._speed_max:
            limited = -self._speed_max
        # Angle range: never drive further out of [lo, hi].
        if (angle >= self._offset_hi_rad and limited > 0.0) or (angle <= self._offset_lo_rad and limited < 0.0):
            limited = 0.0
        return StepOutput(limited, u, alpha, limited != cmd)


def load_control_law(axle: str = "rear", artifact: str | None = None, vehicle: str = str(DEFAULT_VEHICLE_PATH),
                     firmware: str = str(DEFAULT_FIRMWARE_PATH), actuator: str = str(DEFAULT_ACTUATOR_PATH),
                     controller_config: str = str(DEFAULT_CONTROLLER_CONFIG),
                     artifacts: Mapping[str, str] | None = None) -> FirmwareController:
    """The firmware as the daemon flashes it for one corner of ``axle`` (``control_law.factory``
    in config/daemon.yaml): the axle's artifact (``artifact``, else ``artifacts[axle]``, else
    ``DEFAULT_ARTIFACTS[axle]``), refused if corrupt or stale against the controller and vehicle
    YAML, plus the axle's design data."""
    if artifact is None and artifacts is not None:
        artifact = artifacts.get(axle)
    if artifact is None:
        if axle not in DEFAULT_ARTIFACTS:
            raise ValueError(f"no default controller artifact for axle {axle!r} "
                             f"(known: {', '.join(DEFAULT_ARTIFACTS)})")
        artifact = DEFAULT_ARTIFACTS[axle]
    expected = controller_config_hash(controller_config, vehicle, axle)
    design = corner_design(load_vehicle(vehicle), axle)
    return FirmwareController(load_artifact(artifact, expected), design, load_firmware_params(firmware, actuator))
