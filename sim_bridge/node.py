"""The simulator bridge as a bus node: the rest of the vehicle behind one corner's frames.

One job: couple the nonlinear plant (``sim_bridge.plant``, RK4 at ``plant_step_s`` <= 0.25 ms,
DESIGN.md §3) to the wire contract (``dbc.contract``: the corner's frames and signals):
command frames in (``sim_bridge.drive_link``), sensor frames out. ``SimNode`` is pure and
clock-free (virtual seconds from the run start; plant step k starts at t_k = k dt); its
real-time pacing on a bus is ``sim_bridge.realtime``.

* ``advance(until_s, received)`` integrates every step whose start t_k < until_s, so afterwards
  the state sits at the first grid point >= until_s. Causal: a command that arrives after
  until_s has a timestamp > until_s and acts from a later step anyway.
* Sensor frames: every node samples at the control rate the DBC sets, at its own phase
  (``config/sensors.yaml``). A sample instant s uses the plant output of the latest step start
  <= s, OUT[floor(s/dt)]; when s is the grid point the state has just reached, the output is
  evaluated there (``plant.outputs_now``), bit-identical to what the next step records. Values go
  through the sensor models (noise, 200 Hz filter, saturation/wrap, quantisation) and the codec
  (``dbc.e2e.E2ESender``: one alive counter per frame); ``msg.timestamp`` is the sample instant.
  Roles (z DOWN): sprung/unsprung acceleration = OUT_ZS_ACC/OUT_ZU_ACC (kinematic, i.e. gravity
  compensated), deflection = OUT_TRAVEL (wheel travel z_H from nominal ride height, extension
  positive), SL angle = encoder of (θ_SL − θ_SL^(min)) mod 2π; drive status: speed = the true SL
  speed saturated to the DBC range, enabled = a valid command is live, torque/power/speed
  limited = OUT_LIMITED split by the bound of the drive's torque window that clamps; over-temp
  and drive fault 0 (no thermal or fault model).
* Ground truth: OUT per plant step, the followed command per step, and the applied commands
  (``sim_bridge.groundtruth``).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np

from common.config import ConfigError, bounded, load_yaml
from common.paths import config_file
from common.rt import RealtimeConfig
from common.units import TWO_PI
from dbc.codec import Codec, load_codec
from dbc.contract import CornerWiring, control_rate_hz, network_dbc_path, resolve_network
from dbc.e2e import E2ESender
from dbc.secoc import SecOc
from firmware_model.vehicle import CornerDesign, corner_design, load_vehicle
from sim_bridge import actuator as act
from sim_bridge import plant
from sim_bridge.drive_link import GRID_TOL_STEPS, DriveCommandParams, DriveLink
from sim_bridge.groundtruth import GroundTruth, energy_residual_rel, limit_figures, run_metrics
from sim_bridge.scenarios import ScenarioInputs, load_scenario, scenario_inputs
from sim_bridge.sensors import SENSOR_OF_ROLE, Sensor, SensorParams, SensorsConfig, load_sensors, make_sensors

MAX_PLANT_STEP_S = 2.5e-4  # DESIGN §3: random roads at 100 km/h carry content to ~280 Hz
PERIOD_RTOL = 1e-9  # a sensor period and the DBC cycle time must agree to this
LIMIT_RTOL = 1e-9  # float round-off of a torque clamped at a bound of the drive's window
NOT_MODELLED = 0  # status bits of effects the drive model does not have
# The plant output each measured input role reads (z down; the encoder is computed from θ_SL).
PLANT_OUTPUT_OF_ROLE = {"sprung_acc_m_s2": plant.OUT_ZS_ACC, "unsprung_acc_m_s2": plant.OUT_ZU_ACC,
                        "deflection_m": plant.OUT_TRAVEL}

DEFAULT_SIM_CONFIG = config_file("sim.yaml")



# ----------------------------------------------------------------------------- configuration

@dataclasses.dataclass(frozen=True)
class PacingParams:
    """Wall-clock pacing of ``run_realtime`` (DESIGN §6)."""

    align_to_grid: bool = False   # virtual 0 on the sensors' sample grid on CLOCK_REALTIME (from the epoch)


@dataclasses.dataclass(frozen=True)
class SimFiles:
    """Configuration the node is built from; relative paths are relative to sim.yaml."""

    vehicle: str
    actuator: str
    sensors: str
    scenarios: str
    network: str
    full_car: str = "full_car.yaml"   # the four-corner car (a multi-corner network's node, sim_bridge.full_car_node)


@dataclasses.dataclass(frozen=True)
class SimConfig:
    plant_step_s: float = bounded(gt=0.0, le=MAX_PLANT_STEP_S, unit="s")
    files: SimFiles
    drive: DriveCommandParams
    realtime: RealtimeConfig
    pacing: PacingParams


def load_sim_config(path: str | Path = DEFAULT_SIM_CONFIG) -> SimConfig:
    """Read ``config/sim.yaml``; file paths come back resolved against its directory."""
    cfg = load_yaml(SimConfig, path)
    base = Path(path).resolve().parent
    files = SimFiles(**{f.name: str(base / getattr(cfg.files, f.name)) for f in dataclasses.fields(SimFiles)})
    return dataclasses.replace(cfg, files=files)


# ----------------------------------------------------------------------------- the node

@dataclasses.dataclass
class _Schedule:
    """One sensor node's frame: its sensors, sample grid and E2E counter."""

    frame: str
    sensors: tuple[tuple[str, str, Sensor], ...]  # (signal, input role, sensor) sampled together
    phase_s: float
    period_s: float
    index: int = 0
    sent: int = 0
    next_s: float = 0.0

    def __post_init__(self) -> None:
        self.next_s = self.phase_s

    def step_on(self) -> None:
        """After a frame: next sample instant (by multiplication, no drift)."""
        self.index += 1
        self.sent += 1
        self.next_s = self.phase_s + self.index * self.period_s


