"""Numerical linearisation of the plant against the conventional and energy-based models:
the paper's Fig. 6 / Fig. 10 finding (§2.2.4, §2.3; issue 3 item 1).

Bound: 10 % relative gain error, the paper's own acceptability threshold for these maps
(§2.3: errors "acceptable as they remain below 10 %"). Measured here (0.1–50 Hz, SL-speed
paths, worst over frequency and outputs): the energy model stays ≤ 8.7 % over ±70 deg (≤ 10 %
from −80 to +75 deg); its floor of 5.7 % at Δθ = 0 is the static gain, where eq. 7 misses the
preload (geometric-stiffness) term of k_eq = k R² − F_SD dR/dz_H in series with the actuator
(ratio k_eq / k R² = 0.943, checked below). The conventional model is within 10 % only for
|Δθ| ≤ 20 deg and exceeds it (15–19 %) from ±30 deg on, 100–600 % at ±60–80 deg.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from firmware_model.linear_model import frequency_response
from savgs import linearisation as lin
from savgs.cli import main

BOUND_REL = 0.10                 # §2.3: the paper's "below 10 %"
ENERGY_RANGE_DEG = 70.0          # §2.3: the energy model is acceptable over ±70 deg
CONVENTIONAL_FAIL_FROM_DEG = 30.0  # §2.2.4: the nominal model fails beyond ±30 deg
CONVENTIONAL_OK_WITHIN_DEG = 20.0  # ... and is accurate near its own trim
# Road and force paths of eq. 7 against the exact linearisation at the nominal trim (complex,
# so signs and phases count): the eq. 8 k_eq/c_eq and the frame conventions must agree.
NOMINAL_DISTURBANCE_PATH_TOL = 0.02
STATIC_RATIO_TOL = 2e-3          # SL → Δl_s static-gain ratio against k_eq / k R² (scrub mass aside)
SL_PATH_PHASE_TOL_DEG = 5.0      # measured ≤ 1.7 deg; a sign slip would show as 180 deg
EQUILIBRIUM_TOL = 1e-8           # residual accelerations at trim, m/s² and rad/s²
FD_STEP_CHANGE_TOL = 1e-5        # relative change of [A B; C D] when the difference steps are halved


@pytest.fixture(scope="module")
def maps(rear, actuator_params) -> lin.ErrorMaps:
    return lin.error_maps(rear, actuator_params)


@pytest.fixture(scope="module")
def setup(rear, actuator_params):
    return lin.linear_damper_setup(rear, actuator_params)


def test_trims_are_equilibria(rear, setup):
    for off in (-80.0, 0.0, 80.0):
        trim = lin.trim_at_offset(setup, rear, off)
        s0 = np.array([*trim.x_eq[:5], 0.0])
        s_dot, _ = lin._reduced_rhs(setup, trim.x_eq, s0, np.zeros(len(lin.LIN_INPUTS)))
        assert np.max(np.abs(s_dot)) < EQUILIBRIUM_TOL


def test_linearisation_is_step_independent(rear, setup, monkeypatch):
    theta = rear.theta_sl_from_offset(lin.NOMINAL_OFFSET_DEG)
    _, coarse = lin.linearise_at(setup, theta)
    monkeypatch.setattr(lin, "FD_STEP_STATE", tuple(h / 2 for h in lin.FD_STEP_STATE))
    monkeypatch.setattr(lin, "FD_STEP_INPUT", tuple(h / 2 for h in lin.FD_STEP_INPUT))
    _, fine = lin.linearise_at(setup, theta)
    for m_coarse, m_fine in zip((coarse.a, coarse.b, coarse.c, coarse.d), (fine.a, fine.b, fine.c, fine.d),
                                strict=True):
        assert np.max(np.abs(m_coarse - m_fine)) <= FD_STEP_CHANGE_TOL * max(1.0, np.max(np.abs(m_fine)))


def test_energy_model_matches_nominal_linearisation_on_disturbance_paths(rear, setup):
    trim = lin.trim_at_offset(setup, rear, 0.0)
    omega = 2 * math.pi * lin.frequency_grid_hz()
    g_num = frequency_response(trim.model, omega)
    g_energy = frequency_response(lin.energy_model(rear, trim.alpha_m_per_rad), omega)
    for j in (lin.IN_ROAD, lin.IN_FORCE):
        err = np.abs(g_energy[:, :, j] - g_num[:, :, j]) / np.abs(g_num[:, :, j])
        assert np.max(err) < NOMINAL_DISTURBANCE_PATH_TOL
    # The SL path agrees in sign (phase within a few degrees), not only in magnitude.
    phase_deg = np.degrees(np.abs(np.angle(g_energy[:, :, lin.IN_SL] / g_num[:, :, lin.IN_SL])))
    assert np.max(phase_deg) < SL_PATH_PHASE_TOL_DEG


def test_energy_model_static_sl_gain_misses_the_preload_stiffness(rear, setup):
    """The 5.7 % floor of the energy model's SL-path error at Δθ = 0 is physics, not numerics:
    statically the wheel moves kR²/k_eq · α Δθ, eq. 7 predicts α Δθ."""
    trim = lin.trim_at_offset(setup, rear, 0.0)
    omega = np.array([2 * math.pi * lin.FREQ_MIN_HZ])
    g_num = np.abs(frequency_response(trim.model, omega))[0, :, lin.IN_SL]
    g_energy = np.abs(frequency_response(lin.energy_model(rear, trim.alpha_m_per_rad), omega))[0, :, lin.IN_SL]
    params = rear.linear_params()
    expected = params.k_eq_n_m / (rear.params.spring_stiffness_n_m * rear.r_sd ** 2)
    np.testing.assert_allclose(g_energy / g_num, expected, rtol=STATIC_RATIO_TOL)


def test_fig6_fig10_energy_model_holds_over_70_deg_where_conventional_fails_beyond_30(maps):
    off = maps.offsets_deg
    energy = lin.worst_over_frequency(maps.energy, lin.IN_SL)
    conventional = lin.worst_over_frequency(maps.conventional, lin.IN_SL)
    assert np.all(energy[np.abs(off) <= ENERGY_RANGE_DEG] <= BOUND_REL)
    assert np.all(conventional[np.abs(off) >= CONVENTIONAL_FAIL_FROM_DEG] > BOUND_REL)
    assert np.all(conventional[np.abs(off) <= CONVENTIONAL_OK_WITHIN_DEG] <= BOUND_REL)
    lo, hi = lin.accurate_range_deg(off, energy, BOUND_REL)
    assert lo <= -ENERGY_RANGE_DEG and hi >= ENERGY_RANGE_DEG
    lo, hi = lin.accurate_range_deg(off, conventional, BOUND_REL)
    assert lo > -CONVENTIONAL_FAIL_FROM_DEG and hi < CONVENTIONAL_FAIL_FROM_DEG


def test_fig6_road_and_force_paths_are_insensitive_to_sl_angle(maps):
    for err in (maps.conventional, maps.energy):
        assert np.max(err[:, :, :, lin.IN_ROAD]) <= BOUND_REL
        assert np.max(err[:, :, :, lin.IN_FORCE]) <= BOUND_REL


def test_alpha_follows_fig9(maps):
    """α (eq. 5) is positive over the sweep and peaks at the nominal 90 deg (Fig. 9)."""
    centre = int(np.argmin(np.abs(maps.offsets_deg)))
    assert int(np.argmax(maps.alpha_m_per_rad)) in (centre - 1, centre, centre + 1)
    assert np.all(maps.alpha_m_per_rad > 0.0)


def test_accurate_range_stops_at_first_excursion():
    off = np.array([-20.0, -10.0, 0.0, 10.0, 20.0])
    assert lin.accurate_range_deg(off, np.array([0.05, 0.2, 0.01, 0.02, 0.3]), 0.1) == (0.0, 10.0)
    assert all(math.isnan(v) for v in lin.accurate_range_deg(off, np.full(5, 0.5), 0.1))


def test_linearise_command_writes_maps_and_summary(tmp_path, capsys):
    assert main(["linearise", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("bound_rel", "offsets_deg", "alpha_m_per_rad", "conventional", "energy", "files"):
        assert key in report
    assert report["energy"]["sl_speed_range_within_bound_deg"][1] >= ENERGY_RANGE_DEG
    for path in report["files"].values():
        assert (tmp_path / path.split("/")[-1]).stat().st_size > 0
    data = np.load(tmp_path / "linearisation_maps.npz")
    assert data["energy_rel"].shape == (data["offsets_deg"].size, data["freqs_hz"].size, 3, 3)
    assert not list(tmp_path.glob(".*.tmp"))


def test_linearise_rejects_a_bad_bound(tmp_path, capsys):
    assert main(["linearise", "--out", str(tmp_path), "--bound", "2"]) == 2
    assert "--bound" in capsys.readouterr().err
