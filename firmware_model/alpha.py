"""α, the SL's equivalent linear-actuator gain (eq. 5): its curve, its band, its ECU map.

α(z_H, θ_SL) = −(1/R_SD) ∂l_SD/∂θ_SL maps SL speed to equivalent actuator speed
(ż_lin = α θ̇_SL). Fig. 9 plots it against Δθ_SL = θ_SL − θ_SL^(min), with the band over
±50 mm of wheel travel measured from θ_SL^(min) at the current wheel position (DESIGN §3).
Online (§4.1, eq. 24) the ECU needs α from the measured travel and SL angle every cycle; it
uses ``AlphaMap``, a bilinear table computed offline from the exact kinematics, because the
exact inversion takes a Newton loop that does not fit a 1 ms budget in Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from firmware_model import geometry as geo
from firmware_model.vehicle import CornerDesign

CURVE_STEP_DEG = 0.5
ZERO_SEARCH_MARGIN_DEG = 10.0


def alpha_at_offset(corner: CornerDesign, travel_m: float, offset_deg: float) -> float:
    """α at wheel travel z_H and Δθ_SL measured from θ_SL^(min) at that wheel position."""
    th_lw = geo.theta_lw_from_travel(corner.linkage, travel_m)
    theta = geo.theta_sl_min(corner.linkage, th_lw) + math.radians(offset_deg)
    return geo.installation(corner.linkage, th_lw, theta)[2]


def alpha_curve(corner: CornerDesign, travel_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 9: Δθ_SL grid over [0, 180] deg and α on it."""
    offsets = np.arange(0.0, 180.0 + CURVE_STEP_DEG / 2, CURVE_STEP_DEG)
    return offsets, np.array([alpha_at_offset(corner, travel_m, float(d)) for d in offsets])


def alpha_zeros_deg(corner: CornerDesign) -> list[float]:
    """Offsets where α crosses zero (SL aligned with the SD), searched over [−10, 190] deg."""
    grid = np.arange(-ZERO_SEARCH_MARGIN_DEG, 180.0 + ZERO_SEARCH_MARGIN_DEG + 1e-9, CURVE_STEP_DEG)
    values = [alpha_at_offset(corner, 0.0, float(d)) for d in grid]
    zeros = []
    for d0, d1, v0, v1 in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True):
        if v0 == 0.0:
            zeros.append(float(d0))
        elif v0 * v1 < 0.0:
            zeros.append(brentq(lambda d: alpha_at_offset(corner, 0.0, d), d0, d1, xtol=1e-10))
    return zeros


def alpha_band(corner: CornerDesign, travel_m: float, offset_deg: float) -> tuple[float, float]:
    """Relative change of α at ±travel_m against the nominal wheel position (Fig. 9 band)."""
    nominal = alpha_at_offset(corner, 0.0, offset_deg)
    return (float(alpha_at_offset(corner, -travel_m, offset_deg) / nominal - 1.0),
            float(alpha_at_offset(corner, travel_m, offset_deg) / nominal - 1.0))


@dataclass(frozen=True)
class AlphaMap:
    """Bilinear table of α over (wheel travel, absolute SL angle) for the ECU (eq. 24)."""

    travel_m: np.ndarray
    theta_sl_rad: np.ndarray
    alpha_m_per_rad: np.ndarray  # shape (len(travel_m), len(theta_sl_rad))
    # The same table as Python floats: numpy scalar arithmetic made a lookup ~30 µs, a
    # quarter of the firmware step; plain floats take ~1 µs.
    _rows: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)
    _grid: tuple[float, float, float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for table in (self.travel_m, self.theta_sl_rad, self.alpha_m_per_rad):
            table.flags.writeable = False
        n_i, n_j = self.alpha_m_per_rad.shape
        tr, th = self.travel_m, self.theta_sl_rad
        object.__setattr__(self, "_rows", tuple(tuple(row) for row in self.alpha_m_per_rad.tolist()))
        object.__setattr__(self, "_grid", (float(tr[0]), (n_i - 1) / float(tr[-1] - tr[0]),
                                           float(th[0]), (n_j - 1) / float(th[-1] - th[0])))

    def __deepcopy__(self, memo: dict[int, object]) -> AlphaMap:
        return self   # immutable: a copy of a controller (replay snapshots) shares the table

    @classmethod
    def build(cls, corner: CornerDesign, n_travel: int, n_theta: int, theta_range_rad: tuple[float, float]
              ) -> AlphaMap:
        travel = np.linspace(-corner.params.max_travel_m, corner.params.max_travel_m, n_travel)
        theta = np.linspace(theta_range_rad[0], theta_range_rad[1], n_theta)
        table = np.empty((n_travel, n_theta))
        lk = corner.linkage
        for i, z in enumerate(travel.tolist()):
            th_lw = geo.theta_lw_from_travel(lk, z)
            _, _, _, w1z, _, w2z = geo.wheel_state(lk, th_lw)
            table[i] = [geo.installation_at_wheel(lk, th_lw, t, w1z, w2z)[2] for t in theta.tolist()]
        return cls(travel, theta, table)

    def lookup(self, travel_m: float, theta_sl_rad: float) -> float:
        """Bilinear interpolation, clamped to the table's edges (pure float code)."""
        rows = self._rows
        tr0, per_travel, th0, per_theta = self._grid
        top_i, top_j = len(rows) - 1.000000001, len(rows[0]) - 1.000000001
        fi = (travel_m - tr0) * per_travel
        fj = (theta_sl_rad - th0) * per_theta
        fi = min(max(fi, 0.0), top_i)
        fj = min(max(fj, 0.0), top_j)
        i, j = int(fi), int(fj)
        di, dj = fi - i, fj - j
        row0, row1 = rows[i], rows[i + 1]
        return (1 - di) * ((1 - dj) * row0[j] + dj * row0[j + 1]) + di * ((1 - dj) * row1[j] + dj * row1[j + 1])