class GridNode(ABC):
    """What every simulator node shares: the plant steps of ``dt_s`` up to ``n_steps``, the sensor
    frames' schedules on one sample grid, and ``advance`` (take frames, integrate, emit). A node sets
    ``dt_s``, ``n_steps``, ``_k``, ``_until_s``, ``_schedules``, ``_entries`` and ``_sender`` and
    implements ``_receive``, ``_integrate_to`` and ``_port_row``."""

    dt_s: float
    n_steps: int
    _k: int
    _until_s: float
    _schedules: list[_Schedule]
    _entries: list[Any]
    _sender: E2ESender

    @property
    def step_index(self) -> int:
        """Number of plant steps integrated; the state is at ``step_index * dt_s``."""
        return self._k

    @property
    def until_s(self) -> float:
        """Virtual time the node has been advanced to."""
        return self._until_s

    @property
    def end_time_s(self) -> float:
        """End of the scenario inputs: no step starts at or after it."""
        return self.n_steps * self.dt_s

    @property
    def sample_period_s(self) -> float:
        """The sensor nodes' sample period (one grid: the DBC's cycle time of the input frames)."""
        return self._schedules[0].period_s

    @property
    def frames_sent(self) -> dict[str, int]:
        return {s.frame: s.sent for s in self._schedules}

    @property
    @abstractmethod
    def drive_links(self) -> tuple[DriveLink, ...]:
        """Every corner's command receiver."""

    def set_time_base(self, epoch_s: float) -> None:
        """Virtual time + ``epoch_s`` is the network's time base (HIL: the wall-clock time of virtual
        0): the SecOC freshness of the frames sent and received is counted on it (``dbc.secoc``)."""
        if self._sender.auth is not None:
            self._sender.auth.offset_s = epoch_s
        for link in self.drive_links:
            if link.auth is not None:
                link.auth.offset_s = epoch_s

    def next_frame_time_s(self) -> float | None:
        """Earliest sample instant not yet sent, or None when no frame is left in the run."""
        times = [s.next_s for s in self._schedules if _row_of(s.next_s, self.dt_s) < self.n_steps]
        return min(times) if times else None

    def advance(self, until_s: float, received: Sequence[can.Message] = ()) -> list[can.Message]:
        """Take the frames received so far (timestamps in virtual time), integrate every step
        that starts before ``until_s`` and return the sensor frames of the instants ≤ until_s."""
        if until_s < self._until_s - GRID_TOL_STEPS * self.dt_s:
            raise ValueError(f"advance: until_s {until_s} is before the node's time {self._until_s}")
        self._until_s = max(self._until_s, until_s)
        self._receive(received)
        k_end = min(self.n_steps, math.ceil(until_s / self.dt_s - GRID_TOL_STEPS))
        self._integrate_to(k_end)
        return emit_due(self._entries, self._sender, until_s + GRID_TOL_STEPS * self.dt_s, self.n_steps,
                        self.dt_s, self._port_row)

    @abstractmethod
    def _receive(self, received: Sequence[can.Message]) -> None:
        """Hand the received frames to the node's drive(s)."""

    @abstractmethod
    def _integrate_to(self, k_end: int) -> None:
        """Integrate the plant up to step ``k_end``."""

    @abstractmethod
    def _port_row(self, port: CornerPort, k: int) -> tuple[np.ndarray, bool]:
        """The plant output row of ``port``'s corner at step ``k`` and whether the drive was live."""


