"""Kinematics (eq. 3, 5, 8): analytic derivatives against finite differences, and the
paper's anchors for the rear and front corners."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model import alpha as alpha_mod
from firmware_model import geometry as geo
from firmware_model.vehicle import modal_frequencies_hz

STEP = 1e-6


def test_nominal_wheel_position_reproduces_hardpoint(rear):
    hp = rear.params.hardpoints
    wy, wz, *_ = geo.wheel_state(rear.linkage, rear.theta_lw0_rad)
    assert (wy, wz) == pytest.approx(hp.wheel_centre_w, abs=1e-12)


@pytest.mark.parametrize("travel_m", [-0.08, -0.03, 0.0, 0.04, 0.08])
def test_wheel_derivatives_match_finite_differences(rear, travel_m):
    lk = rear.linkage
    th = geo.theta_lw_from_travel(lk, travel_m)
    wy, wz, w1y, w1z, w2y, w2z = geo.wheel_state(lk, th)
    plus, minus = geo.wheel_state(lk, th + STEP), geo.wheel_state(lk, th - STEP)
    assert w1y == pytest.approx((plus[0] - minus[0]) / (2 * STEP), rel=1e-6)
    assert w1z == pytest.approx((plus[1] - minus[1]) / (2 * STEP), rel=1e-6)
    assert w2y == pytest.approx((plus[2] - minus[2]) / (2 * STEP), rel=1e-5, abs=1e-8)
    assert w2z == pytest.approx((plus[3] - minus[3]) / (2 * STEP), rel=1e-5, abs=1e-8)


@pytest.mark.parametrize(("travel_m", "offset_deg"), [(-0.05, 30.0), (0.0, 90.0), (0.05, 150.0), (0.02, 5.0)])
def test_sd_derivatives_match_finite_differences(rear, travel_m, offset_deg):
    lk = rear.linkage
    th = geo.theta_lw_from_travel(lk, travel_m)
    ts = rear.theta_sl_from_offset(offset_deg)
    length, l_lw, l_sl, l_lw_lw, l_lw_sl, l_sl_sl = geo.sd_state(lk, th, ts)
    d_lw = [geo.sd_state(lk, th + s, ts) for s in (STEP, -STEP)]
    d_sl = [geo.sd_state(lk, th, ts + s) for s in (STEP, -STEP)]
    assert l_lw == pytest.approx((d_lw[0][0] - d_lw[1][0]) / (2 * STEP), rel=1e-6)
    assert l_sl == pytest.approx((d_sl[0][0] - d_sl[1][0]) / (2 * STEP), rel=1e-5, abs=1e-10)
    assert l_lw_lw == pytest.approx((d_lw[0][1] - d_lw[1][1]) / (2 * STEP), rel=1e-5)
    assert l_lw_sl == pytest.approx((d_sl[0][1] - d_sl[1][1]) / (2 * STEP), rel=1e-5, abs=1e-9)
    assert l_sl_sl == pytest.approx((d_sl[0][2] - d_sl[1][2]) / (2 * STEP), rel=1e-5, abs=1e-9)


def test_installation_ratio_and_its_derivative(rear):
    """R_SD = dl/dz_H (eq. 3) and dR/dz_H, by finite differences in wheel travel."""
    lk, ts = rear.linkage, rear.theta_sl_nominal_rad
    step = 1e-5

    def length_at(travel):
        return geo.sd_state(lk, geo.theta_lw_from_travel(lk, travel), ts)[0]

    def r_at(travel):
        return geo.installation(lk, geo.theta_lw_from_travel(lk, travel), ts)[0]

    assert rear.r_sd == pytest.approx((length_at(step) - length_at(-step)) / (2 * step), rel=1e-7)
    assert rear.dr_dzh_per_m == pytest.approx((r_at(step) - r_at(-step)) / (2 * step), rel=1e-5)


def test_theta_min_is_maximum_extension(rear):
    lk, th = rear.linkage, rear.theta_lw0_rad
    t_min = geo.theta_sl_min(lk, th)
    lengths = [geo.sd_state(lk, th, t_min + math.radians(d))[0] for d in np.arange(-180, 180, 1.0)]
    assert int(np.argmax(lengths)) == 180  # offset 0
    assert geo.sd_state(lk, th, t_min)[2] == pytest.approx(0.0, abs=1e-15)


def test_rear_anchors(rear):
    """Acceptance: R_SD 0.55–0.57; α peak 18–21 mm/rad at 80–100 deg; zeros at 0 and 180 deg;
    ±50 mm band within ±6 %; body frequency 1.5–2.1 Hz."""
    assert 0.55 <= rear.r_sd <= 0.57
    offsets, alphas = alpha_mod.alpha_curve(rear)
    i = int(np.argmax(alphas))
    assert 0.018 <= alphas[i] <= 0.021
    assert 80.0 <= offsets[i] <= 100.0
    assert alpha_mod.alpha_zeros_deg(rear) == pytest.approx([0.0, 180.0], abs=1e-6)
    for offset in (30.0, 90.0, 150.0):
        lo, hi = alpha_mod.alpha_band(rear, 0.05, offset)
        assert max(abs(lo), abs(hi)) <= 0.06
    f_body, f_hop = modal_frequencies_hz(rear.linear_params())
    assert 1.5 <= f_body <= 2.1
    assert f_hop == pytest.approx(12.0, abs=0.5)  # DESIGN §3: Table A.4 masses give ~12 Hz


def test_front_anchors(front):
    assert front.r_sd == pytest.approx(0.60, abs=0.01)
    assert front.alpha_nominal_m_per_rad == pytest.approx(0.015 / 0.60, rel=0.03)


def test_alpha_is_r_sl_over_r_sd_at_90_deg(rear):
    """DESIGN §3: α ≈ r_SL / R_SD at 90 deg whatever the hardpoints."""
    assert alpha_mod.alpha_at_offset(rear, 0.0, 90.0) == pytest.approx(0.011 / rear.r_sd, rel=0.01)


def test_equivalent_sd_eq8_sign(rear):
    """k_eq = k R² − F_SD dR/dz_H: with dR/dz_H > 0 the equivalent spring is softer than k R²."""
    lin = rear.linear_params()
    k_r2 = rear.params.spring_stiffness_n_m * rear.r_sd ** 2
    assert rear.dr_dzh_per_m > 0
    assert lin.k_eq_n_m == pytest.approx(k_r2 - rear.sd_preload_n * rear.dr_dzh_per_m)
    assert lin.c_eq_n_s_m == pytest.approx(9940.0 * rear.r_sd ** 2)
    assert 0.02 < 1.0 - lin.k_eq_n_m / k_r2 < 0.10


def test_alpha_map_matches_exact_kinematics(rear):
    lo, hi = (rear.theta_sl_from_offset(d) for d in rear.params.sl_range_deg)
    table = alpha_mod.AlphaMap.build(rear, 41, 141, (lo, hi))
    rng = np.random.default_rng(1)
    for travel, theta in zip(rng.uniform(-0.08, 0.08, 50), rng.uniform(lo, hi, 50), strict=True):
        exact = geo.alpha_m_per_rad(rear.linkage, float(travel), float(theta))
        assert table.lookup(float(travel), float(theta)) == pytest.approx(exact, rel=2e-3)
