"""Vehicle design data (paper Table A.4) and what follows from it for one corner.

Loads ``config/vehicle.yaml`` into frozen dataclasses, validates the geometry (the four-bar
must close and the SL must fit over the configured wheel travel), and derives the design
quantities both the firmware and the simulator share: corner masses, the linkage, the
nominal SL angle, the SD preload that balances the nominal load, and the eq. 8 equivalent
linear spring-damper of the energy-based model (§2.3).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from common.config import ConfigError, bounded, build, load_yaml, read_yaml
from common.paths import config_file
from common.units import RPM_TO_RAD_S
from firmware_model import geometry as geo
from firmware_model.linear_model import LinearCornerParams

CornerName = Literal["rear", "front"]
DEFAULT_VEHICLE_PATH = config_file("vehicle.yaml")
DEFAULT_ACTUATOR_PATH = config_file("actuator.yaml")
GEOMETRY_CHECK_POINTS = 41  # wheel-travel samples at which the linkage is validated


@dataclass(frozen=True)
class Hardpoints:
    lower_inner_a: tuple[float, float]
    lower_outer_b: tuple[float, float]
    upper_inner_c: tuple[float, float]
    upper_outer_d: tuple[float, float]
    wheel_centre_w: tuple[float, float]
    sd_lower_e: tuple[float, float]
    sl_pivot_g: tuple[float, float]


@dataclass(frozen=True)
class DamperMap:
    """Piecewise-linear damper: force (compression +) against compression speed, at the damper."""

    compression_low_n_s_m: float = bounded(gt=0, unit="N s/m")
    compression_knee_m_s: float = bounded(gt=0, unit="m/s")
    compression_high_n_s_m: float = bounded(ge=0, unit="N s/m")
    rebound_low_n_s_m: float = bounded(gt=0, unit="N s/m")
    rebound_knee_m_s: float = bounded(gt=0, unit="m/s")
    rebound_high_n_s_m: float = bounded(ge=0, unit="N s/m")

    def as_array(self) -> np.ndarray:
        return np.array([self.compression_low_n_s_m, self.compression_knee_m_s, self.compression_high_n_s_m,
                         self.rebound_low_n_s_m, self.rebound_knee_m_s, self.rebound_high_n_s_m])


@dataclass(frozen=True)
class CornerParams:
    axle_weight_fraction: float = bounded(gt=0, lt=1)
    unsprung_mass_kg: float = bounded(gt=0, unit="kg")
    spring_stiffness_n_m: float = bounded(gt=0, unit="N/m")
    tyre_stiffness_n_m: float = bounded(gt=0, unit="N/m")
    tyre_damping_n_s_m: float = bounded(ge=0, unit="N s/m")
    sl_length_m: float = bounded(gt=0, unit="m")
    nominal_offset_deg: float = bounded(gt=0, lt=180, unit="deg")
    max_travel_m: float = bounded(gt=0, le=0.3, unit="m")
    hardpoints: Hardpoints
    damper: DamperMap
    sl_range_deg: tuple[float, float] = (20.0, 160.0)
    # Best linear fit of this corner's damper map at the damper (§2.2.1); None: the vehicle's.
    linear_damping_n_s_m: float | None = bounded(gt=0, unit="N s/m", default=None)

    def __post_init__(self) -> None:
        lo, hi = self.sl_range_deg
        if not 0.0 <= lo < self.nominal_offset_deg < hi <= 180.0:
            raise ValueError(f"sl_range_deg: need 0 <= {lo} < nominal_offset_deg {self.nominal_offset_deg} "
                             f"< {hi} <= 180")


@dataclass(frozen=True)
class VehicleParams:
    gravity_m_s2: float = bounded(gt=0, unit="m/s^2")
    total_mass_kg: float = bounded(gt=0, unit="kg")
    sprung_mass_kg: float = bounded(gt=0, unit="kg")
    linear_damping_n_s_m: float = bounded(gt=0, unit="N s/m")
    corners: dict[str, CornerParams] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.sprung_mass_kg >= self.total_mass_kg:
            raise ValueError(f"sprung_mass_kg: {self.sprung_mass_kg} must be below total_mass_kg "
                             f"{self.total_mass_kg}")


@dataclass(frozen=True)
class CornerDesign:
    """One corner's derived design data at nominal equilibrium (SL at θ_min + offset)."""

    name: str
    params: CornerParams
    gravity_m_s2: float
    sprung_mass_kg: float
    unsprung_mass_kg: float
    linkage: np.ndarray
    theta_lw0_rad: float
    theta_sl_min0_rad: float
    theta_sl_nominal_rad: float
    sd_length0_m: float
    sd_preload_n: float
    r_sd: float
    dr_dzh_per_m: float
    alpha_nominal_m_per_rad: float
    linear_damping_n_s_m: float

    @property
    def static_tyre_load_n(self) -> float:
        return (self.sprung_mass_kg + self.unsprung_mass_kg) * self.gravity_m_s2

    def theta_sl_from_offset(self, offset_deg: float) -> float:
        """Absolute SL angle at offset Δθ from θ_SL^(min) at the nominal wheel position."""
        return self.theta_sl_min0_rad + math.radians(offset_deg)

    def linear_params(self) -> LinearCornerParams:
        """Energy-based linear model parameters (eq. 7, 8) at the nominal trim."""
        k_eq, c_eq = geo.equivalent_sd(self.params.spring_stiffness_n_m, self.linear_damping_n_s_m,
                                       self.sd_preload_n, self.r_sd, self.dr_dzh_per_m)
        return LinearCornerParams(sprung_mass_kg=self.sprung_mass_kg, unsprung_mass_kg=self.unsprung_mass_kg,
                                  k_eq_n_m=k_eq, c_eq_n_s_m=c_eq,
                                  tyre_stiffness_n_m=self.params.tyre_stiffness_n_m,
                                  tyre_damping_n_s_m=self.params.tyre_damping_n_s_m)