class SimNode(GridNode):
    """Plant + drive + sensor nodes behind the bus; see the module docstring for the rules.

    ``inputs``: the scenario's exogenous inputs at the plant's half steps (its ``dt_s`` is the
    plant step, ≤ 0.25 ms; the run ends with them). ``sensors``: the sensor node models;
    ``codec``: the wire contract; ``drive``: the drive's command interface. ``limit_set`` and
    ``theta_e_offset_deg`` (the exogenous SL angle θ_e − θ_SL^(min): the run starts in static
    equilibrium there) default to the scenario's. ``sensor_seed`` re-seeds every sensor's noise.
    """

    def __init__(self, corner: CornerDesign, actuator: act.ActuatorParams, inputs: ScenarioInputs,
                 sensors: SensorsConfig, codec: Codec, drive: DriveCommandParams, wiring: CornerWiring, *,
                 limit_set: str | None = None, theta_e_offset_deg: float | None = None,
                 sensor_seed: int | None = None) -> None:
        if not 0.0 < inputs.dt_s <= MAX_PLANT_STEP_S:
            raise ValueError(f"plant step {inputs.dt_s} s: must be in (0, {MAX_PLANT_STEP_S}] s (DESIGN §3)")
        self.corner = corner
        self.inputs = inputs
        self.codec = codec
        self.drive = drive
        self.dt_s = inputs.dt_s
        self.limit_set = inputs.limits if limit_set is None else limit_set
        self.theta_e_offset_deg = inputs.theta_e_offset_deg if theta_e_offset_deg is None else theta_e_offset_deg
        self.setup = plant.plant_setup(corner, actuator, self.limit_set, locked=False)
        self._h = np.ascontiguousarray(inputs.height_m, dtype=float)
        self._hd = np.ascontiguousarray(inputs.height_rate_m_s, dtype=float)
        self._f = np.ascontiguousarray(-inputs.force_up_n, dtype=float)  # the plant wants force DOWN
        self.n_steps = (inputs.time_s.size - 1) // 2
        self._x = plant.equilibrium_state(self.setup, corner.theta_sl_from_offset(self.theta_e_offset_deg))
        self.x_start = self._x.copy()
        self._out = np.zeros((self.n_steps, plant.OUT_SIZE))
        self._omega = np.zeros(self.n_steps)
        self._live = np.zeros(self.n_steps, dtype=bool)
        self._k = 0
        self._until_s = 0.0
        self._peek = np.zeros(plant.OUT_SIZE)
        self._peek_k = -1
        self.wiring = wiring
        self.port = CornerPort(codec, wiring, drive, self.dt_s, make_sensors(sensors, sensor_seed), sensors,
                               corner.theta_sl_min0_rad, self.setup.dv)
        self.link = self.port.link
        self._sender = E2ESender(codec)
        self._schedules = self.port.schedules
        self._entries = due_order(codec, [self.port])
        self._warm_up()

    # -- the core --------------------------------------------------------------------------

    def ground_truth(self) -> GroundTruth:
        """The run so far (steps 0 .. step_index − 1)."""
        k = self._k
        log_rows = np.array(self.link.log, dtype=float).reshape(-1, 6)
        return GroundTruth(
            scenario=self.inputs.name, dt_s=self.dt_s, static_tyre_load_n=self.corner.static_tyre_load_n,
            out=self._out[:k].copy(), omega_cmd_rad_s=self._omega[:k].copy(), command_live=self._live[:k].copy(),
            cmd_step=log_rows[:, 0].astype(np.int64), cmd_time_s=log_rows[:, 1],
            cmd_counter=log_rows[:, 2].astype(np.int64), cmd_mode=log_rows[:, 3].astype(np.int64),
            cmd_speed_rad_s=log_rows[:, 4], cmd_applied_rad_s=log_rows[:, 5],
            watchdog_trip_step=np.array(self.link.trips, dtype=np.int64), x_start=self.x_start.copy(),
            x_end=self._x.copy())

    def metrics(self) -> dict[str, Any]:
        """Per-run figures (DESIGN §8 keys) from the ground truth so far, plus the node's counts."""
        if self._k == 0:
            raise ValueError("metrics: no plant step integrated yet")
        out = self._out[:self._k]
        residual_j, flow_j = plant.energy_residual(self.setup, self.x_start, self._x)
        return {
            "scenario": self.inputs.name,
            "duration_s": self._k * self.dt_s,
            "plant_step_s": self.dt_s,
            "theta_e_offset_deg": self.theta_e_offset_deg,
            "limits": self.limit_set,
            **run_metrics(out, self.corner.static_tyre_load_n),
            "energy_residual_rel": energy_residual_rel(self.setup, self.x_start, self._x),
            "energy_residual_j": residual_j,
            "energy_flow_j": flow_j,
            "actuator": limit_figures(out, self.setup.dv),
            "frames_sent": self.frames_sent,
            "commands": self.link.counts(),
        }

    def _integrate_to(self, k_end: int) -> None:
        setup, link = self.setup, self.link
        while self._k < k_end:
            k = self._k
            link.prepare(k)
            nxt = link.next_event_step(k, k_end)
            plant.rk4_run(self._x, k, nxt - k, self.dt_s, self._h, self._hd, self._f, link.omega_cmd_rad_s,
                          setup.pv, setup.lk, setup.dv, self._out)
            self._omega[k:nxt] = link.omega_cmd_rad_s
            self._live[k:nxt] = link.live
            self._k = nxt

    # -- sensor frames ---------------------------------------------------------------------

    def _row(self, k: int) -> tuple[np.ndarray, bool]:
        """Outputs at step k and whether a valid command is live there."""
        if k < self._k:
            return self._out[k], bool(self._live[k])
        # k == self._k: the grid point the state has just reached.
        if self._peek_k != k:
            self.link.prepare(k)
            plant.outputs_now(self._x, self._h[2 * k], self._hd[2 * k], self._f[2 * k], self.setup.pv,
                              self.setup.lk, self.setup.dv, self._peek)
            self._peek_k = k
        return self._peek, self.link.live

    @property
    def drive_links(self) -> tuple[DriveLink, ...]:
        return (self.link,)

    def _receive(self, received: Sequence[can.Message]) -> None:
        self.link.receive(received)

    def _port_row(self, port: CornerPort, k: int) -> tuple[np.ndarray, bool]:
        return self._row(k)

    def _warm_up(self) -> None:
        """Compile the plant and its energy balance before any pacing starts (numba JIT, ~2 s
        the first time in a process)."""
        scratch = np.zeros((1, plant.OUT_SIZE))
        s = self.setup
        plant.rk4_run(self._x.copy(), 0, 1, self.dt_s, self._h, self._hd, self._f, 0.0, s.pv, s.lk, s.dv, scratch)
        plant.outputs_now(self._x, self._h[0], self._hd[0], self._f[0], s.pv, s.lk, s.dv, scratch[0])
        plant.energy_residual(s, self._x, self._x)


