"""Benchmark: MIL road C, 60 s simulated, SAVGS + passive, with the Python and the C firmware step in
the same run (issue 3: >= 10x real time; issue 15: >= 100x with the C step), and the step's cost.
The C step runs twice: called from the Python cycle loop, and in the compiled cycle loop
(``savgs.compiled_mil``, the default with ``firmware: c``, the headline); their commands must be
equal (printed).

Real-time factor = simulated seconds / (passive loop wall + SAVGS loop wall); the passive run is
shared, the SAVGS run is made once per build (``firmware_model.c_law.as_firmware``: the Python
step, then its compiled twin) on the same road with fresh sensor models of the same seeds. The
step is timed per call with perf_counter_ns over many calls; its baseline, measured in the same
process right after, is the bare stacked matrix-vector product it contains
(``np.dot(M, xy, out=...)``). The machine's 1-minute load average is printed beside the figures
(a shared VM: absolute factors move with it, the same-run ratio much less).

    .venv/bin/python bench/bench_mil.py [--duration 60] [--steps 20000]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from dbc.contract import control_rate_hz, load_contract
from firmware_model.c_law import FIRMWARES, as_firmware
from firmware_model.step import ControlInputs, FirmwareController, load_firmware_params
from firmware_model.vehicle import corner_design, load_vehicle
from savgs import mil
from savgs.controller_source import obtain_controller
from sim_bridge.actuator import load_actuator
from sim_bridge.scenarios import load_scenario, scenario_inputs
from sim_bridge.sensors import load_sensors, make_sensors

CONFIG = Path(__file__).resolve().parent.parent / "config"
DT_S = 2.5e-4
# (name, firmware build, compiled cycle loop): the C step from the Python loop and in the compiled
# loop (savgs.compiled_mil, what firmware c runs by default; the headline).
BUILDS = (("python", "python", False), ("c", "c", False), ("c_compiled_loop", "c", True))


def _median_ns(fn, n: int) -> float:
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    return float(np.median(samples))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args()
    corner = corner_design(load_vehicle(CONFIG / "vehicle.yaml"), "rear")
    actuator = load_actuator(CONFIG / "actuator.yaml")
    artifact = obtain_controller(None, config_path=str(CONFIG / "controller.yaml"),
                                 vehicle_path=str(CONFIG / "vehicle.yaml"), corner_name="rear")
    params = load_firmware_params(CONFIG / "firmware.yaml")
    inputs = scenario_inputs(load_scenario(CONFIG / "scenarios.yaml", "road_c"), DT_S, args.duration)
    sensor_config = load_sensors(CONFIG / "sensors.yaml", control_rate_hz(*load_contract()))
    t0 = time.perf_counter()
    passive = mil.run_passive(corner, actuator, inputs)
    builds: dict[str, dict[str, float]] = {}
    runs = {}
    for name, firmware, compiled in BUILDS:   # same run, same road, same sensor noise (fresh sensor models each)
        controller = as_firmware(FirmwareController(artifact, corner, params), firmware)
        runs[name] = mil.run_savgs(corner, actuator, inputs, controller, make_sensors(sensor_config), compiled=compiled)
        builds[name] = {"savgs_wall_s": runs[name].wall_s, "loop_wall_s": passive.wall_s + runs[name].wall_s,
                        "realtime_factor": args.duration / (passive.wall_s + runs[name].wall_s)}
    total_wall = time.perf_counter() - t0

    meas = ControlInputs(0.3, -2.0, 0.004, math.radians(91.0))
    exo = math.radians(90.0)
    for firmware in FIRMWARES:   # the step alone, called from Python
        ctrl = as_firmware(FirmwareController(artifact, corner, params), firmware)
        ctrl.reset(meas, exo)
        builds[firmware]["firmware_step_median_us"] = _median_ns(lambda c=ctrl: c.step(meas, exo), args.steps) / 1e3
    m = artifact.stacked.copy()
    xy = np.zeros(m.shape[1])
    buf = np.zeros(m.shape[0])
    matvec_ns = _median_ns(lambda: np.dot(m, xy, out=buf), args.steps)
    py, c, fast = builds["python"], builds["c"], builds["c_compiled_loop"]
    print(json.dumps({
        "bench": "MIL road_c passive + SAVGS, Python and C firmware step", "simulated_s": args.duration,
        "passive_wall_s": passive.wall_s, "total_wall_s_incl_setup": total_wall, **builds,
        "realtime_factor_ratio_c_to_python": c["realtime_factor"] / py["realtime_factor"],
        "realtime_factor_ratio_compiled_loop_to_python": fast["realtime_factor"] / py["realtime_factor"],
        "compiled_loop_commands_equal_to_c": bool(np.array_equal(runs["c"].commands_rad_s,
                                                                 runs["c_compiled_loop"].commands_rad_s)),
        "plant_only_realtime_factor": args.duration / passive.wall_s,
        "target_realtime_factor_c": 100.0, "target_met": fast["realtime_factor"] >= 100.0,
        "baseline_matvec_median_us": matvec_ns / 1e3,
        "ratio_step_to_matvec": {f: builds[f]["firmware_step_median_us"] * 1e3 / matvec_ns for f in FIRMWARES},
        "machine_load_1min": os.getloadavg()[0],
    }, indent=2))


if __name__ == "__main__":
    main()
