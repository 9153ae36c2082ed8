"""The full car of §4.3: design data and its validation, the plant (statics, energy balance, the
quarter car it must reduce to), the roads under the four tyres, and the MIL runner."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import signal

from common.config import ConfigError
from firmware_model.full_car import axle_artifact, load_full_car, pitch_dynamic_index
from savgs import full_car_mil as fcm
from savgs import mil
from sim_bridge import full_car_plant as fc
from sim_bridge import plant
from sim_bridge.full_car_roads import full_car_inputs
from sim_bridge.scenarios import load_scenario, scenario_inputs
from tests.conftest import CONFIG, REPO

DT_S = 2.5e-4
SCENARIOS = str(CONFIG / "scenarios.yaml")
TEETH_CHECK_S = 2.6  # bump scenario: front wheels off the bump, rear wheels on it


@pytest.fixture(scope="module")
def car():
    return load_full_car(CONFIG / "full_car.yaml")


def _zeros(n):
    return np.zeros((2 * n + 1, fc.N_CORNERS))


def _integrate(setup, x, n, height=None, rate=None):
    out_c = np.zeros((n, fc.N_CORNERS, plant.OUT_SIZE))
    out_b = np.zeros((n, fc.BODY_OUT_SIZE))
    h = _zeros(n) if height is None else height
    hd = _zeros(n) if rate is None else rate
    fc.rk4_run(x, 0, n, DT_S, h, hd, np.zeros(fc.N_CORNERS), setup.bv, setup.jac, setup.pv, setup.lk, setup.dv,
               out_c, out_b)
    return out_c, out_b


# --- design data -------------------------------------------------------------------------------

def test_design_places_the_table_a4_car(car):
    """Axle loads balance the body about its CM (43/57 split), the wheelbase is 2.6 m, and the
    actuators add their point-mass inertia at the SL pivots."""
    by = {c.name: c for c in car.corners}
    assert by["FL"].x_m - by["RL"].x_m == pytest.approx(2.6)
    moment = sum(c.design.sprung_mass_kg * c.x_m for c in car.corners)
    assert abs(moment) < 1e-9
    assert sum(c.design.sprung_mass_kg for c in car.corners) == pytest.approx(1325.0)
    assert by["FL"].y_m == -by["FR"].y_m == pytest.approx(0.78)
    assert pitch_dynamic_index(car) == pytest.approx(1.0, abs=1e-3)
    assert car.pitch_inertia_kg_m2 > car.params.body_pitch_inertia_kg_m2 + 4 * 6.0 * 1.1 ** 2


def _ride_damping_ratio(design) -> float:
    """Body-mode damping ratio at the damper map's low-speed slope: c R_SD² / 2 sqrt(k_eq m_s)."""
    lin = design.linear_params()
    c_wheel = design.params.damper.compression_low_n_s_m * design.r_sd ** 2
    return c_wheel / (2.0 * np.sqrt(lin.k_eq_n_m * lin.sprung_mass_kg))


def test_front_and_rear_are_damped_alike(car):
    """The front damper is the rear map scaled to the rear's ride damping ratio (vehicle.yaml):
    with the rear map unscaled, the front's larger R_SD on its lighter corner damps it 1.6x more."""
    front, rear = (car.axle_corners(a)[0].design for a in ("front", "rear"))
    assert _ride_damping_ratio(front) == pytest.approx(_ride_damping_ratio(rear), rel=1e-3)
    assert front.params.damper.rebound_high_n_s_m / front.params.damper.compression_high_n_s_m == pytest.approx(
        rear.params.damper.rebound_high_n_s_m / rear.params.damper.compression_high_n_s_m)
    assert front.linear_damping_n_s_m < rear.linear_damping_n_s_m   # its own §2.2.1 fit, not the rear's


def _full_car_copy(tmp_path: Path, edit, vehicle_edit=None) -> Path:
    data = yaml.safe_load((CONFIG / "full_car.yaml").read_text())
    vehicle = CONFIG / "vehicle.yaml"
    if vehicle_edit is not None:
        vdata = yaml.safe_load(vehicle.read_text())
        vehicle_edit(vdata)
        vehicle = tmp_path / "vehicle.yaml"
        vehicle.write_text(yaml.safe_dump(vdata))
    data["corner_data"] = str(vehicle)
    for axle in data["axles"].values():
        axle["controller_config"] = str(CONFIG / "controller.yaml")
    edit(data)
    path = tmp_path / "full_car.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "savgs", *args], capture_output=True, text=True,
                          timeout=300, cwd=REPO)


