"""``savgs sim``: the simulator bridge in real time on the configured bus (HIL).

One job: build ``sim_bridge.node.SimNode`` from ``config/sim.yaml`` and a §4 scenario, open the
bus of ``config/bus.yaml`` (socketcan vcan0, udp_multicast or virtual; DESIGN.md §5), run
``run_realtime`` for the scenario's duration (or ``--duration``) until done or SIGINT/SIGTERM,
and write ``groundtruth.npz`` and ``metrics.json`` into ``--out``. ``--json`` prints the
metrics object (DESIGN.md §8 keys plus timing and bus) on stdout and nothing else.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from common.config import ConfigError
from dbc.bus import DEFAULT_BUS_PATH as DEFAULT_BUS_CONFIG
from dbc.bus import INTERFACES as BUS_INTERFACES
from dbc.bus import BusSetupError, bus_kwargs, load_bus_config, open_bus
from dbc.codec import DbcError, load_codec
from dbc.contract import network_dbc_path
from savgs.cli import UserError, emit_json
from sim_bridge.full_car_node import check_scenario, node_for_config
from sim_bridge.node import DEFAULT_SIM_CONFIG, load_sim_config
from sim_bridge.realtime import run_realtime

DEFAULT_OUT_DIR = "out/sim"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulator bridge: plant + sensor nodes on the CAN bus, real time",
                       description=__doc__.splitlines()[0])
    p.add_argument("--sim-config", default=str(DEFAULT_SIM_CONFIG), metavar="PATH", help="sim.yaml")
    p.add_argument("--scenario", required=True, metavar="NAME", help="a scenario of the scenarios file")
    p.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), metavar="PATH", help="bus.yaml")
    p.add_argument("--interface", metavar="NAME", help=f"override bus.yaml's interface ({', '.join(BUS_INTERFACES)})")
    p.add_argument("--duration", type=float, metavar="S", help="run seconds (default: the scenario's)")
    p.add_argument("--seed", type=int, metavar="N", help="random-road seed (default: the scenario's)")
    p.add_argument("--limits", choices=("peak", "continuous"), help="actuator limit set (default: the scenario's)")
    p.add_argument("--out", default=DEFAULT_OUT_DIR, metavar="DIR",
                   help=f"output directory (default {DEFAULT_OUT_DIR})")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def _print_summary(report: dict[str, Any]) -> None:
    timing, cmds, bus = report["timing"], report["commands"], report["bus"]
    late = timing["wake_late_us"]
    print(f"sim {report['scenario']}: {report['duration_s']:.3f} s simulated on {bus['interface']} {bus['channel']}, "
          f"stopped by {timing['stopped_by']}; frames {report['frames_sent']}")
    per_corner = cmds if report.get("vehicle") == "full" else {"": cmds}
    for name, c in per_corner.items():
        print(f"{name + ' ' if name else ''}commands applied {c['applied']}, rejected {sum(c['rejected'].values())}, "
              f"late {c['late']}, watchdog trips {c['watchdog_trips']}")
    acc = f"zs_acc_rms {report['zs_acc_rms']:.4g} m/s^2, " if "zs_acc_rms" in report else ""
    print(f"{acc}energy residual {report['energy_residual_rel']:.1e} "
          f"(of {report['energy_flow_j']:.3g} J), wake late p99 {late['p99']:.0f} us max {late['max']:.0f} us")
    print(f"wrote {report['files']['ground_truth']} and {report['files']['metrics']}")


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration must be a finite number > 0, got {args.duration}")
    config = load_sim_config(args.sim_config)
    bus_config = load_bus_config(args.bus_config)
    if args.interface is not None and args.interface not in BUS_INTERFACES:
        raise UserError(f"--interface: unknown bus interface {args.interface!r} (known: {', '.join(BUS_INTERFACES)})")
    try:
        codec = load_codec(network_dbc_path(config.files.network))
    except DbcError as exc:
        raise UserError(str(exc)) from None
    check_scenario(config, args.scenario)  # an unknown name fails before the bus is opened
    try:
        bus = open_bus(bus_config, args.interface)  # before the ~2 s plant compile: fail fast
    except BusSetupError as exc:
        raise UserError(str(exc)) from None
    try:
        try:
            node = node_for_config(config, args.scenario, args.duration, road_seed=args.seed, codec=codec,
                                   limit_set=args.limits)
        except ConfigError:
            raise
        except ValueError as exc:
            raise UserError(f"scenario {args.scenario}: {exc}") from None
        options = bus_kwargs(bus_config, args.interface)
        report = run_realtime(node, bus, args.duration or node.end_time_s, config.realtime,
                              align_to_grid=config.pacing.align_to_grid, out_dir=Path(args.out),
                              bus_info={"interface": options["interface"], "channel": options["channel"]})
    finally:
        bus.shutdown()
    if args.json:
        emit_json(report)
    else:
        _print_summary(report)
    return 0
