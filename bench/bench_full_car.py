"""Benchmark: full-car MIL (§4.3), road C, passive + SAVGS, real-time factor on one core, against
the quarter car's MIL on the same road measured in the same run (the baseline).

Real-time factor = simulated seconds / (passive loop wall + SAVGS loop wall), as
``bench/bench_mil.py`` defines it for the quarter car; setup (road generation, JIT, synthesis)
is excluded from both. Also printed: the plant alone (passive run) per simulated second, and
the part of the SAVGS loop spent outside the plant's passive cost (four firmware steps, sixteen
sensor samples per cycle, and the drives' dynamics). The SAVGS run is made three times in the
same run (``BUILDS``): the Python step and the C step (``firmware_model.c_law``), each called from
the Python cycle loop, and the C step in the compiled cycle loop (``savgs.compiled_mil``, what
``firmware: c`` runs by default); the headline ``full_car_c_firmware`` is the last. Checks printed:
the largest command difference C vs Python, and whether the compiled loop's commands equal the
Python loop's with the same C step bit for bit.

The passive run and the headline build are made ``--repeats`` times (default 3), alternating:
``realtime_factor`` is from the medians, ``realtime_factor_best`` from the shortest walls. On a
shared VM other processes only ever add time, so the shortest of repeated runs is the closest
estimate of what the code costs on this core (the rule of Python's ``timeit``); the median is what a
run typically sees. Both are reported, and the target is judged on each (``target_met``,
``target_met_best``).

    PYTHONPATH=$PWD .venv/bin/python bench/bench_full_car.py [--duration 60] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dbc.contract import control_rate_hz, load_contract
from firmware_model.full_car import load_full_car
from firmware_model.step import FirmwareController, load_firmware_params
from firmware_model.vehicle import corner_design, load_vehicle
from savgs import full_car_mil as fcm
from savgs import mil
from savgs.controller_source import obtain_controller
from sim_bridge.actuator import load_actuator
from sim_bridge.full_car_roads import full_car_inputs
from sim_bridge.scenarios import load_scenario, scenario_inputs
from sim_bridge.sensors import load_sensors, make_sensors

CONFIG = Path(__file__).resolve().parent.parent / "config"
DT_S = fcm.PLANT_STEP_S
SCENARIO = "road_c"
# (name, firmware build, compiled cycle loop); the last one is the headline.
BUILDS = (("python", "python", False), ("c", "c", False), ("c_compiled_loop", "c", True))


def _pin_one_core() -> int | None:
    """Run on one CPU (the target says one core); None where affinity cannot be set."""
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return cpu
    except (AttributeError, OSError):
        return None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3, help="passive and headline runs, alternating (>= 1)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    cpu = _pin_one_core()
    actuator = load_actuator(CONFIG / "actuator.yaml")
    # Baseline: the quarter car (rear corner), same road, same definitions.
    corner = corner_design(load_vehicle(CONFIG / "vehicle.yaml"), "rear")
    artifact = obtain_controller(None, config_path=str(CONFIG / "controller.yaml"),
                                 vehicle_path=str(CONFIG / "vehicle.yaml"), corner_name="rear")
    q_inputs = scenario_inputs(load_scenario(CONFIG / "scenarios.yaml", SCENARIO), DT_S, args.duration)
    q_passive = mil.run_passive(corner, actuator, q_inputs)
    q_active = mil.run_savgs(corner, actuator, q_inputs,
                             FirmwareController(artifact, corner, load_firmware_params(CONFIG / "firmware.yaml")),
                             make_sensors(load_sensors(CONFIG / "sensors.yaml", control_rate_hz(*load_contract()))))
    q_wall = q_passive.wall_s + q_active.wall_s
    # The full car.
    car = load_full_car(CONFIG / "full_car.yaml")
    inputs = full_car_inputs(car, str(CONFIG / "scenarios.yaml"), SCENARIO, DT_S, args.duration)
    passive = fcm.run_passive(car, actuator, inputs)
    passive_walls = [passive.wall_s]
    builds: dict[str, Any] = {}
    # Same run, same road, same sensor seeds: the Python step, the C step called from the Python
    # cycle loop, the C step in the compiled cycle loop (savgs.compiled_mil; the headline).
    def savgs_run(firmware: str, compiled: bool) -> fcm.FullCarRun:
        controllers = fcm.corner_controllers(car, str(CONFIG / "firmware.yaml"), {}, firmware)
        return fcm.run_savgs(car, actuator, inputs, controllers, fcm.corner_sensors(car, str(CONFIG / "sensors.yaml"),
                                                                                    None), compiled=compiled)

    for name, firmware, compiled in BUILDS:
        run = savgs_run(firmware, compiled)
        builds[name] = {"savgs_wall_s": run.wall_s,
                        "realtime_factor": args.duration / (passive.wall_s + run.wall_s),
                        "savgs_outside_plant_share": max(0.0, run.wall_s - passive.wall_s) / run.wall_s,
                        "commands": run.commands_rad_s}
    active = run
    savgs_walls = [active.wall_s]
    for _ in range(args.repeats - 1):   # the headline again, alternating with the passive run
        passive_walls.append(fcm.run_passive(car, actuator, inputs).wall_s)
        savgs_walls.append(savgs_run(*BUILDS[-1][1:]).wall_s)
    passive_wall, savgs_wall = float(np.median(passive_walls)), float(np.median(savgs_walls))
    wall = passive_wall + savgs_wall
    rt = args.duration / wall
    rt_best = args.duration / (min(passive_walls) + min(savgs_walls))
    commands = {name: builds[name].pop("commands") for name, _, _ in BUILDS}
    agree = float(np.max(np.abs(commands["c"] - commands["python"])))
    compiled_equal = bool(np.array_equal(commands["c"], commands["c_compiled_loop"]))
    print(json.dumps({
        "bench": f"MIL {SCENARIO} passive + SAVGS, full car vs quarter car", "simulated_s": args.duration,
        "cpu": cpu,
        "full_car_c_firmware": {"passive_wall_s": passive_wall, "savgs_wall_s": savgs_wall,
                                "passive_walls_s": passive_walls, "savgs_walls_s": savgs_walls,
                                "realtime_factor": rt, "realtime_factor_best": rt_best,
                                "plant_only_realtime_factor": args.duration / passive_wall,
                                "savgs_outside_plant_share": max(0.0, savgs_wall - passive_wall) / savgs_wall,
                                "energy_residual_rel": max(passive.energy_residual_rel(),
                                                           active.energy_residual_rel())},
        "baseline_quarter_car": {"passive_wall_s": q_passive.wall_s, "savgs_wall_s": q_active.wall_s,
                                 "realtime_factor": args.duration / q_wall},
        "cost_ratio_full_to_quarter": wall / q_wall,
        "firmware": {**builds, "realtime_factor_ratio_c_to_python":
                     builds["c"]["realtime_factor"] / builds["python"]["realtime_factor"],
                     "realtime_factor_ratio_compiled_loop_to_python":
                     builds["c_compiled_loop"]["realtime_factor"] / builds["python"]["realtime_factor"],
                     "max_command_difference_rad_s": agree,
                     "compiled_loop_commands_equal_to_c": compiled_equal},
        "target_realtime_factor": 20.0, "target_met": rt >= 20.0, "target_met_best": rt_best >= 20.0,
        "machine_load_1min": os.getloadavg()[0],
    }, indent=2))


if __name__ == "__main__":
    main()
