"""The simulator bridge for the whole car: the full-car plant behind every corner's frames (§4.3).

One job: couple the nonlinear full car (``sim_bridge.full_car_plant``: heave/pitch/roll body,
four SAVGS corners, RK4 at ``plant_step_s``) to the vehicle network's contract
(``config/network_full.yaml`` through ``dbc.contract``): per corner one ``node.CornerPort`` (its
sensor node frames, its drive's command receiver, its drive status), built from the contract's
corners, matched to the plant's corners by name (corners are data: nothing here names one). The
rules are ``sim_bridge.node``'s, per corner: ``advance(until_s, received)`` integrates every step
whose start is before ``until_s`` with each drive following its own last valid command (ZOH,
watchdog), and emits every corner frame of the sample instants ≤ until_s from the plant outputs
of the latest step start ≤ the instant, same-instant frames in DBC frame-ID order. The node has
``SimNode``'s interface (``sim_bridge.realtime`` paces it on a bus unchanged).

Sensor noise: each corner on its own streams, ``sensors.corner_sensor_seed(stream, seed)`` of the
corner's ``sensor_stream`` in config/full_car.yaml (the same streams as the full-car MIL).

Ground truth (``FullCarTruth``): per plant step the corner outputs ``OUT``, the body outputs, the
speed each drive followed and whether its command was live; start and end states (energy
balance, DESIGN §3).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np

from common.atomic import atomic_open
from common.config import ConfigError
from dbc.codec import Codec, load_codec
from dbc.contract import Network, control_rate_hz, network_dbc_path, resolve_network
from dbc.e2e import E2ESender
from dbc.secoc import SecOc, load_secoc
from firmware_model.full_car import FullCarDesign, load_full_car
from sim_bridge import actuator as act
from sim_bridge import full_car_plant as fc
from sim_bridge import plant
from sim_bridge.drive_link import DriveCommandParams, DriveLink
from sim_bridge.full_car_roads import FullCarInputs, full_car_inputs, scenario_names
from sim_bridge.node import MAX_PLANT_STEP_S, CornerPort, GridNode, SimConfig, due_order
from sim_bridge.sensors import SensorsConfig, corner_sensor_seed, load_sensors, make_sensors


@dataclasses.dataclass(frozen=True, eq=False)
class FullCarTruth:
    """What happened in one full-car run, per plant step k (t_k = k dt_s), corners in the plant's
    order (``corners``): ``out_c[k, i]`` corner outputs (``plant.OUT_*``), ``out_b[k]`` body
    outputs (``full_car_plant.BO_*``), ``omega_cmd_rad_s[k, i]`` the speed drive i followed,
    ``command_live[k, i]`` its command within the watchdog timeout."""

    scenario: str
    dt_s: float
    corners: tuple[str, ...]
    out_c: np.ndarray
    out_b: np.ndarray
    omega_cmd_rad_s: np.ndarray
    command_live: np.ndarray
    x_start: np.ndarray
    x_end: np.ndarray

    def save(self, path: str | Path) -> None:
        """Write an uncompressed ``.npz`` atomically."""
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        arrays["scenario"] = np.array(self.scenario)
        arrays["corners"] = np.array(self.corners)
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> FullCarTruth:
        with np.load(path) as data:
            kwargs: dict[str, Any] = {f.name: data[f.name] for f in dataclasses.fields(cls)}
        kwargs["scenario"] = str(kwargs["scenario"])
        kwargs["dt_s"] = float(kwargs["dt_s"])
        kwargs["corners"] = tuple(str(c) for c in kwargs["corners"])
        return cls(**kwargs)


class FullCarNode(GridNode):
    """Full-car plant + four drives + every corner's sensor node behind the bus (module docstring).

    ``inputs``: the road under each tyre at the plant's half steps (``full_car_roads``; its
    ``dt_s`` is the plant step). ``network``: the contract whose corners (by name) are the car's.
    ``limit_set`` and ``theta_e_offset_deg`` default to the scenario's; ``sensor_seed`` is mixed
    into every corner's noise streams."""

    def __init__(self, car: FullCarDesign, actuator: act.ActuatorParams, inputs: FullCarInputs,
                 sensors: SensorsConfig, codec: Codec, drive: DriveCommandParams, network: Network, *,
                 limit_set: str | None = None, theta_e_offset_deg: float | None = None,
                 sensor_seed: int | None = None, secoc: SecOc | None = None) -> None:
        if not 0.0 < inputs.dt_s <= MAX_PLANT_STEP_S:
            raise ValueError(f"plant step {inputs.dt_s} s: must be in (0, {MAX_PLANT_STEP_S}] s (DESIGN §3)")
        names = [c.name for c in car.corners]
        wired = {w.name: w for w in network.corners}
        if sorted(wired) != sorted(names):
            raise ConfigError(network.source, "corners", f"the full-car node plays the car's corners "
                              f"{', '.join(names)}; the network has {', '.join(wired) or 'none'}")
        if network.secoc is not None and secoc is None:   # fail closed, as the ECU
            raise ConfigError(network.source, "secoc", "the network authenticates its frames: the corner units "
                              "need its key (dbc.secoc.load_secoc)")
        self.car = car
        self.inputs = inputs
        self.codec = codec
        self.dt_s = inputs.dt_s
        self.limit_set = inputs.limits if limit_set is None else limit_set
        self.theta_e_offset_deg = inputs.theta_e_offset_deg if theta_e_offset_deg is None else theta_e_offset_deg
        self.setup = fc.full_car_setup(car, actuator, self.limit_set, locked=False)
        self._h = np.ascontiguousarray(inputs.height_m, dtype=float)
        self._hd = np.ascontiguousarray(inputs.height_rate_m_s, dtype=float)
        self.n_steps = (inputs.time_s.size - 1) // 2
        self._x = fc.equilibrium_state(self.setup, np.array([c.design.theta_sl_from_offset(self.theta_e_offset_deg)
                                                             for c in car.corners]))
        self.x_start = self._x.copy()
        n = fc.N_CORNERS
        self._out_c = np.zeros((self.n_steps, n, plant.OUT_SIZE))
        self._out_b = np.zeros((self.n_steps, fc.BODY_OUT_SIZE))
        self._omega = np.zeros((self.n_steps, n))
        self._live = np.zeros((self.n_steps, n), dtype=bool)
        self._cmd = np.zeros(n)
        self._k = 0
        self._until_s = 0.0
        self._peek_c = np.zeros((n, plant.OUT_SIZE))
        self._peek_b = np.zeros(fc.BODY_OUT_SIZE)
        self._peek_k = -1
        self.ports = tuple(
            CornerPort(codec, wired[c.name], drive, self.dt_s,
                       make_sensors(sensors, corner_sensor_seed(c.sensor_stream, sensor_seed)), sensors,
                       c.design.theta_sl_min0_rad, self.setup.dv[i], secoc)
            for i, c in enumerate(car.corners))
        self._index = {id(p): i for i, p in enumerate(self.ports)}
        self._links = tuple(p.link for p in self.ports)
        self._command_ids = frozenset(codec.frame(f).frame_id for f in network.command_frames)
        self.ignored_frames = 0   # received frames that are no command frame (never decoded)
        self._sender = E2ESender(codec, secoc.sender() if secoc is not None else None)
        self._schedules = [s for p in self.ports for s in p.schedules]
        self._entries = due_order(codec, self.ports)
        periods = {s.period_s for s in self._schedules}
        if len(periods) != 1:
            raise ConfigError(network.source, "corners", f"every corner frame must share one sample grid, got "
                              f"periods {sorted(periods)} s")
        self._warm_up()

    @property
    def drive_links(self) -> tuple[DriveLink, ...]:
        return self._links

    def _receive(self, received: Sequence[can.Message]) -> None:
        """Every drive sees every command frame and keeps its own corner's command; the rest
        (own echoes, status) never reaches the drives."""
        if received:
            commands = [m for m in received if m.arbitration_id in self._command_ids]
            self.ignored_frames += len(received) - len(commands)
            if commands:
                for link in self._links:
                    link.receive(commands)

    def ground_truth(self) -> FullCarTruth:
        k = self._k
        return FullCarTruth(scenario=self.inputs.name, dt_s=self.dt_s, corners=tuple(c.name for c in self.car.corners),
                            out_c=self._out_c[:k].copy(), out_b=self._out_b[:k].copy(),
                            omega_cmd_rad_s=self._omega[:k].copy(), command_live=self._live[:k].copy(),
                            x_start=self.x_start.copy(), x_end=self._x.copy())

    def metrics(self) -> dict[str, Any]:
        """The node's own figures: duration, energy balance of the run so far, frames sent and,
        per corner, the commands its drive received, applied and rejected (``DriveLink.counts``).
        The §8 full-car figures are computed from ``ground_truth`` by the orchestration."""
        if self._k == 0:
            raise ValueError("metrics: no plant step integrated yet")
        residual_j, flow_j = fc.energy_residual(self.setup, self.x_start, self._x)
        return {
            "scenario": self.inputs.name,
            "vehicle": "full",
            "duration_s": self._k * self.dt_s,
            "plant_step_s": self.dt_s,
            "theta_e_offset_deg": self.theta_e_offset_deg,
            "limits": self.limit_set,
            "energy_residual_rel": abs(residual_j) / flow_j if flow_j > 0.0 else abs(residual_j),
            "energy_residual_j": residual_j,
            "energy_flow_j": flow_j,
            "frames_sent": self.frames_sent,
            "commands": {p.wiring.name: p.link.counts() for p in self.ports},
            "ignored_frames": self.ignored_frames,
        }

    # -- the core --------------------------------------------------------------------------

    def _integrate_to(self, k_end: int) -> None:
        s, links, cmd = self.setup, self._links, self._cmd
        while self._k < k_end:
            k = self._k
            nxt = k_end
            for i, link in enumerate(links):
                link.prepare(k)
                nxt = min(nxt, link.next_event_step(k, k_end))
                cmd[i] = link.omega_cmd_rad_s
            fc.rk4_run(self._x, k, nxt - k, self.dt_s, self._h, self._hd, cmd, s.bv, s.jac, s.pv, s.lk, s.dv,
                       self._out_c, self._out_b)
            self._omega[k:nxt] = cmd
            self._live[k:nxt] = [link.live for link in links]
            self._k = nxt

    def _port_row(self, port: CornerPort, k: int) -> tuple[np.ndarray, bool]:
        """Corner outputs of ``port`` at step k and whether its command is live there."""
        i = self._index[id(port)]
        if k < self._k:
            return self._out_c[k, i], bool(self._live[k, i])
        if self._peek_k != k:  # k == self._k: the grid point the state has just reached
            for link in self._links:
                link.prepare(k)
            s = self.setup
            fc.outputs_now(self._x, self._h[2 * k], self._hd[2 * k], s.bv, s.jac, s.pv, s.lk, s.dv,
                           self._peek_c, self._peek_b)
            self._peek_k = k
        return self._peek_c[i], self._links[i].live

    def _warm_up(self) -> None:
        """Compile the plant and its energy balance before any pacing starts (numba JIT)."""
        s = self.setup
        sc_c = np.zeros((1, fc.N_CORNERS, plant.OUT_SIZE))
        sc_b = np.zeros((1, fc.BODY_OUT_SIZE))
        fc.rk4_run(self._x.copy(), 0, 1, self.dt_s, self._h, self._hd, np.zeros(fc.N_CORNERS), s.bv, s.jac, s.pv,
                   s.lk, s.dv, sc_c, sc_b)
        fc.outputs_now(self._x, self._h[0], self._hd[0], s.bv, s.jac, s.pv, s.lk, s.dv, sc_c[0], sc_b[0])
        fc.energy_residual(s, self._x, self._x)


