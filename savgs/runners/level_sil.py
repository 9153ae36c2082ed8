"""SIL level: the daemon's cycle code and the simulator node in one process, virtual bus and clock.

One job: build the SIL pair for a ``RunRequest`` (``SimNode`` from sim.yaml, ``DaemonConfig``
from daemon.yaml, the DBC codec) and run it with ``savgs.sil.run_sil``; the level keys are
``ecu`` (the daemon's cycle summary), ``drive`` (the ECU states of the commands the drive applied,
``savgs.run_check.drive_view``) and ``bus`` (frames each way, the commands the drive saw).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import can

from daemon.main import DaemonConfig, load_daemon_config
from dbc.contract import control_rate_hz, load_contract
from firmware_model.step import FirmwareController
from savgs.run_check import drive_view
from savgs.runners.request import ActiveRun, RunRequest
from savgs.runners.setup import ScenarioSetup
from savgs.sil import SilResult, run_sil
from sim_bridge.node import SimNode, load_sim_config
from sim_bridge.sensors import load_sensors


@dataclass(frozen=True)
class SilRun:
    """A finished SIL run: the node (its ground truth) and the loop's result."""

    node: SimNode
    daemon: DaemonConfig
    result: SilResult


def run_sil_pair(req: RunRequest, setup: ScenarioSetup, controller: FirmwareController,
                 listener: can.Listener | None = None) -> SilRun:
    """Node and ECU of ``req`` run to the scenario's end; ``listener`` gets every frame (recording)."""
    sim_cfg = load_sim_config(req.configs.sim)
    daemon_cfg = load_daemon_config(req.configs.daemon)
    if req.firmware is not None:
        daemon_cfg = dataclasses.replace(daemon_cfg, firmware=req.firmware)
    codec, network = load_contract(sim_cfg.files.network)
    rate_hz = control_rate_hz(codec, network)
    node = SimNode(setup.corner, setup.actuator, setup.inputs, load_sensors(req.configs.sensors, rate_hz), codec,
                   sim_cfg.drive, network.corners[0], limit_set=setup.inputs.limits, sensor_seed=req.seed)
    result = run_sil(node, daemon_cfg, codec, controller, setup.inputs.theta_e_offset_deg, listener=listener)
    return SilRun(node, daemon_cfg, result)


def run_active(req: RunRequest, setup: ScenarioSetup, controller: FirmwareController) -> ActiveRun:
    """The SAVGS run at SIL."""
    sil = run_sil_pair(req, setup, controller)
    truth = sil.node.ground_truth()
    res = sil.result
    report = {"ecu": res.ecu_summary,
              "drive": drive_view(truth.cmd_mode, truth.watchdog_trip_step.size, setup.inputs.duration_s,
                                  sil.daemon.rate_hz),
              "bus": {"interface": "virtual", "frames_to_ecu": res.frames_to_ecu, "frames_to_sim": res.frames_to_sim,
                      "commands": res.metrics["commands"]}}
    return ActiveRun(truth.out, sil.node.setup.dv, truth.omega_cmd_rad_s, res.wall_s,
                     res.metrics["energy_residual_rel"], report)
