"""``savgs simulate``: one §4 scenario, passive vs SAVGS, at MIL, SIL or HIL (DESIGN.md §8 JSON).

Parses the options into a ``savgs.runners.RunRequest``, runs it and prints the metric table or,
with ``--json``, ``RunResult.to_json()``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from savgs import runners
from savgs.cli import emit_json
from savgs.commands import full_car
from savgs.commands.options import add_config_arguments, run_request
from savgs.errors import UserError
from savgs.metrics import METRIC_KEYS
from savgs.paths import DEFAULT_BUS_CONFIG
from sim_bridge.scenarios import SCENARIO_NAMES

VEHICLES = ("quarter", "full")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario, passive vs SAVGS")
    p.add_argument("--vehicle", default="quarter", choices=VEHICLES,
                   help="quarter: the paper's rear quarter car; full: the four-corner car of §4.3 (CAN FD at sil/hil)")
    p.add_argument("--scenario", required=True,
                   help=f"{', '.join(SCENARIO_NAMES)}; the full car also its two-track road (config/full_car.yaml)")
    p.add_argument("--level", default="mil", choices=runners.LEVELS,
                   help="mil: model in the loop (one process); sil: daemon core and simulator over a virtual bus; "
                   "hil: daemon and simulator as two processes on a CAN bus (default mil)")
    p.add_argument("--limits", choices=runners.LIMIT_SETS, help="actuator limit set (default: scenario's)")
    p.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    p.add_argument("--seed", type=int, help="random-road seed (default: scenario's)")
    p.add_argument("--passive-only", action="store_true", help="run only the passive suspension")
    p.add_argument("--bus", default="auto", choices=runners.BUSES,
                   help="hil: SocketCAN vcan0, udp_multicast in a lo-only namespace, or vcan0 when up")
    p.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), help="bus YAML (hil)")
    p.add_argument("--out", help="hil: keep the run's files (configs, logs, ground truth) in this directory")
    p.add_argument("--firmware", choices=("python", "c"),
                   help="firmware build: python (the reference step) or c (the generated C step; at sil/hil also the "
                   "C codec); default python at mil, the daemon YAML's firmware at sil/hil")
    add_config_arguments(p)
    full_car.add_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def print_table(report: dict) -> None:
    """The metric table of a ``RunResult.to_json()`` object."""
    labels = [k for k in ("passive", "savgs") if k in report]
    print(f"{report['scenario']} at {report['level']}, {report['duration_s']:.1f} s, limits {report['limits']}")
    print(f"{'metric':22s}" + "".join(f"{k:>12s}" for k in labels) + ("       ratio" if "ratio" in report else ""))
    for key in METRIC_KEYS:
        row = f"{key:22s}" + "".join(f"{report[k][key]:12.4g}" for k in labels)
        if "ratio" in report:
            r = report["ratio"][key]
            row += f"{r:12.3f}" if r is not None else f"{'-':>12s}"
        print(row)
    print(f"energy residual (rel) {report['energy_residual_rel']:.1e}; "
          f"real-time factor {report['realtime_factor']:.0f}")


def run(args: argparse.Namespace) -> int:
    if args.vehicle == "full":
        return full_car.run_simulate(args)
    if args.scenario not in SCENARIO_NAMES:
        raise UserError(f"--scenario {args.scenario}: not a quarter-car scenario ({', '.join(SCENARIO_NAMES)})")
    req = run_request(args, scenario=args.scenario, level=args.level, limits=args.limits, duration_s=args.duration,
                      seed=args.seed, passive_only=args.passive_only, bus=args.bus,
                      out_dir=Path(args.out) if args.out else None, firmware=args.firmware)
    report = runners.run(req).to_json()
    if args.json:
        emit_json(report)
    else:
        print_table(report)
    return 0