class CornerPort:
    """One corner's side of the bus: its sensor nodes (one ``_Schedule`` per input frame, the
    sensor models, in DBC frame-ID order), its drive's command receiver (``DriveLink``) and the
    drive-status values it sends (module docstring: roles, z down). Plant-free: the node that
    owns the plant hands it the output row of the sample instant (``plant.OUT_*``)."""

    def __init__(self, codec: Codec, wiring: CornerWiring, drive: DriveCommandParams, dt_s: float,
                 models: Mapping[str, Sensor], sensors: SensorsConfig, theta_sl_min0_rad: float,
                 dv: np.ndarray, secoc: SecOc | None = None) -> None:
        self.wiring = wiring
        self.link = DriveLink(codec, wiring, drive, dt_s, secoc)
        self._theta_min0_rad = theta_sl_min0_rad
        self._dv = dv
        by_frame: dict[str, dict[str, str]] = {}
        for role, ref in wiring.inputs.items():
            if role in SENSOR_OF_ROLE:
                by_frame.setdefault(ref.frame, {})[ref.signal] = role
        self.schedules = [_schedule(codec, frame, roles, models, sensors) for frame, roles in by_frame.items()]
        self.schedules.sort(key=lambda s: codec.frame(s.frame).frame_id)  # same-instant frames in ID order
        status_refs = {**wiring.drive_status, "drive_fault": wiring.inputs["drive_fault"]}
        self._status_of = {f: tuple((role, ref.signal) for role, ref in status_refs.items() if ref.frame == f)
                           for f in by_frame}
        speed = wiring.drive_status["sl_speed_rad_s"]
        self._speed_range = codec.frame(speed.frame).ranges[speed.signal]

    def signals(self, schedule: _Schedule, row: np.ndarray, live: bool) -> dict[str, float]:
        """The signal values of ``schedule``'s frame at a sample instant whose plant outputs are
        ``row`` (``live``: a valid command is live there); draws one sample of each sensor."""
        signals = {sig: sensor.sample(self._true_value(role, row)) for sig, role, sensor in schedule.sensors}
        status = self._status_of[schedule.frame]
        if status:
            values = self._drive_status(row, live)
            signals.update({sig: values[role] for role, sig in status})
        return signals

    def _true_value(self, role: str, row: np.ndarray) -> float:
        """The plant quantity an input role measures (z down; encoder from θ_SL^(min), one turn)."""
        if role == "sl_angle_rad":
            return (float(row[plant.OUT_TH_SL]) - self._theta_min0_rad) % TWO_PI
        return float(row[PLANT_OUTPUT_OF_ROLE[role]])

    def _drive_status(self, row: np.ndarray, live: bool) -> dict[str, float]:
        lo, hi = self._speed_range
        torque_lim, power_lim, speed_lim = self._limit_flags(float(row[plant.OUT_TORQUE]),
                                                             float(row[plant.OUT_W_SL]),
                                                             row[plant.OUT_LIMITED] > 0.0)
        return {"sl_speed_rad_s": min(max(float(row[plant.OUT_W_SL]), lo), hi), "enabled": int(live),
                "torque_limited": torque_lim, "power_limited": power_lim, "speed_limited": speed_lim,
                "over_temp": NOT_MODELLED, "drive_fault": NOT_MODELLED}

    def _limit_flags(self, torque_n_m: float, omega_rad_s: float, limited: bool) -> tuple[int, int, int]:
        """Which bound of ``actuator.torque_window`` clamps: torque, power, or back-EMF (speed)."""
        if not limited:
            return 0, 0, 0
        dv = self._dv
        t_max = dv[act.DV_TORQUE_MAX]
        if abs(abs(torque_n_m) - t_max) <= LIMIT_RTOL * t_max:
            return 1, 0, 0
        p_max = dv[act.DV_POWER_MAX]
        power = torque_n_m * omega_rad_s + dv[act.DV_R_OUT] * torque_n_m * torque_n_m
        if abs(power - p_max) <= LIMIT_RTOL * p_max:
            return 0, 1, 0
        return 0, 0, 1


