"""Benchmark: passive road C, 60 s simulated, nonlinear quarter car (issue: ≥ 20× real time).

Reports the real-time factor (best of N after a warm-up compile) and, because these VMs
are shared and noisy, the ratio of the plant's per-step cost to a baseline measured in the
same process: a plain-numpy 2-DOF linear RK4 step on the same machine at the same moment.

    .venv/bin/python bench/bench_plant.py [--repeat 3] [--duration 60]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from firmware_model.vehicle import corner_design, load_vehicle
from savgs import mil
from sim_bridge.actuator import load_actuator
from sim_bridge.scenarios import load_scenario, scenario_inputs

CONFIG = Path(__file__).resolve().parent.parent / "config"
DT_S = 2.5e-4
BASELINE_STEPS = 20000


def baseline_step_s() -> float:
    """Cost of one RK4 step of a 4-state linear model in plain numpy (the machine's yardstick)."""
    a = np.array([[0, 1, 0, 0], [-130.0, -8.0, 130.0, 8.0], [0, 0, 0, 1], [870.0, 55.0, -5700.0, -57.0]])
    x = np.array([0.01, 0.0, 0.0, 0.0])
    t0 = time.perf_counter()
    for _ in range(BASELINE_STEPS):
        k1 = a @ x
        k2 = a @ (x + 0.5 * DT_S * k1)
        k3 = a @ (x + 0.5 * DT_S * k2)
        k4 = a @ (x + DT_S * k3)
        x = x + DT_S / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return (time.perf_counter() - t0) / BASELINE_STEPS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    corner = corner_design(load_vehicle(CONFIG / "vehicle.yaml"), "rear")
    actuator = load_actuator(CONFIG / "actuator.yaml")
    inputs = scenario_inputs(load_scenario(CONFIG / "scenarios.yaml", "road_c"), DT_S, args.duration)
    mil.run_passive(corner, actuator, inputs)  # compile
    walls = [mil.run_passive(corner, actuator, inputs).wall_s for _ in range(args.repeat)]
    base = baseline_step_s()
    steps = args.duration / DT_S
    best = min(walls)
    print(json.dumps({
        "bench": "passive road_c plant", "simulated_s": args.duration, "plant_step_s": DT_S,
        "wall_s": walls, "realtime_factor": args.duration / best,
        "plant_step_us": best / steps * 1e6, "baseline_numpy_rk4_step_us": base * 1e6,
        "ratio_plant_to_baseline_step": best / steps / base,
    }, indent=2))


if __name__ == "__main__":
    main()
