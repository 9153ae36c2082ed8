"""``savgs simulate --vehicle full`` and ``savgs tables --vehicle full``: the full car of §4.3.

``simulate`` prints the DESIGN §8 full-car object (one scenario, passive vs SAVGS) at MIL
(``savgs.full_car_mil``) or, on the CAN FD vehicle network, at SIL and HIL
(``savgs.runners.full_car``: plus ``ecu``, ``safe_cycles`` and at HIL ``timing`` and ``bus``;
``--sim-config``, ``--daemon-config`` and ``--bus-config`` left at the quarter car's defaults
mean the full car's config/sim_full.yaml, daemon_full.yaml and bus_full.yaml); ``tables``
runs roads A-C (continuous limits) and the bump (peak limits), writes ``table3.md``,
``table3.json`` and ``fig25_bump.png`` to ``--out`` atomically and prints Table 3 beside the
paper's. The axles' default controller artifacts (``savgs synth [--corner front]``) are built
when missing or stale, as for the quarter car; a ``ConfigError`` or a bad argument is one line
on stderr and exit status 2, before anything is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from common.atomic import write_text
from common.config import ConfigError
from firmware_model.full_car import DEFAULT_FULL_CAR_PATH, load_full_car
from savgs import full_car_mil as fcm
from savgs.cli import emit_json
from savgs.controller_source import obtain_controller
from savgs.errors import UserError
from savgs.paths import default_artifact_path

DEFAULT_OUT_DIR = "out/full_car"
BUMP_LIMITS = "peak"  # Fig. 25: peak actuator limits


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The full car's own options, beside the quarter car's on ``simulate`` and ``tables``."""
    p.add_argument("--full-car-config", default=str(DEFAULT_FULL_CAR_PATH), metavar="PATH",
                   help="full-car YAML (body, tracks, corners, the axles' controller artifacts)")


def _request(args: argparse.Namespace, scenario: str, **kw: Any) -> fcm.FullCarRequest:
    fields: dict[str, Any] = {"duration_s": args.duration, "seed": args.seed, "full_car_path": args.full_car_config,
                              "scenarios_path": args.scenarios_config, "sensors_path": args.sensors_config,
                              "actuator_path": args.actuator_config, "firmware_path": args.firmware_config}
    return fcm.FullCarRequest(scenario=scenario, **{**fields, **kw})


def _default_artifacts(args: argparse.Namespace) -> None:
    """Build the axles' default artifacts when missing or stale (the configured path is the
    default one); an explicitly configured other path is only checked when the run loads it."""
    car = load_full_car(args.full_car_config)
    for axle, params in car.params.axles.items():
        if Path(params.controller_artifact) == default_artifact_path(axle):
            obtain_controller(None, config_path=car.config_path(params.controller_config),
                              vehicle_path=car.vehicle_path, corner_name=axle)


def _run(req: fcm.FullCarRequest) -> fcm.FullCarResult:
    if req.duration_s is not None and not req.duration_s > 0:
        raise UserError(f"--duration must be > 0, got {req.duration_s}")
    try:
        return fcm.run_request(req)
    except ConfigError:
        raise
    except ValueError as exc:  # a run the scenario's road cannot cover, a mismatched controller rate
        raise UserError(f"scenario {req.scenario}: {exc}") from None


def _full_config(given: str, quarter_default: Path, full_default: Path) -> Path:
    """The full car's own config where the option was left at the quarter car's default."""
    return full_default if Path(given) == quarter_default else Path(given)


def _level_report(args: argparse.Namespace) -> dict[str, Any]:
    """The full car at SIL or HIL (``savgs.runners.full_car``)."""
    from savgs.paths import DEFAULT_BUS_CONFIG, DEFAULT_DAEMON_CONFIG, DEFAULT_SIM_CONFIG
    from savgs.runners import full_car as levels

    if args.passive_only:
        raise UserError(f"--passive-only: the passive car has no bus; run it at --level mil, not {args.level}")
    req = levels.FullLevelRequest(
        _request(args, args.scenario, limits=args.limits), level=args.level, bus=args.bus,
        out_dir=Path(args.out) if args.out else None,
        sim_config=_full_config(args.sim_config, DEFAULT_SIM_CONFIG, levels.DEFAULT_SIM_FULL_CONFIG),
        daemon_config=_full_config(args.daemon_config, DEFAULT_DAEMON_CONFIG, levels.DEFAULT_DAEMON_FULL_CONFIG),
        bus_config=_full_config(args.bus_config, DEFAULT_BUS_CONFIG, levels.DEFAULT_BUS_FULL_CONFIG))
    try:
        return levels.run_full(req).report()
    except ConfigError:
        raise
    except ValueError as exc:
        raise UserError(f"scenario {args.scenario}: {exc}") from None


def run_simulate(args: argparse.Namespace) -> int:
    if not args.passive_only:
        _default_artifacts(args)
    if args.level == "mil":
        report = _run(_request(args, args.scenario, limits=args.limits, passive_only=args.passive_only)).report()
    else:
        report = _level_report(args)
    if args.json:
        emit_json(report)
    else:
        for key in fcm.METRIC_KEYS:
            ratio = report.get("ratio", {}).get(key)
            sys.stdout.write(f"{key:28s} passive {report['passive'][key]:12.5g}"
                             + (f"  savgs {report['savgs'][key]:12.5g}  ratio {ratio:.3f}" if ratio else "") + "\n")
        sys.stdout.write(f"energy residual {report['energy_residual_rel']:.2e}, limits respected "
                         f"{report['limits_respected']}, {report['realtime_factor']:.1f}x real time\n")
        if "safe_cycles" in report:
            sys.stdout.write(f"SAFE cycles per corner {report['safe_cycles']}\n")
    return 0


def run_tables(args: argparse.Namespace) -> int:
    from savgs.full_car_plots import bump_panels  # matplotlib loads only when a figure is drawn

    out_dir = Path(args.out)
    _default_artifacts(args)
    _run(_request(args, "road_a", duration_s=min(args.duration or 1.0, 1.0), passive_only=True))  # bad input first
    table = fcm.table3(_request(args, "road_a"), args.duration)
    bump = _run(_request(args, "bump", limits=BUMP_LIMITS, duration_s=None))
    fig = fcm.fig25(bump)
    bump_panels(out_dir / "fig25_bump.png", bump)
    report = {"table3": table, "fig25": fig, "files": {"markdown": str(out_dir / "table3.md"),
                                                      "json": str(out_dir / "table3.json"),
                                                      "fig25": str(out_dir / "fig25_bump.png")}}
    markdown = fcm.render_table3(table)
    write_text(out_dir / "table3.md", markdown)
    write_text(out_dir / "table3.json", json.dumps(report, indent=2) + "\n")
    if args.json:
        emit_json(report)
    else:
        sys.stdout.write(markdown + f"wrote {', '.join(report['files'].values())}\n")
    return 0
