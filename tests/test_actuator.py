"""Motor-gearbox actuator (§3.4): the eq. 17 small-signal corner, and limits that hold under
any command (property-based)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_bridge import actuator as act
from sim_bridge import plant

DT_S = 2.5e-4
COMMAND_PERIOD_STEPS = 4  # 1 kHz command, as the ECU sends it
SMALL_AMPLITUDE = 0.01    # Fig. 12's A_1: 1 % of the maximum speed
TOL = 1e-9


def _sine_response(setup, corner, freq_hz: float, amp_rad_s: float) -> complex:
    """SL speed / command, fitted at freq_hz on the undisturbed quarter car (as Fig. 12)."""
    x = plant.equilibrium_state(setup, corner.theta_sl_nominal_rad)
    settle_s = 0.5
    n = int((settle_s + max(1.0, 8.0 / freq_hz)) / DT_S)
    z = np.zeros(2 * n + 1)
    out = np.zeros((n, plant.OUT_SIZE))
    held = np.empty(n)
    for k in range(0, n, COMMAND_PERIOD_STEPS):
        cmd = amp_rad_s * math.sin(2 * math.pi * freq_hz * k * DT_S)
        held[k:k + COMMAND_PERIOD_STEPS] = cmd
        plant.rk4_run(x, k, min(COMMAND_PERIOD_STEPS, n - k), DT_S, z, z, z, cmd, setup.pv, setup.lk, setup.dv, out)
    t = np.arange(n) * DT_S
    keep = t > settle_s
    basis = np.c_[np.sin(2 * np.pi * freq_hz * t[keep]), np.cos(2 * np.pi * freq_hz * t[keep])]

    def phasor(y):
        a, b = np.linalg.lstsq(basis, y[keep], rcond=None)[0]
        return a + 1j * b

    return phasor(out[:, plant.OUT_W_SL]) / phasor(held)


def test_small_signal_corner_is_17_8_hz(rear, actuator_params):
    setup = plant.plant_setup(rear, actuator_params, "peak", locked=False)
    amp = SMALL_AMPLITUDE * actuator_params.max_output_speed_rad_s
    freqs = np.array([2.0, 8.0, 12.0, 15.0, 17.0, 19.0, 22.0, 26.0])
    gains_db = np.array([20 * np.log10(abs(_sine_response(setup, rear, f, amp))) for f in freqs])
    assert abs(gains_db[0]) < 0.2  # unity at low frequency
    below = np.nonzero(gains_db < -3.0)[0][0]
    f3 = np.interp(-3.0, [gains_db[below], gains_db[below - 1]], [freqs[below], freqs[below - 1]])
    print(f"measured -3 dB corner: {f3:.2f} Hz")
    assert f3 == pytest.approx(17.8, rel=0.15)


def test_large_amplitude_rolls_off_from_the_limits(rear, actuator_params):
    """Fig. 12: with continuous limits, A_3 = 0.2 loses far more gain at 15 Hz than A_1."""
    setup = plant.plant_setup(rear, actuator_params, "continuous", locked=False)
    w_max = actuator_params.max_output_speed_rad_s
    small = abs(_sine_response(setup, rear, 15.0, SMALL_AMPLITUDE * w_max))
    large = abs(_sine_response(setup, rear, 15.0, 0.2 * w_max))
    assert 20 * np.log10(large / small) < -2.0


@settings(max_examples=300, deadline=None)
@given(omega=st.floats(-40.0, 40.0), limit=st.sampled_from(["peak", "continuous"]))
def test_torque_window_respects_every_limit(actuator_params, omega, limit):
    dv = act.drive_vector(actuator_params, limit, (-1.0, 1.0))
    lo, hi = act.torque_window(dv, omega)
    lim = actuator_params.limit_sets[limit]
    assert lo <= 0.0 <= hi
    for torque in np.linspace(lo, hi, 11):
        assert abs(torque) <= lim.torque_n_m + TOL
        assert act.battery_power_w(dv, torque, omega) <= lim.power_w * (1 + TOL)
        if abs(omega) >= actuator_params.max_output_speed_rad_s:
            assert torque * omega <= TOL  # no motoring beyond the no-load speed


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(commands=st.lists(st.floats(-30.0, 30.0), min_size=5, max_size=40),
       hold_steps=st.integers(4, 200), limit=st.sampled_from(["peak", "continuous"]))
def test_limits_never_exceeded_under_any_command(rear, actuator_params, commands, hold_steps, limit):
    """Any speed-command sequence (also beyond ±ω_max): torque, power and speed stay within
    the actuator's limits on the quarter car."""
    setup = plant.plant_setup(rear, actuator_params, limit, locked=False)
    x = plant.equilibrium_state(setup, rear.theta_sl_nominal_rad)
    n = len(commands) * hold_steps
    z = np.zeros(2 * n + 1)
    out = np.zeros((n, plant.OUT_SIZE))
    for i, cmd in enumerate(commands):
        plant.rk4_run(x, i * hold_steps, hold_steps, DT_S, z, z, z, cmd, setup.pv, setup.lk, setup.dv, out)
    lim = actuator_params.limit_sets[limit]
    assert np.max(np.abs(out[:, plant.OUT_TORQUE])) <= lim.torque_n_m + TOL
    assert np.max(out[:, plant.OUT_P_BATTERY]) <= lim.power_w * (1 + TOL)
    assert np.max(np.abs(out[:, plant.OUT_W_SL])) <= actuator_params.max_output_speed_rad_s