def test_missing_corner_is_one_line_exit_2(tmp_path):
    path = _full_car_copy(tmp_path, lambda d: d["corners"].pop("RR"))
    with pytest.raises(ConfigError, match=r"corners\.RR: missing"):
        load_full_car(path)
    res = _cli("simulate", "--vehicle", "full", "--full-car-config", str(path), "--scenario", "bump", "--passive-only",
               "--duration", "0.1")
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert str(path) in res.stderr and "corners.RR" in res.stderr
    no_front = _full_car_copy(tmp_path, lambda d: None, lambda v: v["corners"].pop("front"))
    with pytest.raises(ConfigError, match=r"vehicle\.yaml: corners\.front: missing \(needed by"):
        load_full_car(no_front)


def test_masses_must_add_up_to_table_a4(tmp_path):
    path = _full_car_copy(tmp_path, lambda d: None,
                          lambda v: v["corners"]["front"].__setitem__("unsprung_mass_kg", 45.0))
    with pytest.raises(ConfigError, match="total_mass_kg: the axle masses add up to 1529 kg") as err:
        load_full_car(path)
    assert err.value.source == str(path)
    bad_split = _full_car_copy(tmp_path, lambda d: None,
                               lambda v: v["corners"]["front"].__setitem__("axle_weight_fraction", 0.45))
    with pytest.raises(ConfigError, match=r"axle_weight_fraction.*not 1"):
        load_full_car(bad_split)


def test_other_axles_artifact_is_refused(tmp_path, axle_artifacts):
    def edit(d):
        d["axles"]["front"]["controller_artifact"] = axle_artifacts["rear"]
        d["axles"]["rear"]["controller_artifact"] = axle_artifacts["rear"]
    path = _full_car_copy(tmp_path, edit)
    car = load_full_car(path)
    assert axle_artifact(car, "rear").config_sha256
    with pytest.raises(ConfigError, match=r"axles\.front\.controller_artifact: .* is the rear axle's controller"):
        axle_artifact(car, "front")
    res = _cli("simulate", "--vehicle", "full", "--full-car-config", str(path), "--scenario", "bump",
               "--duration", "0.1")
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and "axles.front.controller_artifact" in res.stderr


def test_track_must_match_hardpoints(tmp_path):
    path = _full_car_copy(tmp_path, lambda d: d["axles"]["rear"].__setitem__("track_m", 1.62))
    with pytest.raises(ConfigError, match=r"axles\.rear\.track_m"):
        load_full_car(path)


# --- plant ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("locked", [True, False])
def test_equilibrium_stays_at_rest(car, actuator_params, locked):
    setup = fc.full_car_setup(car, actuator_params, "peak", locked=locked)
    offset = 90.0 if locked else 120.0
    x = fc.equilibrium_state(setup, np.array([c.design.theta_sl_from_offset(offset) for c in car.corners]))
    out_c, out_b = _integrate(setup, x, 4000)
    assert np.max(np.abs(out_b[:, fc.BO_ACC_Z:])) < 1e-8
    assert np.max(np.abs(out_c[:, :, plant.OUT_ZU_ACC])) < 1e-8
    for i, c in enumerate(car.corners):
        assert out_c[-1, i, plant.OUT_TYRE_FORCE] == pytest.approx(c.design.static_tyre_load_n, rel=1e-10)
    if locked:
        assert abs(out_b[0, fc.BO_Z]) < 1e-12 and abs(out_b[0, fc.BO_TH]) < 1e-12
    else:  # the 120 deg SLs lift the front (15 mm SL) more than the rear (11 mm): nose up
        assert out_b[0, fc.BO_Z] < -5e-3 and out_b[0, fc.BO_TH] > 1e-4


@pytest.fixture(scope="module")
def bump(car):
    return full_car_inputs(car, SCENARIOS, "bump", DT_S)


def test_dynamic_index_one_reduces_to_the_quarter_cars(car, actuator_params, bump):
    """With I_pitch = m a b a force at one axle does not move the other (Table A.4's body has
    dynamic index 1 here): each corner of the passive full car follows its axle's quarter car
    over the bump, the rear one L/v later (bump is symmetric: no roll)."""
    passive = fcm.run_passive(car, actuator_params, bump)
    q_inputs = scenario_inputs(load_scenario(SCENARIOS, "bump"), DT_S)
    delay = round(car.params.wheelbase_m / bump.speed_m_s / DT_S)
    for i, c in enumerate(car.corners):
        quarter = mil.run_passive(c.design, actuator_params, q_inputs).out[:, plant.OUT_TYRE_FORCE]
        shift = delay if c.axle == "rear" else 0
        full = passive.out_c[shift:, i, plant.OUT_TYRE_FORCE]
        err = np.max(np.abs(full - quarter[:full.size]))
        assert err < 2e-3 * np.max(np.abs(quarter - c.design.static_tyre_load_n)), c.name
    assert np.max(np.abs(passive.out_b[:, fc.BO_ACC_PHI])) < 1e-9


