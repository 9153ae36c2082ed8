"""Model-in-the-loop runs: the nonlinear plant (and, for SAVGS, the firmware step) called
directly, no bus (DESIGN.md §1). Passive = SL locked at its nominal angle (§4)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from firmware_model.vehicle import CornerDesign
from sim_bridge import plant
from sim_bridge.actuator import ActuatorParams
from sim_bridge.scenarios import ScenarioInputs


@dataclass(frozen=True, eq=False)
class PlantRun:
    """One simulated run: per-step outputs plus the start and end states."""

    setup: plant.PlantSetup
    out: np.ndarray
    x_start: np.ndarray
    x_end: np.ndarray
    dt_s: float
    wall_s: float

    @property
    def duration_s(self) -> float:
        return self.out.shape[0] * self.dt_s

    def energy_residual_rel(self) -> float:
        residual, flow = plant.energy_residual(self.setup, self.x_start, self.x_end)
        return abs(residual) / flow if flow > 0.0 else abs(residual)


def plant_arrays(inputs: ScenarioInputs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Road height/rate (up +) and the external force converted to the plant's z-down frame."""
    return inputs.height_m, inputs.height_rate_m_s, -inputs.force_up_n


def n_steps_of(inputs: ScenarioInputs) -> int:
    return (inputs.time_s.size - 1) // 2


def run_passive(corner: CornerDesign, actuator: ActuatorParams, inputs: ScenarioInputs) -> PlantRun:
    """The benchmark passive suspension over the scenario, in one compiled call."""
    setup = plant.plant_setup(corner, actuator, inputs.limits, locked=True)
    x = plant.equilibrium_state(setup, corner.theta_sl_nominal_rad)
    x_start = x.copy()
    n = n_steps_of(inputs)
    out = np.zeros((n, plant.OUT_SIZE))
    h, hd, f = plant_arrays(inputs)
    plant.rk4_run(x.copy(), 0, 1, inputs.dt_s, h, hd, f, 0.0, setup.pv, setup.lk, setup.dv, out)  # JIT warm-up
    t0 = time.perf_counter()
    plant.rk4_run(x, 0, n, inputs.dt_s, h, hd, f, 0.0, setup.pv, setup.lk, setup.dv, out)
    return PlantRun(setup, out, x_start, x, inputs.dt_s, time.perf_counter() - t0)
