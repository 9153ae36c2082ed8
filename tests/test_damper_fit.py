"""§2.2.1: the PSD-based best linear fit of the configured nonlinear damper (rear ≈ 9940 N s/m, the front its own)."""

from __future__ import annotations

import pytest

from savgs.damper_fit import fit_linear_damping
from sim_bridge.scenarios import load_scenarios
from tests.conftest import CONFIG

PAPER_FIT_N_S_M = 9940.0
FIT_DURATION_S = 60.0


def test_best_linear_fit_matches_paper(rear, actuator_params):
    scenarios = load_scenarios(CONFIG / "scenarios.yaml")
    fit = fit_linear_damping(rear, actuator_params, [scenarios[n] for n in ("road_a", "road_b", "road_c")],
                             FIT_DURATION_S)
    print(f"best linear damping {fit.damping_n_s_m:.0f} N s/m")
    assert fit.damping_n_s_m == pytest.approx(PAPER_FIT_N_S_M, rel=0.10)
    assert fit.freqs_hz.size == 200 and fit.freqs_hz[0] == pytest.approx(0.3) and fit.freqs_hz[-1] == pytest.approx(50)


def test_front_linear_damping_is_its_own_maps_fit(front, actuator_params):
    """The paper fits the rear damper only; the front's configured linear coefficient is the same
    §2.2.1 fit applied to the front map (config/vehicle.yaml), not the rear's 9940 N s/m."""
    scenarios = load_scenarios(CONFIG / "scenarios.yaml")
    fit = fit_linear_damping(front, actuator_params, [scenarios[n] for n in ("road_a", "road_b", "road_c")],
                             FIT_DURATION_S)
    assert fit.damping_n_s_m == pytest.approx(front.linear_damping_n_s_m, rel=0.02)
    assert front.linear_damping_n_s_m < 0.7 * PAPER_FIT_N_S_M