def full_node_from_config(config: SimConfig, scenario: str, duration_s: float | None = None, *,
                          road_seed: int | None = None, sensor_seed: int | None = None,
                          codec: Codec | None = None, limit_set: str | None = None) -> FullCarNode:
    """A full-car node from ``config/sim_full.yaml`` (the files it names; ``files.full_car`` is the
    car, ``files.network`` its contract); ConfigError / DbcError / ValueError on bad input. The
    run seed, as at MIL, sets the random road and is mixed into the sensor noise."""
    files = config.files
    codec = codec or load_codec(network_dbc_path(files.network))
    network = resolve_network(codec, files.network)
    car = load_full_car(files.full_car)
    sensors = load_sensors(files.sensors, control_rate_hz(codec, network))
    inputs = full_car_inputs(car, files.scenarios, scenario, config.plant_step_s, duration_s, road_seed)
    seed = road_seed if sensor_seed is None else sensor_seed
    return FullCarNode(car, act.load_actuator(files.actuator), inputs, sensors, codec, config.drive, network,
                       sensor_seed=seed, limit_set=limit_set, secoc=load_secoc(codec, network))


def node_for_config(config: SimConfig, scenario: str, duration_s: float | None = None, **kw: Any) -> Any:
    """The node the sim config's network asks for: the quarter-car ``SimNode`` for a one-corner
    network, the ``FullCarNode`` otherwise (``savgs sim``)."""
    from sim_bridge.node import node_from_config

    codec = kw.get("codec") or load_codec(network_dbc_path(config.files.network))
    kw["codec"] = codec
    if len(resolve_network(codec, config.files.network).corners) == 1:
        return node_from_config(config, scenario, duration_s, **kw)
    return full_node_from_config(config, scenario, duration_s, **kw)


def check_scenario(config: SimConfig, scenario: str) -> None:
    """``ConfigError`` unless the node of ``config`` can play ``scenario`` (the quarter car's
    scenarios file, or the full car's scenarios with its two-track road)."""
    from sim_bridge.scenarios import load_scenario

    codec = load_codec(network_dbc_path(config.files.network))
    if len(resolve_network(codec, config.files.network).corners) == 1:
        load_scenario(config.files.scenarios, scenario)
        return
    names = scenario_names(load_full_car(config.files.full_car))
    if scenario not in names:
        raise ConfigError(config.files.scenarios, f"scenarios.{scenario}",
                          f"not a full-car scenario (known: {', '.join(names)})")