def due_order(codec: Codec, ports: Sequence[CornerPort]) -> list[tuple[_Schedule, CornerPort]]:
    """Every sensor frame of ``ports`` with its port, in DBC frame-ID order (same-instant frames
    go on the bus in that order)."""
    entries = [(s, p) for p in ports for s in p.schedules]
    entries.sort(key=lambda e: codec.frame(e[0].frame).frame_id)
    return entries


def emit_due(entries: Sequence[tuple[_Schedule, CornerPort]], sender: E2ESender, limit_s: float, n_steps: int,
             dt_s: float, row_at: Callable[[CornerPort, int], tuple[np.ndarray, bool]]) -> list[can.Message]:
    """The sensor frames of every sample instant ≤ ``limit_s`` (earliest first, ties in the order
    of ``entries``), each from the plant outputs of the latest step start ≤ its instant
    (``row_at(port, k)``: outputs at step k and whether a command is live); instants on or after
    the run's last step (``n_steps``) are never sent."""
    frames: list[can.Message] = []
    while True:
        best, t = None, limit_s
        for entry in entries:
            ts = entry[0].next_s
            if ts <= t and (best is None or ts < t) and _row_of(ts, dt_s) < n_steps:
                best, t = entry, ts
        if best is None:
            return frames
        schedule, port = best
        row, live = row_at(port, _row_of(t, dt_s))
        frames.append(sender.encode(schedule.frame, port.signals(schedule, row, live), t))
        schedule.step_on()


