"""Model-in-the-loop runs: the nonlinear plant (and, for SAVGS, the firmware step with the
sensor models) called directly, no bus (DESIGN.md §1, paper §4.1).

One job: integrate ``sim_bridge.plant`` (RK4 on the scenario's grid, ``inputs.dt_s`` [s]) for the
passive suspension (SL locked at its nominal angle, §4) and for SAVGS (the firmware step at its
rate, its command [rad/s] applied from the cycle's instant on), and check a run against the
drive's limit set (torque [N m], battery power [W], SL speed [rad/s])."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from firmware_model.step import ControlInputs, FirmwareController
from firmware_model.vehicle import CornerDesign
from savgs import compiled_mil
from sim_bridge import groundtruth, plant
from sim_bridge.actuator import ActuatorParams
from sim_bridge.scenarios import ScenarioInputs
from sim_bridge.sensors import Sensor

LIMIT_RTOL = 1e-9  # float round-off on a clamped torque or power


@dataclass(frozen=True, eq=False)
class PlantRun:
    """One simulated run: per-step outputs plus the start and end states."""

    setup: plant.PlantSetup
    out: np.ndarray
    x_start: np.ndarray
    x_end: np.ndarray
    dt_s: float
    wall_s: float
    setup_limits: str = "peak"

    @property
    def duration_s(self) -> float:
        return self.out.shape[0] * self.dt_s

    def energy_residual_rel(self) -> float:
        return groundtruth.energy_residual_rel(self.setup, self.x_start, self.x_end)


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
    return PlantRun(setup, out, x_start, x, inputs.dt_s, time.perf_counter() - t0, inputs.limits)


@dataclass(frozen=True, eq=False)
class ClosedLoopRun(PlantRun):
    """A SAVGS run: plant outputs plus the commands the firmware sent, one per cycle."""

    commands_rad_s: np.ndarray = None  # type: ignore[assignment]
    clamped_cycles: int = 0


def run_savgs(corner: CornerDesign, actuator: ActuatorParams, inputs: ScenarioInputs,
              controller: FirmwareController, sensors: dict[str, Sensor], compiled: bool | None = None
              ) -> ClosedLoopRun:
    """Firmware step at its rate against the nonlinear plant, with the sensor models (§4.1).

    The command computed from the samples at t_k drives the actuator from t_k on (no
    compute or bus delay: that is what SIL and HIL add). ``compiled``: the cycle as one numba
    loop (``savgs.compiled_mil``: the same plant, sensor chains and C step, bit for bit); default
    with the C step, refused (``ValueError``) with the Python one."""
    setup = plant.plant_setup(corner, actuator, inputs.limits, locked=False)
    exo_rad = math.radians(inputs.theta_e_offset_deg)
    x = plant.equilibrium_state(setup, corner.theta_sl_from_offset(inputs.theta_e_offset_deg))
    x_start = x.copy()
    n = n_steps_of(inputs)
    sub = round(1.0 / (controller.rate_hz * inputs.dt_s))
    if abs(sub * controller.rate_hz * inputs.dt_s - 1.0) > 1e-9:
        raise ValueError(f"controller rate {controller.rate_hz} Hz is not a whole number of "
                         f"{inputs.dt_s} s plant steps")
    out = np.zeros((n, plant.OUT_SIZE))
    now = np.zeros(plant.OUT_SIZE)
    h, hd, f = plant_arrays(inputs)
    n_cycles = -(-n // sub)
    commands = np.zeros(n_cycles)
    s_acc, s_unsprung, s_lvdt, s_enc = (sensors[k] for k in ("sprung_accel", "unsprung_accel", "lvdt", "encoder"))
    theta_min0 = corner.theta_sl_min0_rad
    two_pi = 2.0 * math.pi
    i_acc, i_unsprung, i_travel, i_angle = plant.OUT_ZS_ACC, plant.OUT_ZU_ACC, plant.OUT_TRAVEL, plant.OUT_TH_SL
    clamped = 0
    plant.outputs_now(x, h[0], hd[0], f[0], setup.pv, setup.lk, setup.dv, now)  # JIT warm-up
    plant.rk4_run(x.copy(), 0, 1, inputs.dt_s, h, hd, f, 0.0, setup.pv, setup.lk, setup.dv, out)
    natives = compiled_mil.loop_steps([controller], compiled)
    if natives is not None:
        cycles = commands.reshape(n_cycles, 1)
        wall, (clamped,) = compiled_mil.run_loop(natives, [sensors], compiled_mil.quarter_car_plant(
            setup, inputs.dt_s, h, hd, f, out), x, n, sub, exo_rad, [theta_min0], cycles)
        return ClosedLoopRun(setup, out, x_start, x, inputs.dt_s, wall, inputs.limits, commands, clamped)
    t0 = time.perf_counter()
    for j in range(n_cycles):
        k = j * sub
        plant.outputs_now(x, h[2 * k], hd[2 * k], f[2 * k], setup.pv, setup.lk, setup.dv, now)
        true = now.tolist()   # Python floats: the sensor chain's round() on a numpy scalar costs ~10x more
        meas = ControlInputs(s_acc.sample(true[i_acc]), s_unsprung.sample(true[i_unsprung]),
                             s_lvdt.sample(true[i_travel]), s_enc.sample((true[i_angle] - theta_min0) % two_pi))
        if j == 0:
            controller.reset(meas, exo_rad)
        step = controller.step_detail(meas, exo_rad)
        commands[j] = step.sl_speed_cmd_rad_s
        clamped += step.clamped
        plant.rk4_run(x, k, min(sub, n - k), inputs.dt_s, h, hd, f, step.sl_speed_cmd_rad_s, setup.pv, setup.lk,
                      setup.dv, out)
    wall = time.perf_counter() - t0
    return ClosedLoopRun(setup, out, x_start, x, inputs.dt_s, wall, inputs.limits, commands, clamped)


def limits_respected(out: np.ndarray, dv: np.ndarray, commands_rad_s: np.ndarray, max_command_rad_s: float) -> bool:
    """Torque, battery power and speed within the drive's limit set; every command within ±max."""
    fig = groundtruth.limit_figures(out, dv)
    return bool(fig["torque_max_abs_n_m"] <= fig["torque_limit_n_m"] * (1 + LIMIT_RTOL)
                and fig["battery_power_max_w"] <= fig["power_limit_w"] * (1 + LIMIT_RTOL)
                and fig["speed_max_abs_rad_s"] <= fig["speed_limit_rad_s"]
                and (commands_rad_s.size == 0 or np.max(np.abs(commands_rad_s)) <= max_command_rad_s))
