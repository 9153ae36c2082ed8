"""One scenario, passive vs SAVGS, at MIL, SIL or HIL: ``run(RunRequest) -> RunResult``.

One job: the shared frame of every level (paper §4, DESIGN.md §1): load the setup, run the passive
suspension (SL locked at its nominal angle) on the plant, run the SAVGS loop through the level's
module (``LEVEL_RUNNERS``: savgs/runners/level_mil.py, level_sil.py, level_hil.py, each
``run_active(request, setup, controller) -> ActiveRun``), and compute the metrics, the SAVGS /
passive ratios of Tables 1-2, the limit check, the real-time factor and the ``run_check`` verdict
(``savgs.run_check``: does the figure measure the control or the ECU's fail-safe) once for all of them.
Another vehicle kind (the full car) adds its field to ``RunRequest`` and its own table of level
runners beside ``LEVEL_RUNNERS``.
"""

from __future__ import annotations

from collections.abc import Callable

from firmware_model.step import FirmwareController
from savgs import mil
from savgs.errors import UserError
from savgs.metrics import ratios, run_metrics
from savgs.run_check import check
from savgs.runners import level_hil, level_mil, level_sil
from savgs.runners.request import (
    BUSES,
    DEFAULT_CORNER,
    LEVELS,
    LIMIT_SETS,
    SIMULATE_KEYS,
    ActiveRun,
    ConfigPaths,
    RunRequest,
    RunResult,
)
from savgs.runners.setup import PLANT_STEP_S, ScenarioSetup, load_controller, load_setup

LevelRunner = Callable[[RunRequest, ScenarioSetup, FirmwareController], ActiveRun]
LEVEL_RUNNERS: dict[str, LevelRunner] = {"mil": level_mil.run_active, "sil": level_sil.run_active,
                                         "hil": level_hil.run_active}

__all__ = ["BUSES", "DEFAULT_CORNER", "LEVELS", "LEVEL_RUNNERS", "LIMIT_SETS", "PLANT_STEP_S", "SIMULATE_KEYS",
           "ActiveRun", "ConfigPaths", "RunRequest", "RunResult", "ScenarioSetup", "load_controller", "load_setup",
           "run"]


def run(req: RunRequest, *, setup: ScenarioSetup | None = None,
        controller: FirmwareController | None = None) -> RunResult:
    """Run ``req`` (module docstring). ``setup`` replaces the one ``req``'s files give (a campaign's
    parameter spread: the plant differs, the controller does not know it); ``controller`` replaces
    ``req``'s artifact (a campaign's resynthesised weights)."""
    runner = LEVEL_RUNNERS.get(req.level)
    if runner is None:
        raise UserError(f"unknown level {req.level!r} ({', '.join(LEVELS)})")
    setup = load_setup(req) if setup is None else setup
    passive = mil.run_passive(setup.corner, setup.actuator, setup.inputs)
    load_n = setup.corner.static_tyre_load_n
    passive_metrics = run_metrics(passive.out, load_n)
    runs: dict[str, mil.PlantRun] = {"passive": passive}
    if req.passive_only:
        return RunResult(req.scenario, req.level, passive.duration_s, setup.inputs.limits, passive_metrics,
                         limits_respected=True, energy_residual_rel=passive.energy_residual_rel(),
                         realtime_factor=passive.duration_s / passive.wall_s, runs=runs)
    controller = load_controller(req, setup.corner) if controller is None else controller
    active = runner(req, setup, controller)
    if active.plant_run is not None:
        runs["savgs"] = active.plant_run
    savgs_metrics = run_metrics(active.out, load_n)
    return RunResult(
        req.scenario, req.level, passive.duration_s, setup.inputs.limits, passive_metrics,
        limits_respected=mil.limits_respected(active.out, active.dv, active.commands_rad_s,
                                              controller.max_speed_rad_s),
        energy_residual_rel=max(passive.energy_residual_rel(), active.energy_residual_rel),
        realtime_factor=passive.duration_s / (passive.wall_s + active.wall_s),
        savgs=savgs_metrics, ratio=ratios(savgs_metrics, passive_metrics),
        level_report={**active.level_report, "run_check": check(active.level_report)}, runs=runs)
