"""Full-car model-in-the-loop runs, their §8 figures, Table 3 and Fig. 25 (paper §4.3).

One job: run the full-car plant (``sim_bridge.full_car_plant``) passive (every SL locked at its
nominal angle) and with SAVGS (each corner its axle's firmware step,
``firmware_model.step.FirmwareController``, or with ``firmware="c"`` its compiled twin
``firmware_model.c_law.CFirmwareController``, one instance per corner, on that corner's own four
sensor models of ``sim_bridge.sensors``: corner accelerometer on the body above the wheel,
wheel-centre accelerometer, LVDT, encoder), and turn the runs into the DESIGN §8 full-car keys.

Sensor set: four corner accelerometers (one above each wheel) rather than three body
accelerometers and the rigid-body transform, because each corner's controller was synthesised
for, and the corner nodes of the DBC carry, the sprung acceleration at that corner; a corner
then needs no other node's frame (a lost body sensor cannot take three corners with it), and the
four-sensor set sees body flex and mounting errors at the corner where three sensors assume a
rigid body.

Figures (``passive``/``savgs``/``ratio``): CM vertical acceleration and pitch acceleration RMS and
peak; front and rear dynamic tyre force (tyre force − static load, both tyres of the axle
pooled) RMS and peak; minimum CM height (Table A.4's 424 mm at the nominal trim minus the
heave); maximum |pitch angle| in degrees; peak of the four drives' summed battery power; and,
on the two-track scenario, roll acceleration RMS and peak.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dbc.contract import control_rate_hz, load_contract
from firmware_model.c_law import as_firmware
from firmware_model.full_car import AXLES, DEFAULT_FULL_CAR_PATH, FullCarDesign, axle_artifact, load_full_car
from firmware_model.step import DEFAULT_FIRMWARE_PATH, ControlInputs, FirmwareController, load_firmware_params
from savgs import compiled_mil, mil
from sim_bridge import full_car_plant as fc
from sim_bridge import plant
from sim_bridge.actuator import DEFAULT_ACTUATOR_PATH, ActuatorParams, load_actuator
from sim_bridge.full_car_roads import FullCarInputs, full_car_inputs, scenario_names
from sim_bridge.sensors import Sensor, corner_sensor_seed, load_sensors, make_sensors

PLANT_STEP_S = 2.5e-4  # DESIGN §3: random roads at 100 km/h carry content to ~280 Hz
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
DEFAULT_SCENARIOS_PATH = CONFIG_DIR / "scenarios.yaml"
DEFAULT_SENSORS_PATH = CONFIG_DIR / "sensors.yaml"
RAD_TO_DEG = 180.0 / math.pi
TWO_PI = 2.0 * math.pi

METRIC_KEYS = ("cm_acc_rms", "cm_acc_peak", "pitch_acc_rms", "pitch_acc_peak", "tire_force_dyn_rms_front",
               "tire_force_dyn_peak_front", "tire_force_dyn_rms_rear", "tire_force_dyn_peak_rear",
               "cm_height_min_m", "pitch_angle_max_deg", "power_peak_total_w")
ROLL_KEYS = ("roll_acc_rms", "roll_acc_peak")

# Paper Table 3 (§4.3): SAVGS / passive, continuous limits, roads A-C.
TABLE3_ROADS = ("road_a", "road_b", "road_c")
TABLE3_LIMITS = "continuous"
TABLE3_PAPER: dict[str, tuple[float, float, float]] = {
    "cm_acc_rms": (0.792, 0.865, 0.786), "cm_acc_peak": (0.916, 0.870, 0.835),
    "pitch_acc_rms": (0.480, 0.689, 0.921), "pitch_acc_peak": (0.698, 0.986, 0.979),
    "tire_force_dyn_rms_front": (1.169, 1.250, 1.063), "tire_force_dyn_peak_front": (1.216, 1.133, 0.929),
    "tire_force_dyn_rms_rear": (0.897, 0.991, 0.957), "tire_force_dyn_peak_rear": (0.919, 1.127, 0.827),
}
TABLE3_SPEED_KM_H = 100.0
# Paper §4.3, Fig. 25 (bump, 20 km/h, peak limits): RMS reductions and the clearance figures.
FIG25_PAPER = {"cm_acc_rms_reduction": 0.624, "pitch_acc_rms_reduction": 0.585,
               "tire_force_dyn_rms_front_reduction": 0.607, "tire_force_dyn_rms_rear_reduction": 0.548,
               "cm_height_min_m": {"passive": 0.421, "savgs": 0.433},
               "pitch_angle_max_deg": {"passive": 1.54, "savgs": 1.28}, "power_peak_total_w_below": 4000.0}


@dataclasses.dataclass(frozen=True)
class FullCarRequest:
    """One full-car MIL run: scenario, limit set (default: the scenario's), duration (default:
    the scenario's), seed (random road and sensor noise; default: configured)."""

    scenario: str
    limits: str | None = None
    duration_s: float | None = None
    seed: int | None = None
    passive_only: bool = False
    full_car_path: str = str(DEFAULT_FULL_CAR_PATH)
    scenarios_path: str = str(DEFAULT_SCENARIOS_PATH)
    sensors_path: str = str(DEFAULT_SENSORS_PATH)
    actuator_path: str = str(DEFAULT_ACTUATOR_PATH)
    firmware_path: str = str(DEFAULT_FIRMWARE_PATH)
    artifacts: Mapping[str, str] = dataclasses.field(default_factory=dict)  # axle -> path override
    firmware: str = "python"   # the corner step's build: python (reference) | c (firmware_model.c_law)


@dataclasses.dataclass(frozen=True, eq=False)
class FullCarRun:
    """One simulated run: per-step corner and body outputs, start and end states, and (SAVGS)
    the command each corner's firmware sent each cycle."""

    setup: fc.FullCarSetup
    out_c: np.ndarray          # (steps, 4, plant.OUT_SIZE)
    out_b: np.ndarray          # (steps, fc.BODY_OUT_SIZE)
    x_start: np.ndarray
    x_end: np.ndarray
    dt_s: float
    wall_s: float
    commands_rad_s: np.ndarray  # (cycles, 4); empty for passive
    clamped_cycles: tuple[int, ...] = (0, 0, 0, 0)

    @property
    def duration_s(self) -> float:
        return self.out_b.shape[0] * self.dt_s

    def energy_residual_rel(self) -> float:
        return fc.energy_residual_rel(self.setup, self.x_start, self.x_end)


@dataclasses.dataclass(frozen=True, eq=False)
class FullCarResult:
    request: FullCarRequest
    car: FullCarDesign
    inputs: FullCarInputs
    passive: FullCarRun
    savgs: FullCarRun | None
    max_command_rad_s: float

    def report(self) -> dict[str, Any]:
        """The DESIGN §8 full-car JSON object."""
        two = self.inputs.two_track
        rep: dict[str, Any] = {"scenario": self.inputs.name, "level": "mil", "vehicle": "full",
                               "duration_s": self.passive.duration_s, "limits": self.inputs.limits,
                               "passive": full_car_metrics(self.car, self.passive, two)}
        runs = [self.passive]
        if self.savgs is not None:
            rep["savgs"] = full_car_metrics(self.car, self.savgs, two)
            rep["ratio"] = ratios(rep["savgs"], rep["passive"])
            rep["commands_clamped"] = dict(zip((c.name for c in self.car.corners), self.savgs.clamped_cycles,
                                               strict=True))
            runs.append(self.savgs)
        rep["limits_respected"] = all(limits_respected(r, self.max_command_rad_s) for r in runs)
        rep["energy_residual_rel"] = max(r.energy_residual_rel() for r in runs)
        timed = self.savgs if self.savgs is not None else self.passive
        rep["realtime_factor"] = timed.duration_s / timed.wall_s
        return rep


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def full_car_metrics(car: FullCarDesign, run: FullCarRun, roll: bool = False) -> dict[str, float]:
    """The §8 full-car figures of one run (module doc)."""
    b, c = run.out_b, run.out_c
    m: dict[str, float] = {
        "cm_acc_rms": _rms(b[:, fc.BO_ACC_Z]), "cm_acc_peak": float(np.max(np.abs(b[:, fc.BO_ACC_Z]))),
        "pitch_acc_rms": _rms(b[:, fc.BO_ACC_TH]), "pitch_acc_peak": float(np.max(np.abs(b[:, fc.BO_ACC_TH]))),
    }
    for axle in AXLES:
        idx = [i for i, s in enumerate(car.corners) if s.axle == axle]
        dyn = c[:, idx, plant.OUT_TYRE_FORCE] - car.static_tyre_load_n(axle)
        m[f"tire_force_dyn_rms_{axle}"] = _rms(dyn)
        m[f"tire_force_dyn_peak_{axle}"] = float(np.max(np.abs(dyn)))
    m["cm_height_min_m"] = float(car.params.cm_height_m - np.max(b[:, fc.BO_Z]))
    m["pitch_angle_max_deg"] = float(np.max(np.abs(b[:, fc.BO_TH])) * RAD_TO_DEG)
    m["power_peak_total_w"] = float(np.max(np.sum(c[:, :, plant.OUT_P_BATTERY], axis=1)))
    if roll:
        m["roll_acc_rms"] = _rms(b[:, fc.BO_ACC_PHI])
        m["roll_acc_peak"] = float(np.max(np.abs(b[:, fc.BO_ACC_PHI])))
    return m


def ratios(active: Mapping[str, float], passive: Mapping[str, float]) -> dict[str, float | None]:
    """SAVGS / passive for every key (None where the passive value is zero, e.g. power)."""
    return {k: (active[k] / passive[k] if passive[k] != 0.0 else None) for k in passive}


def limits_respected(run: FullCarRun, max_command_rad_s: float) -> bool:
    """Every corner's torque, battery power and speed within its drive's limit set, every command
    within ±max (``mil.limits_respected`` per corner)."""
    empty = np.zeros(0)
    return all(mil.limits_respected(run.out_c[:, i], run.setup.dv[i],
                                    run.commands_rad_s[:, i] if run.commands_rad_s.size else empty,
                                    max_command_rad_s) for i in range(fc.N_CORNERS))


def _steps(inputs: FullCarInputs) -> int:
    return (inputs.time_s.size - 1) // 2


def _warm_up(setup: fc.FullCarSetup, x: np.ndarray, inputs: FullCarInputs, out_c: np.ndarray,
             out_b: np.ndarray) -> None:
    """Compile the plant before the timed loop (on a copy of the state)."""
    fc.rk4_run(x.copy(), 0, 1, inputs.dt_s, inputs.height_m, inputs.height_rate_m_s, np.zeros(fc.N_CORNERS),
               setup.bv, setup.jac, setup.pv, setup.lk, setup.dv, out_c, out_b)


def run_passive(car: FullCarDesign, actuator: ActuatorParams, inputs: FullCarInputs) -> FullCarRun:
    """The benchmark passive car (every SL locked at its nominal angle), one compiled call."""
    setup = fc.full_car_setup(car, actuator, inputs.limits, locked=True)
    x = fc.equilibrium_state(setup, np.array([c.design.theta_sl_nominal_rad for c in car.corners]))
    x_start = x.copy()
    n = _steps(inputs)
    out_c = np.zeros((n, fc.N_CORNERS, plant.OUT_SIZE))
    out_b = np.zeros((n, fc.BODY_OUT_SIZE))
    _warm_up(setup, x, inputs, out_c, out_b)
    t0 = time.perf_counter()
    fc.rk4_run(x, 0, n, inputs.dt_s, inputs.height_m, inputs.height_rate_m_s, np.zeros(fc.N_CORNERS), setup.bv,
               setup.jac, setup.pv, setup.lk, setup.dv, out_c, out_b)
    return FullCarRun(setup, out_c, out_b, x_start, x, inputs.dt_s, time.perf_counter() - t0, np.zeros((0, 4)))


def corner_measurement(sensors: Mapping[str, Sensor], out_row: Sequence[float], theta_min0_rad: float) -> ControlInputs:
    """One corner's four sensor samples (§3.3) of its true outputs ``out_row`` (``plant.OUT_*``;
    pass Python floats, ``ndarray.tolist()``: numpy scalars make the plain-float sensor and
    firmware arithmetic several times slower)."""
    return ControlInputs(sensors["sprung_accel"].sample(out_row[plant.OUT_ZS_ACC]),
                         sensors["unsprung_accel"].sample(out_row[plant.OUT_ZU_ACC]),
                         sensors["lvdt"].sample(out_row[plant.OUT_TRAVEL]),
                         sensors["encoder"].sample((out_row[plant.OUT_TH_SL] - theta_min0_rad) % TWO_PI))


def run_savgs(car: FullCarDesign, actuator: ActuatorParams, inputs: FullCarInputs,
              controllers: Sequence[FirmwareController], sensors: Sequence[Mapping[str, Sensor]],
              compiled: bool | None = None) -> FullCarRun:
    """Each corner's firmware step at its rate against the full car, on its own sensors (§4.1, §4.3).

    The commands computed from the samples at t_k drive the four actuators from t_k on (no compute
    or bus delay, as in the quarter-car MIL). ``compiled``: run the cycle as one numba loop
    (``savgs.compiled_mil``, the same plant, sensor chains and C step, bit for bit); default when
    every corner runs the C step, refused (``ValueError``) otherwise."""
    setup = fc.full_car_setup(car, actuator, inputs.limits, locked=False)
    exo_rad = math.radians(inputs.theta_e_offset_deg)
    x = fc.equilibrium_state(setup, np.array([c.design.theta_sl_from_offset(inputs.theta_e_offset_deg)
                                              for c in car.corners]))
    x_start = x.copy()
    n = _steps(inputs)
    rate_hz = controllers[0].rate_hz
    if any(c.rate_hz != rate_hz for c in controllers):
        raise ValueError("the four corner controllers must run at one rate")
    sub = round(1.0 / (rate_hz * inputs.dt_s))
    if abs(sub * rate_hz * inputs.dt_s - 1.0) > 1e-9:
        raise ValueError(f"controller rate {rate_hz} Hz is not a whole number of {inputs.dt_s} s plant steps")
    natives = compiled_mil.loop_steps(controllers, compiled)
    loop = _CycleLoop(setup, x, inputs, n, sub, exo_rad, [c.design.theta_sl_min0_rad for c in car.corners])
    fc.outputs_now(x, inputs.height_m[0], inputs.height_rate_m_s[0], *loop.arrays, loop.now_c, loop.now_b)
    _warm_up(setup, x, inputs, loop.out_c, loop.out_b)
    if natives is not None:
        wall, clamped = loop.run_compiled(natives, sensors)
    else:
        wall, clamped = loop.run_python(controllers, sensors)
    return FullCarRun(setup, loop.out_c, loop.out_b, x_start, x, inputs.dt_s, wall, loop.commands, tuple(clamped))


class _CycleLoop:
    """The state of one SAVGS run and its two cycle loops (interpreted, compiled)."""

    def __init__(self, setup: fc.FullCarSetup, x: np.ndarray, inputs: FullCarInputs, n: int, sub: int,
                 exo_rad: float, theta_min0_rad: Sequence[float]) -> None:
        self.x, self.inputs, self.n, self.sub, self.exo_rad = x, inputs, n, sub, exo_rad
        self.theta_min0 = list(theta_min0_rad)
        self.setup = setup
        self.arrays = (setup.bv, setup.jac, setup.pv, setup.lk, setup.dv)
        self.out_c = np.zeros((n, fc.N_CORNERS, plant.OUT_SIZE))
        self.out_b = np.zeros((n, fc.BODY_OUT_SIZE))
        self.now_c = np.zeros((fc.N_CORNERS, plant.OUT_SIZE))
        self.now_b = np.zeros(fc.BODY_OUT_SIZE)
        self.commands = np.zeros((-(-n // sub), fc.N_CORNERS))

    def run_python(self, controllers: Sequence[FirmwareController], sensors: Sequence[Mapping[str, Sensor]]
                   ) -> tuple[float, list[int]]:
        x, n, sub, exo_rad, theta_min0 = self.x, self.n, self.sub, self.exo_rad, self.theta_min0
        h, hd, dt_s = self.inputs.height_m, self.inputs.height_rate_m_s, self.inputs.dt_s
        bv, jac, pv, lk, dv = self.arrays
        now_c, now_b, out_c, out_b, commands = self.now_c, self.now_b, self.out_c, self.out_b, self.commands
        cmd = np.zeros(fc.N_CORNERS)
        clamped = [0] * fc.N_CORNERS
        corners = range(fc.N_CORNERS)
        t0 = time.perf_counter()
        for j in range(commands.shape[0]):
            k = j * sub
            fc.outputs_now(x, h[2 * k], hd[2 * k], bv, jac, pv, lk, dv, now_c, now_b)
            rows = now_c.tolist()
            for i in corners:
                meas = corner_measurement(sensors[i], rows[i], theta_min0[i])
                if j == 0:
                    controllers[i].reset(meas, exo_rad)
                step = controllers[i].step_detail(meas, exo_rad)
                cmd[i] = step.sl_speed_cmd_rad_s
                clamped[i] += step.clamped
            commands[j] = cmd
            fc.rk4_run(x, k, min(sub, n - k), dt_s, h, hd, cmd, bv, jac, pv, lk, dv, out_c, out_b)
        return time.perf_counter() - t0, clamped

    def run_compiled(self, natives: Sequence[compiled_mil.NativeStep], sensors: Sequence[Mapping[str, Sensor]]
                     ) -> tuple[float, list[int]]:
        vehicle = compiled_mil.full_car_plant(self.setup, self.inputs.dt_s, self.inputs.height_m,
                                              self.inputs.height_rate_m_s, self.out_c, self.out_b, self.now_c,
                                              self.now_b)
        return compiled_mil.run_loop(natives, sensors, vehicle, self.x, self.n, self.sub, self.exo_rad,
                                     self.theta_min0, self.commands)


def corner_sensors(car: FullCarDesign, sensors_path: str, seed: int | None) -> list[dict[str, Sensor]]:
    """The four sensor models of every corner, each corner on its own noise streams."""
    config = load_sensors(sensors_path, control_rate_hz(*load_contract()))
    streams = []
    for c in car.corners:
        streams.append(make_sensors(config, corner_sensor_seed(c.sensor_stream, seed)))
    return streams


def corner_controllers(car: FullCarDesign, firmware_path: str, artifacts: Mapping[str, str],
                       firmware: str = "python") -> list[FirmwareController]:
    """One firmware step instance per corner, each from its axle's (checked) artifact, in build
    ``firmware`` (python, or c: each corner its own compiled twin, ``firmware_model.c_law``)."""
    params = load_firmware_params(firmware_path)
    arts = {axle: axle_artifact(car, axle, artifacts.get(axle)) for axle in AXLES}
    return [as_firmware(FirmwareController(arts[c.axle], c.design, params), firmware)   # type: ignore[misc]
            for c in car.corners]


def run_request(req: FullCarRequest) -> FullCarResult:
    """Passive and (unless ``passive_only``) SAVGS runs of one request."""
    if req.duration_s is not None and not req.duration_s > 0:
        raise ValueError(f"duration must be > 0, got {req.duration_s}")
    car = load_full_car(req.full_car_path)
    actuator = load_actuator(req.actuator_path)
    inputs = full_car_inputs(car, req.scenarios_path, req.scenario, PLANT_STEP_S, req.duration_s, req.seed)
    if req.limits is not None:
        inputs = dataclasses.replace(inputs, limits=req.limits)
    controllers = [] if req.passive_only else corner_controllers(car, req.firmware_path, req.artifacts,
                                                                 req.firmware)
    passive = run_passive(car, actuator, inputs)
    active = None
    if not req.passive_only:
        active = run_savgs(car, actuator, inputs, controllers, corner_sensors(car, req.sensors_path, req.seed))
    max_cmd = controllers[0].max_speed_rad_s if controllers else math.inf
    return FullCarResult(req, car, inputs, passive, active, max_cmd)


def available_scenarios(full_car_path: str = str(DEFAULT_FULL_CAR_PATH)) -> tuple[str, ...]:
    return scenario_names(load_full_car(full_car_path))


def table3(base: FullCarRequest | None = None, duration_s: float | None = None) -> dict[str, Any]:
    """Table 3: roads A-C (60 s at 100 km/h unless ``duration_s``), continuous limits; the 16
    SAVGS/passive ratios beside the paper's, plus each run's energy residual and limit check."""
    base = base or FullCarRequest(scenario="road_a")
    rows: dict[str, Any] = {}
    runs = {}
    for road in TABLE3_ROADS:
        req = dataclasses.replace(base, scenario=road, limits=TABLE3_LIMITS,
                                  duration_s=duration_s if duration_s is not None else base.duration_s)
        res = run_request(req)
        if abs(res.inputs.speed_m_s * 3.6 - TABLE3_SPEED_KM_H) > 1e-9:
            raise ValueError(f"{road} runs at {res.inputs.speed_m_s * 3.6:g} km/h, Table 3 is at 100 km/h")
        runs[road] = res.report()
    for key, paper in TABLE3_PAPER.items():
        rows[key] = {road: {"measured": runs[road]["ratio"][key], "paper": paper[i],
                            "difference": runs[road]["ratio"][key] - paper[i]}
                     for i, road in enumerate(TABLE3_ROADS)}
    return {"limits": TABLE3_LIMITS, "duration_s": runs["road_a"]["duration_s"], "ratios": rows,
            "runs": {road: {k: runs[road][k] for k in ("passive", "savgs", "energy_residual_rel",
                                                        "limits_respected", "realtime_factor")}
                     for road in TABLE3_ROADS}}


def render_table3(table: Mapping[str, Any]) -> str:
    """Markdown of ``table3``: measured (paper) per road."""
    lines = ["| ratio SAVGS/passive | " + " | ".join(TABLE3_ROADS) + " |",
             "|---|" + "---|" * len(TABLE3_ROADS)]
    for key, row in table["ratios"].items():
        cells = [f"{row[r]['measured']:.3f} ({row[r]['paper']:.3f})" for r in TABLE3_ROADS]
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def fig25(result: FullCarResult) -> dict[str, Any]:
    """The §4.3 bump figures beside the paper's (reductions are 1 − SAVGS/passive)."""
    rep = result.report()
    r = rep["ratio"]
    return {
        "measured": {"cm_acc_rms_reduction": 1.0 - r["cm_acc_rms"],
                     "pitch_acc_rms_reduction": 1.0 - r["pitch_acc_rms"],
                     "tire_force_dyn_rms_front_reduction": 1.0 - r["tire_force_dyn_rms_front"],
                     "tire_force_dyn_rms_rear_reduction": 1.0 - r["tire_force_dyn_rms_rear"],
                     "cm_height_min_m": {k: rep[k]["cm_height_min_m"] for k in ("passive", "savgs")},
                     "pitch_angle_max_deg": {k: rep[k]["pitch_angle_max_deg"] for k in ("passive", "savgs")},
                     "power_peak_total_w": rep["savgs"]["power_peak_total_w"]},
        "paper": FIG25_PAPER, "energy_residual_rel": rep["energy_residual_rel"],
        "limits_respected": rep["limits_respected"], "limits": rep["limits"],
    }