def test_energy_balance_passive_bump(car, actuator_params, bump):
    run = fcm.run_passive(car, actuator_params, bump)
    assert run.energy_residual_rel() <= 1e-6


def test_energy_balance_has_teeth(car, actuator_params, bump):
    """The check sees a 0.1 % inertia error in the equations of motion (the kind of mistake a
    dropped term makes): the same bump run with the plant's pitch inertia or one unsprung mass
    off by 1e-3 fails the 1e-6 bound, the right one closes to ~1e-10 (a smooth road: no tyre
    lift-off kink for RK4 to step over). The balance compares two states, so it is taken while
    the body moves (the rear wheels on the bump): at rest again a kinetic-energy error vanishes."""
    inputs = bump
    setup = fc.full_car_setup(car, actuator_params, "peak", locked=True)
    x0 = fc.equilibrium_state(setup, np.array([c.design.theta_sl_nominal_rad for c in car.corners]))
    n = round(TEETH_CHECK_S / DT_S)
    residuals = {}
    for name in ("right", "pitch_inertia", "unsprung_mass"):
        bv, pv = setup.bv.copy(), setup.pv.copy()
        if name == "pitch_inertia":
            bv[fc.BV_I_PITCH] *= 1.001
        if name == "unsprung_mass":
            pv[2, plant.PV_MU] *= 1.001
        x = x0.copy()
        out_c = np.zeros((n, fc.N_CORNERS, plant.OUT_SIZE))
        out_b = np.zeros((n, fc.BODY_OUT_SIZE))
        fc.rk4_run(x, 0, n, DT_S, inputs.height_m, inputs.height_rate_m_s, np.zeros(4), bv, setup.jac, pv,
                   setup.lk, setup.dv, out_c, out_b)
        residuals[name] = fc.energy_residual_rel(setup, x0, x)
    assert residuals["right"] <= 1e-9
    for wrong in ("pitch_inertia", "unsprung_mass"):
        assert residuals[wrong] > 1e-6
        assert residuals[wrong] > 100 * residuals["right"]


# --- roads ---------------------------------------------------------------------------------------

def test_rear_axle_follows_the_front_track(car, bump):
    """§4.3: left = right; the rear on the front's points one wheelbase later."""
    names = [c.name for c in car.corners]
    h = bump.height_m
    assert np.array_equal(h[:, names.index("FL")], h[:, names.index("FR")])
    assert np.array_equal(h[:, names.index("RL")], h[:, names.index("RR")])
    delay = round(2 * car.params.wheelbase_m / bump.speed_m_s / DT_S)  # half steps
    front, rear = h[:, names.index("FL")], h[:, names.index("RL")]
    np.testing.assert_allclose(rear[delay:], front[:-delay], atol=1e-12)
    assert np.all(rear[:delay] == 0.0) and np.max(front) == pytest.approx(0.05)


@pytest.fixture(scope="module")
def car_two_track(car):
    return full_car_inputs(car, SCENARIOS, car.params.two_track.name, DT_S, duration_s=3.0)


def test_two_track_road_is_partly_coherent(car):
    """Left = the base ISO road; the right track has the same RMS (in expectation) and is
    coherent at long waves only (γ² = exp(−2n/n_c))."""
    long_run = full_car_inputs(car, SCENARIOS, car.params.two_track.name, DT_S, duration_s=60.0)
    base = scenario_inputs(load_scenario(SCENARIOS, "road_c"), DT_S, 60.0)
    names = [c.name for c in car.corners]
    left, right = long_run.height_m[:, names.index("FL")], long_run.height_m[:, names.index("FR")]
    np.testing.assert_array_equal(left, base.height_m)
    assert np.std(right) == pytest.approx(np.std(left), rel=0.25)
    fs_per_m = 2.0 / (DT_S * long_run.speed_m_s)  # half-step samples per metre
    step = 25  # decimate to ~1 sample / 0.17 m: the band of interest is below 2 cycles/m
    f, coh = signal.coherence(left[::step], right[::step], fs=fs_per_m / step, nperseg=2048)
    n_c = car.params.two_track.coherence_n_cycles_m
    low = (f > 0.03) & (f < 0.08)
    high = (f > 1.0) & (f < 2.0)
    assert np.mean(coh[low]) > 0.6
    assert np.mean(coh[high]) < 0.1
    assert np.mean(coh[low]) == pytest.approx(np.mean(np.exp(-2 * f[low] / n_c)), abs=0.2)