def modal_frequencies_hz(lin: LinearCornerParams) -> tuple[float, float]:
    """Undamped body and wheel-hop frequencies of the two-mass model with k_eq and k_t."""
    mass = np.diag([lin.sprung_mass_kg, lin.unsprung_mass_kg])
    stiffness = np.array([[lin.k_eq_n_m, -lin.k_eq_n_m], [-lin.k_eq_n_m, lin.k_eq_n_m + lin.tyre_stiffness_n_m]])
    omega_sq = np.sort(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)
    return float(math.sqrt(omega_sq[0]) / (2 * math.pi)), float(math.sqrt(omega_sq[1]) / (2 * math.pi))


def load_vehicle(path: str | Path = DEFAULT_VEHICLE_PATH) -> VehicleParams:
    vehicle = load_yaml(VehicleParams, path)
    for name, corner in vehicle.corners.items():
        _validate_linkage(str(path), f"corners.{name}", corner)
    return vehicle


def _linkage_of(corner: CornerParams) -> np.ndarray:
    hp = corner.hardpoints
    return geo.make_linkage(hp.lower_inner_a, hp.lower_outer_b, hp.upper_inner_c, hp.upper_outer_d,
                            hp.wheel_centre_w, hp.sd_lower_e, hp.sl_pivot_g, corner.sl_length_m)


def _validate_linkage(source: str, where: str, corner: CornerParams) -> None:
    """The four-bar must close, z_H must be monotonic and the SL must be shorter than the SD
    gap over the whole wheel-travel range."""
    lk = _linkage_of(corner)
    a, b, c = lk[geo.LK_LW_LEN], lk[geo.LK_UPRIGHT_LEN], lk[geo.LK_UW_LEN]
    if min(a, b, c) <= 0.0:
        raise ConfigError(source, f"{where}.hardpoints", "wishbone or upright of zero length")
    for travel in np.linspace(-corner.max_travel_m, corner.max_travel_m, GEOMETRY_CHECK_POINTS):
        th = geo.theta_lw_from_travel(lk, float(travel))
        wy, wz, _, w1z, _, _ = geo.wheel_state(lk, th)
        if not (math.isfinite(wz) and abs(wz - lk[geo.LK_W_Z0] - travel) < 1e-9 and abs(w1z) > 1e-6):
            raise ConfigError(source, f"{where}.max_travel_m",
                              f"the double wishbone does not reach {travel * 1e3:+.0f} mm of wheel travel")
        ang = th + lk[geo.LK_E_ANGLE]
        ey = lk[geo.LK_A_Y] + lk[geo.LK_E_RADIUS] * math.cos(ang)
        ez = lk[geo.LK_A_Z] + lk[geo.LK_E_RADIUS] * math.sin(ang)
        gap = math.hypot(lk[geo.LK_G_Y] - ey, lk[geo.LK_G_Z] - ez)
        if corner.sl_length_m >= gap:
            raise ConfigError(source, f"{where}.sl_length_m",
                              f"{corner.sl_length_m} m is not shorter than the SD gap E-G ({gap:.4f} m at "
                              f"{travel * 1e3:+.0f} mm travel): the SL would cross the SD eye")


