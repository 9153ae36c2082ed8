"""The configuration files of one bench rate: the shipped ones, or temporary copies at another rate.

One job: another rate than the shipped one (e.g. 2 kHz) runs on temporary copies in the output
directory: an artifact discretised at that rate (cached there by config hash and rate), a DBC
whose every-cycle frames carry that ``GenMsgCycleTime`` (``dbc.contract.write_dbc_at_period``;
the control rate and the sensor rates derive from it, the status frame keeps its own cycle
time), a network.yaml naming it, and a sim.yaml and a daemon.yaml naming that network. The
daemon traces every cycle of the run (``timing.trace_cycles``) and the simulator aligns to the
daemon's grid unless free-running.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import yaml

from common.atomic import write_text
from common.config import ConfigError, read_yaml
from dbc.codec import load_codec
from dbc.contract import control_rate_hz, load_contract, network_dbc_path, write_dbc_at_period
from firmware_model.artifact import controller_config_hash, load_artifact, write_artifact
from savgs.bench.timing.request import CORNER, TRACE_EXTRA_S, BenchError, BenchRequest, Log, Plan, stderr_log
from savgs.controller_source import obtain_controller
from savgs.paths import DEFAULT_ARTIFACT
from savgs.synthesis import synthesise_artifact
from sim_bridge.node import load_sim_config

PERIOD_RTOL = 1e-9


@dataclasses.dataclass(frozen=True)
class RateFiles:
    """The files the daemon and the simulator of one bench run read."""

    daemon_yaml: Path
    sim_yaml: Path
    controller_yaml: Path
    artifact: Path
    dbc: Path | None         # None: the shipped DBC


def _fast_cycle_s(dbc_path: Path) -> float:
    codec = load_codec(dbc_path)
    return min(f.cycle_time_s for f in codec.frames.values() if f.cycle_time_s)


def prepare_rate_files(req: BenchRequest, plan: Plan, dest: Path, log: Log = stderr_log) -> RateFiles:
    """Daemon/sim/sensors/DBC/controller files for ``req.rate_hz`` in ``dest`` (module docstring)."""
    dest = dest.resolve()            # the sim resolves relative paths against its YAML's directory
    dest.mkdir(parents=True, exist_ok=True)
    rate = req.rate_hz
    period_s = 1.0 / rate
    sim_cfg = load_sim_config(req.sim_config)
    src_dbc = network_dbc_path(plan.daemon.network_path)
    base_cycle_s = _fast_cycle_s(src_dbc)
    other_rate = not math.isclose(base_cycle_s, period_s, rel_tol=PERIOD_RTOL)
    daemon_data = json.loads(json.dumps(plan.daemon_data))      # deep copy
    sim_data = read_yaml(req.sim_config)   # a merge patch (sim_full.yaml) resolved against its base
    sim_data["files"] = {k: str(v) for k, v in dataclasses.asdict(sim_cfg.files).items()}   # absolute
    dbc_path: Path | None = None
    if other_rate:
        dbc_path = write_dbc_at_period(src_dbc, dest / "savgs.dbc", period_s)
        network = yaml.safe_load(plan.daemon.network_path.read_text())
        network["dbc"] = str(dbc_path)
        network_yaml = dest / "network.yaml"
        write_text(network_yaml, yaml.safe_dump(network, sort_keys=False))
        daemon_data["network"] = sim_data["files"]["network"] = str(network_yaml)
    sim_data["pacing"]["align_to_grid"] = plan.phase_us is not None
    timing = daemon_data.setdefault("timing", {})
    timing["trace_cycles"] = math.ceil((req.duration_s + TRACE_EXTRA_S) * rate)
    daemon_yaml, sim_yaml = dest / "daemon.yaml", dest / "sim.yaml"
    write_text(daemon_yaml, yaml.safe_dump(daemon_data, sort_keys=False))
    write_text(sim_yaml, yaml.safe_dump(sim_data, sort_keys=False))
    controller_yaml, artifact = _controller_for_rate(req, dest, log)
    return RateFiles(daemon_yaml, sim_yaml, controller_yaml, artifact, dbc_path)


def _controller_for_rate(req: BenchRequest, dest: Path, log: Log) -> tuple[Path, Path]:
    """The controller YAML and a current artifact discretised at ``req.rate_hz``."""
    if req.artifact is not None or req.full_car:   # the full car: one artifact per axle (measurement)
        return Path(req.controller_config), Path(req.artifact or DEFAULT_ARTIFACT)
    controller_yaml = Path(req.controller_config)
    if math.isclose(control_rate_hz(*load_contract()), req.rate_hz, rel_tol=PERIOD_RTOL):
        obtain_controller(None, config_path=str(controller_yaml), vehicle_path=str(req.vehicle), corner_name=CORNER)
        return controller_yaml, Path(DEFAULT_ARTIFACT)
    artifact = dest / "controller.json"
    expected = controller_config_hash(controller_yaml, req.vehicle, CORNER)
    try:
        current = math.isclose(load_artifact(artifact, expected).rate_hz, req.rate_hz, rel_tol=PERIOD_RTOL)
    except (ConfigError, OSError):
        current = False
    if not current:
        log(f"synthesising a controller discretised at {req.rate_hz:g} Hz (about 10 s)")
        art = synthesise_artifact(controller_yaml, req.vehicle, CORNER, rate_hz=req.rate_hz).artifact
        if not art.discrete_stable:
            raise BenchError(f"the controller discretised at {req.rate_hz:g} Hz is not stable") from None
        write_artifact(artifact, art)
    return controller_yaml, artifact

