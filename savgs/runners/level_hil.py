"""HIL level: the daemon and the simulator as two OS processes on a real bus, wall-clock paced.

One job: turn a ``RunRequest`` into a ``savgs.hil.HilRequest`` (``hil_request``, also used by
``savgs record --hil``), run it and read back the simulator's ground truth; the level keys are
``timing`` (daemon and simulator timing summaries, µs), ``rt`` (both processes' RT setup and its
warnings), ``ecu``, ``drive`` (the ECU states of the commands the drive applied during the scenario,
``savgs.run_check.drive_view``) and ``bus`` (kind, frames, worst-case load, the commands the drive saw).
"""

from __future__ import annotations

from pathlib import Path

from firmware_model.step import FirmwareController
from savgs.errors import UserError
from savgs.hil import HilError, HilRequest, run_hil, work_directory
from savgs.paths import DEFAULT_ARTIFACT
from savgs.run_check import drive_view
from savgs.runners.request import ActiveRun, RunRequest
from savgs.runners.setup import ScenarioSetup
from sim_bridge import plant
from sim_bridge.groundtruth import GroundTruth


def hil_request(req: RunRequest, setup: ScenarioSetup, workdir: Path, *, record: bool = False) -> HilRequest:
    """The two-process run of ``req`` in ``workdir`` (``record``: keep bus and daemon logs)."""
    c = req.configs
    return HilRequest(scenario=req.scenario, duration_s=setup.inputs.duration_s, bus=req.bus,
                      exo_angle_deg=setup.inputs.theta_e_offset_deg,
                      artifact_path=str(req.controller or DEFAULT_ARTIFACT), controller_config=str(c.controller),
                      vehicle_path=str(c.vehicle), corner=req.corner, sim_config=str(c.sim),
                      daemon_config=str(c.daemon), bus_config=str(c.bus), workdir=workdir, seed=req.seed,
                      limits=setup.inputs.limits, record=record, firmware=req.firmware)


def run_active(req: RunRequest, setup: ScenarioSetup, controller: FirmwareController) -> ActiveRun:
    """The SAVGS run at HIL; the run's files stay in ``req.out_dir`` if given, else in a temporary
    directory that is removed after a run that succeeded and kept after one that failed (its error
    names it: the daemon's and the simulator's logs are there)."""
    try:
        with work_directory(req.out_dir) as workdir:
            run = run_hil(hil_request(req, setup, workdir))
            truth = GroundTruth.load(run.ground_truth_path)
    except HilError as exc:
        raise UserError(str(exc)) from None
    summary, sim = run.daemon_summary, run.sim_metrics
    dv = plant.plant_setup(setup.corner, setup.actuator, setup.inputs.limits, locked=False).dv
    report = {"timing": {"daemon": summary["timing"], "sim": sim["timing"]},
              "rt": {"daemon": summary.get("rt", {}), "sim": sim.get("rt", {})}, "ecu": summary["ecu"],
              "drive": drive_view(truth.cmd_mode, truth.watchdog_trip_step.size, sim["duration_s"], summary["rate_hz"]),
              "bus": {"kind": run.bus, **summary["bus"], "load_worst_case": summary["bus_load_worst_case"],
                      "commands": sim["commands"]}}
    return ActiveRun(truth.out, dv, truth.omega_cmd_rad_s, sim["duration_s"], sim["energy_residual_rel"], report)