def _row_of(instant_s: float, dt_s: float) -> int:
    """The plant step whose start is the latest ≤ ``instant_s``."""
    return math.floor(instant_s / dt_s + GRID_TOL_STEPS)


def _schedule(codec: Codec, frame: str, roles: Mapping[str, str], models: Mapping[str, Sensor],
              config: SensorsConfig) -> _Schedule:
    """A frame's sample grid (signal -> input role), after checking the sensors against the DBC
    (one node, one grid, the DBC's cycle time and the sensor's wire grid)."""
    spec = codec.frame(frame)
    message = codec.database.get_message_by_name(frame)
    first: SensorParams | None = None
    names = {sig: SENSOR_OF_ROLE[role] for sig, role in roles.items()}
    for sig, name in names.items():
        p: SensorParams = getattr(config, name)
        dbc_sig = message.get_signal_by_name(sig)
        lo, hi = spec.ranges[sig]
        if p.wire_scale != dbc_sig.scale or p.range_min < lo or p.range_max > hi:
            raise ConfigError("sensors", name, f"wire grid {p.wire_scale} [{p.range_min}, {p.range_max}] does not "
                              f"fit DBC {frame}.{sig} ({dbc_sig.scale} [{lo}, {hi}])")
        if first is None:
            first = p
        elif (p.sample_rate_hz, p.phase_offset_s) != (first.sample_rate_hz, first.phase_offset_s):
            raise ConfigError("sensors", f"{name}.phase_offset_s", f"one frame ({frame}) needs one sample grid: "
                              "phase_offset_s must equal that of the frame's other sensor")
    assert first is not None
    if spec.cycle_time_s is None or abs(spec.cycle_time_s - first.period_s) > PERIOD_RTOL * first.period_s:
        raise ConfigError("sensors", f"{next(iter(names.values()))}.sample_rate_hz",
                          f"period {first.period_s} s differs from DBC {frame} GenMsgCycleTime {spec.cycle_time_s} s")
    return _Schedule(frame, tuple((sig, roles[sig], models[name]) for sig, name in names.items()),
                     first.phase_offset_s, first.period_s)


def node_from_config(config: SimConfig, scenario: str, duration_s: float | None = None, *,
                     road_seed: int | None = None, sensor_seed: int | None = None,
                     codec: Codec | None = None, limit_set: str | None = None) -> SimNode:
    """Build a node from ``config/sim.yaml`` and the files it names (ConfigError / DbcError /
    ValueError on bad input)."""
    files = config.files
    codec = codec or load_codec(network_dbc_path(files.network))
    network = resolve_network(codec, files.network)
    if len(network.corners) != 1:
        raise ConfigError(files.network, "corners", f"the quarter-car node plays one corner, got "
                          f"{len(network.corners)}")
    wiring = network.corners[0]
    corner = corner_design(load_vehicle(files.vehicle), wiring.axle)
    actuator = act.load_actuator(files.actuator)
    sensors = load_sensors(files.sensors, control_rate_hz(codec, network))
    inputs = scenario_inputs(load_scenario(files.scenarios, scenario), config.plant_step_s, duration_s, road_seed)
    return SimNode(corner, actuator, inputs, sensors, codec, config.drive, wiring,
                   sensor_seed=sensor_seed, limit_set=limit_set)
