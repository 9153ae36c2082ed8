"""The compiled full-car MIL cycle loop (savgs/compiled_mil.py) against the Python cycle loop with
the same C firmware step: same plant, sensor chains and step, so the same run bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.full_car import DEFAULT_FULL_CAR_PATH, load_full_car
from firmware_model.step import DEFAULT_FIRMWARE_PATH
from savgs import compiled_mil
from savgs import full_car_mil as fcm
from sim_bridge.actuator import DEFAULT_ACTUATOR_PATH, load_actuator
from sim_bridge.full_car_roads import full_car_inputs


@pytest.fixture(scope="module")
def car():
    return load_full_car(DEFAULT_FULL_CAR_PATH)


def _run(car, artifacts, inputs, firmware: str, compiled: bool | None):
    controllers = fcm.corner_controllers(car, str(DEFAULT_FIRMWARE_PATH), artifacts, firmware)
    sensors = fcm.corner_sensors(car, str(fcm.DEFAULT_SENSORS_PATH), None)
    run = fcm.run_savgs(car, load_actuator(DEFAULT_ACTUATOR_PATH), inputs, controllers, sensors, compiled=compiled)
    return run, sensors


@pytest.mark.parametrize("scenario, duration_s", [("bump", 1.5), ("road_c_lr", 0.6)])
def test_compiled_loop_is_the_python_loop_bit_for_bit(car, axle_artifacts, scenario, duration_s):
    inputs = full_car_inputs(car, str(fcm.DEFAULT_SCENARIOS_PATH), scenario, fcm.PLANT_STEP_S, duration_s)
    python_loop, python_sensors = _run(car, axle_artifacts, inputs, "c", compiled=False)
    compiled, compiled_sensors = _run(car, axle_artifacts, inputs, "c", compiled=True)
    assert np.any(python_loop.commands_rad_s != 0.0)    # the controllers act: a zero run would prove nothing
    assert np.array_equal(compiled.commands_rad_s, python_loop.commands_rad_s)
    assert np.array_equal(compiled.out_c, python_loop.out_c) and np.array_equal(compiled.out_b, python_loop.out_b)
    assert np.array_equal(compiled.x_end, python_loop.x_end)
    assert compiled.clamped_cycles == python_loop.clamped_cycles
    # The sensors continue where the Python loop's left off: filter state back, noise stream consumed.
    for a, b in zip(python_sensors, compiled_sensors, strict=True):
        for name in compiled_mil.SENSOR_ORDER:
            assert a[name].filter_state() == b[name].filter_state()
            assert a[name].sample(0.01) == b[name].sample(0.01)


def test_c_step_defaults_to_the_compiled_loop_and_python_step_cannot_use_it(car, axle_artifacts, monkeypatch):
    c_controllers = fcm.corner_controllers(car, str(DEFAULT_FIRMWARE_PATH), axle_artifacts, "c")
    py_controllers = fcm.corner_controllers(car, str(DEFAULT_FIRMWARE_PATH), axle_artifacts, "python")
    assert compiled_mil.natives(c_controllers) is not None
    assert compiled_mil.natives(py_controllers) is None
    assert compiled_mil.natives([*c_controllers[:3], py_controllers[3]]) is None
    inputs = full_car_inputs(car, str(fcm.DEFAULT_SCENARIOS_PATH), "bump", fcm.PLANT_STEP_S, 0.1)

    def interpreted(*_args):
        raise AssertionError("the C step ran in the Python cycle loop")

    monkeypatch.setattr(fcm._CycleLoop, "run_python", interpreted)
    run = fcm.run_savgs(car, load_actuator(DEFAULT_ACTUATOR_PATH), inputs, c_controllers,
                        fcm.corner_sensors(car, str(fcm.DEFAULT_SENSORS_PATH), None))
    assert run.commands_rad_s.shape == (100, 4)
    with pytest.raises(ValueError, match="compiled loop needs every corner on the C firmware step"):
        fcm.run_savgs(car, load_actuator(DEFAULT_ACTUATOR_PATH), inputs, py_controllers,
                      fcm.corner_sensors(car, str(fcm.DEFAULT_SENSORS_PATH), None), compiled=True)


def test_quarter_car_compiled_loop_is_the_python_loop_bit_for_bit(artifact, rear):
    from dbc.contract import control_rate_hz, load_contract
    from firmware_model.c_law import as_firmware
    from firmware_model.step import FirmwareController, load_firmware_params
    from savgs import mil
    from sim_bridge.scenarios import load_scenario, scenario_inputs
    from sim_bridge.sensors import load_sensors, make_sensors

    inputs = scenario_inputs(load_scenario(fcm.DEFAULT_SCENARIOS_PATH, "bump"), fcm.PLANT_STEP_S, 3.0)
    runs = {}
    for compiled in (False, True):
        step = FirmwareController(artifact, rear, load_firmware_params(DEFAULT_FIRMWARE_PATH))
        sensors = make_sensors(load_sensors(fcm.DEFAULT_SENSORS_PATH, control_rate_hz(*load_contract())))
        runs[compiled] = mil.run_savgs(rear, load_actuator(DEFAULT_ACTUATOR_PATH), inputs, as_firmware(step, "c"),
                                       sensors, compiled=compiled)
        if compiled:
            with pytest.raises(ValueError, match="compiled loop needs the C firmware step"):
                mil.run_savgs(rear, load_actuator(DEFAULT_ACTUATOR_PATH), inputs, step, sensors, compiled=True)
    python_loop, compiled_loop = runs[False], runs[True]
    assert np.any(python_loop.commands_rad_s != 0.0) and python_loop.clamped_cycles > 0
    assert np.array_equal(compiled_loop.commands_rad_s, python_loop.commands_rad_s)
    assert np.array_equal(compiled_loop.out, python_loop.out) and np.array_equal(compiled_loop.x_end, python_loop.x_end)
    assert compiled_loop.clamped_cycles == python_loop.clamped_cycles