def corner_design(vehicle: VehicleParams, name: str) -> CornerDesign:
    if name not in vehicle.corners:
        raise ConfigError("vehicle", f"corners.{name}", f"no such corner (have: {', '.join(vehicle.corners)})")
    corner = vehicle.corners[name]
    lk = _linkage_of(corner)
    th_lw0 = float(lk[geo.LK_THETA_LW0])
    th_min0 = geo.theta_sl_min(lk, th_lw0)
    th_nom = th_min0 + math.radians(corner.nominal_offset_deg)
    r_sd, dr_dzh, alpha = geo.installation(lk, th_lw0, th_nom)
    m_s = vehicle.sprung_mass_kg * corner.axle_weight_fraction / 2.0
    # Static balance of the wheel coordinate: F_SD R_SD = m_s g (tyre carries m_s + m_u).
    preload = m_s * vehicle.gravity_m_s2 / r_sd
    return CornerDesign(name=name, params=corner, gravity_m_s2=vehicle.gravity_m_s2, sprung_mass_kg=m_s,
                        unsprung_mass_kg=corner.unsprung_mass_kg, linkage=lk, theta_lw0_rad=th_lw0,
                        theta_sl_min0_rad=th_min0, theta_sl_nominal_rad=th_nom,
                        sd_length0_m=geo.sd_state(lk, th_lw0, th_nom)[0], sd_preload_n=preload,
                        r_sd=r_sd, dr_dzh_per_m=dr_dzh, alpha_nominal_m_per_rad=alpha,
                        linear_damping_n_s_m=(vehicle.linear_damping_n_s_m if corner.linear_damping_n_s_m is None
                                              else corner.linear_damping_n_s_m))


@dataclass(frozen=True)
class _SpeedRating:
    max_output_speed_rpm: float = bounded(gt=0, unit="rpm")   # Table A.4: 137 rpm


def load_max_sl_speed_rad_s(path: str | Path = DEFAULT_ACTUATOR_PATH) -> float:
    """The SL's maximum output speed (rad/s) from the actuator file, its one place (Table A.4).
    The firmware and the daemon clamp to it; the simulator's drive model reads the same key."""
    data = _actuator_keys(path, ("max_output_speed_rpm",), read_yaml(path))
    return build(_SpeedRating, data, str(path)).max_output_speed_rpm * RPM_TO_RAD_S


def _actuator_keys(path: str | Path, keys: tuple[str, ...], data: Any, where: str = "") -> dict[str, Any]:
    """``keys`` of ``data``, the actuator file's mapping at ``where`` (the whole file by default); a
    missing one is a ConfigError naming it (the firmware reads only what it needs of the file)."""
    if not isinstance(data, dict):
        raise ConfigError(str(path), where, "must be a mapping" if not where else "missing")
    for key in keys:
        if key not in data:
            raise ConfigError(str(path), f"{where}.{key}" if where else key, "missing")
    return {k: data[k] for k in keys}


@dataclass(frozen=True)
class _AccelRating:
    gear_ratio: float = bounded(gt=0)
    rotor_inertia_kg_m2: float = bounded(gt=0, unit="kg m^2")
    link_inertia_kg_m2: float = bounded(ge=0, unit="kg m^2")
    torque_n_m: float = bounded(gt=0, unit="N m")


def load_max_sl_accel_rad_s2(path: str | Path = DEFAULT_ACTUATOR_PATH, limit_set: str = "peak") -> float:
    """The SL's largest angular acceleration (rad/s²) from the actuator file: the limit set's torque
    over the SL-side inertia N² J_rotor + J_link, with no load (an upper bound of what the drive can
    do; the daemon slew-limits its speed command to it, since a faster change cannot be followed)."""
    data = read_yaml(path)
    inertia = _actuator_keys(path, ("gear_ratio", "rotor_inertia_kg_m2", "link_inertia_kg_m2"), data)
    sets = data.get("limit_sets")
    chosen = sets.get(limit_set) if isinstance(sets, dict) else None
    torque = _actuator_keys(path, ("torque_n_m",), chosen, f"limit_sets.{limit_set}")
    r = build(_AccelRating, {**inertia, **torque}, str(path))
    return r.torque_n_m / (r.gear_ratio ** 2 * r.rotor_inertia_kg_m2 + r.link_inertia_kg_m2)