# --- MIL runner ----------------------------------------------------------------------------------

def test_symmetric_scenario_has_no_roll_and_report_keys(axle_artifacts):
    res = fcm.run_request(fcm.FullCarRequest("road_b", duration_s=1.0, artifacts=axle_artifacts))
    rep = res.report()
    for obj in ("passive", "savgs", "ratio"):
        assert tuple(rep[obj]) == fcm.METRIC_KEYS
    assert {"energy_residual_rel", "limits_respected", "realtime_factor"} <= set(rep)
    assert np.max(np.abs(res.passive.out_b[:, fc.BO_ACC_PHI])) < 1e-9
    # With SAVGS only the sides' independent sensor noise rolls the body, a little.
    roll_rms = np.sqrt(np.mean(res.savgs.out_b[:, fc.BO_ACC_PHI] ** 2))
    assert 0.0 < roll_rms < 0.1 * rep["savgs"]["pitch_acc_rms"]
    # Every corner runs its own controller on its own noise: the commands of the two sides of
    # one axle see the same road but different sensor noise.
    cmds = res.savgs.commands_rad_s
    assert not np.array_equal(cmds[:, 0], cmds[:, 1])
    assert np.corrcoef(cmds[:, 0], cmds[:, 1])[0, 1] > 0.5


def test_two_track_excites_roll_and_closes_energy(axle_artifacts):
    res = fcm.run_request(fcm.FullCarRequest("road_c_lr", duration_s=2.0, artifacts=axle_artifacts))
    rep = res.report()
    assert set(fcm.ROLL_KEYS) <= set(rep["passive"]) and set(fcm.ROLL_KEYS) <= set(rep["ratio"])
    assert rep["passive"]["roll_acc_rms"] > 0.1
    assert rep["energy_residual_rel"] <= 1e-6
    assert rep["limits_respected"]
    assert res.savgs.x_end[fc.corner_offset(0) + fc.C_W_DRIVE] != 0.0


def test_savgs_bump_improves_comfort(axle_artifacts):
    """The closed loop with peak limits makes the CM and pitch accelerations smaller over the
    bump (behaviour, not the paper's figures), keeping the drives within their limits."""
    res = fcm.run_request(fcm.FullCarRequest("bump", artifacts=axle_artifacts))
    rep = res.report()
    assert rep["limits"] == "peak" and rep["limits_respected"]
    assert rep["ratio"]["cm_acc_rms"] < 0.8 and rep["ratio"]["pitch_acc_rms"] < 0.8
    # §4.3: front and rear gain alike (paper: tyre-force RMS -60.7 / -54.8 %, 0.059 apart)
    assert abs(rep["ratio"]["tire_force_dyn_rms_front"] - rep["ratio"]["tire_force_dyn_rms_rear"]) < 0.06
    assert rep["energy_residual_rel"] <= 1e-6
    assert rep["savgs"]["cm_height_min_m"] > rep["passive"]["cm_height_min_m"]  # 120 deg lifts the car
    assert 0.0 < rep["savgs"]["power_peak_total_w"] <= 4 * 1500.0 * (1 + 1e-9)


def test_c_firmware_gives_the_python_run(axle_artifacts):
    """The full car with the generated C step on every corner (``firmware="c"``, one compiled twin per
    corner) runs as with the Python step: same commands (float64: within 1e-9 rad/s), same body motion."""
    runs = {f: fcm.run_request(fcm.FullCarRequest("road_c_lr", duration_s=0.5, artifacts=axle_artifacts,
                                                  firmware=f)).savgs for f in ("python", "c")}
    py, c = runs["python"], runs["c"]
    assert np.max(np.abs(py.commands_rad_s)) > 0.05
    assert np.max(np.abs(c.commands_rad_s - py.commands_rad_s)) <= 1e-9
    assert np.allclose(c.out_b, py.out_b, rtol=1e-9, atol=1e-12) and c.clamped_cycles == py.clamped_cycles
