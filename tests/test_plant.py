"""Nonlinear quarter car (§2.1): statics, the energy balance, the passive bump anchor."""

from __future__ import annotations

import numpy as np
import pytest

from savgs import mil
from sim_bridge import plant
from sim_bridge.scenarios import load_scenario, scenario_inputs
from tests.conftest import CONFIG

DT_S = 2.5e-4


def _flat(n):
    z = np.zeros(2 * n + 1)
    return z, z, z


@pytest.mark.parametrize("locked", [True, False])
def test_equilibrium_stays_at_rest(rear, actuator_params, locked):
    setup = plant.plant_setup(rear, actuator_params, "peak", locked=locked)
    theta = rear.theta_sl_nominal_rad if locked else rear.theta_sl_from_offset(120.0)
    x = plant.equilibrium_state(setup, theta)
    n = 4000
    out = np.zeros((n, plant.OUT_SIZE))
    plant.rk4_run(x, 0, n, DT_S, *_flat(n), 0.0, setup.pv, setup.lk, setup.dv, out)
    assert np.max(np.abs(out[:, plant.OUT_ZS_ACC])) < 1e-8
    assert out[-1, plant.OUT_TYRE_FORCE] == pytest.approx(rear.static_tyre_load_n, rel=1e-10)
    assert x[plant.X_TH_SL] == pytest.approx(theta, abs=1e-9)


def test_holding_torque_is_eq2(rear, actuator_params):
    """At rest the drive holds T_G = −F_SD ∂l_SD/∂θ_SL (eq. 2); at 90 deg ≈ F_SD r_SL."""
    setup = plant.plant_setup(rear, actuator_params, "peak", locked=False)
    x = plant.equilibrium_state(setup, rear.theta_sl_nominal_rad)
    n = 40
    out = np.zeros((n, plant.OUT_SIZE))
    plant.rk4_run(x, 0, n, DT_S, *_flat(n), 0.0, setup.pv, setup.lk, setup.dv, out)
    assert out[-1, plant.OUT_TORQUE] == pytest.approx(rear.sd_preload_n * rear.params.sl_length_m, rel=0.02)


@pytest.fixture(scope="module")
def bump_inputs():
    return scenario_inputs(load_scenario(CONFIG / "scenarios.yaml", "bump"), DT_S)


def test_passive_bump_peak_acceleration(rear, actuator_params, bump_inputs):
    """§4.2.1: the passive car peaks at ~7.4 m/s² over the 5 cm / 2 m bump at 20 km/h (±10 %)."""
    run = mil.run_passive(rear, actuator_params, bump_inputs)
    peak = np.max(np.abs(run.out[:, plant.OUT_ZS_ACC]))
    assert peak == pytest.approx(7.4, rel=0.10)


@pytest.mark.parametrize("scenario", ["bump", "road_c"])
def test_energy_balance_passive(rear, actuator_params, scenario):
    inputs = scenario_inputs(load_scenario(CONFIG / "scenarios.yaml", scenario), DT_S)
    run = mil.run_passive(rear, actuator_params, inputs)
    assert run.energy_residual_rel() <= 1e-6
    # the balance is not trivially zero: real energy flowed
    assert plant.energy_residual(run.setup, run.x_start, run.x_end)[1] > 100.0


def test_energy_balance_active_with_moving_sl(rear, actuator_params, bump_inputs):
    """SL driven back and forth while crossing the bump: drive work enters the balance."""
    setup = plant.plant_setup(rear, actuator_params, "peak", locked=False)
    x = plant.equilibrium_state(setup, rear.theta_sl_nominal_rad)
    x0 = x.copy()
    n = (bump_inputs.time_s.size - 1) // 2
    out = np.zeros((n, plant.OUT_SIZE))
    h, hd, f = mil.plant_arrays(bump_inputs)
    block = 400
    for k in range(0, n, block):
        cmd = 3.0 * np.sin(2 * np.pi * 1.5 * k * DT_S)
        plant.rk4_run(x, k, min(block, n - k), DT_S, h, hd, f, cmd, setup.pv, setup.lk, setup.dv, out)
    residual, flow = plant.energy_residual(setup, x0, x)
    assert abs(x[plant.X_W_DRIVE] - x0[plant.X_W_DRIVE]) > 1.0
    assert abs(residual) / flow <= 1e-6


def test_energy_balance_detects_a_wrong_model(rear, actuator_params, bump_inputs):
    """The check has teeth: mid-bump, with the masses moving, a stored energy computed with an
    unsprung mass 0.1 % off leaves a residual orders of magnitude above the true one."""
    setup = plant.plant_setup(rear, actuator_params, "peak", locked=True)
    x = plant.equilibrium_state(setup, rear.theta_sl_nominal_rad)
    x0 = x.copy()
    n_mid = int(2.2 / DT_S)  # on the bump (lead-in 11 m at 5.56 m/s)
    out = np.zeros((n_mid, plant.OUT_SIZE))
    plant.rk4_run(x, 0, n_mid, DT_S, *mil.plant_arrays(bump_inputs), 0.0, setup.pv, setup.lk, setup.dv, out)
    residual, flow = plant.energy_residual(setup, x0, x)
    wrong = setup.pv.copy()
    wrong[plant.PV_MU] *= 1.001
    de_wrong = plant.stored_energy_j(x, wrong, setup.lk, setup.dv) - plant.stored_energy_j(x0, wrong, setup.lk,
                                                                                          setup.dv)
    d = x - x0
    work = d[plant.X_W_TYRE] + d[plant.X_W_EXT] + d[plant.X_W_DRIVE] - d[plant.X_D_DAMPER] - d[plant.X_D_GEAR]
    assert abs(residual) / flow <= 1e-6
    assert abs(de_wrong - work) / flow > 1e-5


def test_tyre_never_pulls(rear, actuator_params):
    inputs = scenario_inputs(load_scenario(CONFIG / "scenarios.yaml", "road_c"), DT_S, duration_s=20.0)
    run = mil.run_passive(rear, actuator_params, inputs)
    force = run.out[:, plant.OUT_TYRE_FORCE]
    assert force.min() >= 0.0
    assert (force == 0.0).any()  # road C at 100 km/h lifts the passive wheel off (§4.2.2)


def test_damper_map_continuous_and_piecewise(rear, actuator_params):
    setup = plant.plant_setup(rear, actuator_params, "peak", locked=True)
    d = rear.params.damper
    f = plant._damper_force
    for knee, low, high in ((d.compression_knee_m_s, d.compression_low_n_s_m, d.compression_high_n_s_m),
                            (-d.rebound_knee_m_s, d.rebound_low_n_s_m, d.rebound_high_n_s_m)):
        eps = 1e-9
        assert f(setup.pv, knee - np.sign(knee) * eps) == pytest.approx(f(setup.pv, knee + np.sign(knee) * eps),
                                                                        abs=1e-4)
        assert f(setup.pv, 0.5 * knee) == pytest.approx(low * 0.5 * knee)
        assert f(setup.pv, 2 * knee) - f(setup.pv, knee) == pytest.approx(high * knee)
