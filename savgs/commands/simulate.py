"""``savgs simulate``: one §4 scenario, passive vs SAVGS, at MIL, SIL or HIL (DESIGN.md §8 JSON).

Parses the options into a ``savgs.runners.RunRequest``, runs it and prints the metric table or,
with ``--json``, ``RunResult.to_json()``.
"""

from __future__ import annotations

import argparse
import sys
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
INPUT_FAULTS = ("format", "crc", "time", "counter", "range", "timeouts")   # per-input counts of the ECU summary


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


METRIC_UNITS = {"zs_acc_rms": "m/s²", "zs_acc_peak": "m/s²", "tire_force_dyn_rms": "N", "tire_force_dyn_peak": "N",
                "susp_travel_peak": "m", "power_avg_w": "W", "power_peak_w": "W"}


def print_table(report: dict) -> None:
    """The metric table of a ``RunResult.to_json()`` object (units in brackets; ratio = SAVGS / passive, the
    quantity of the paper's Tables 1-2), then the run summary (``summary_lines``)."""
    labels = [k for k in ("passive", "savgs") if k in report]
    print(f"{report['scenario']} at {report['level']}, {report['duration_s']:.1f} s, limits {report['limits']}")
    print(f"{'metric [unit]':28s}" + "".join(f"{k:>12s}" for k in labels)
          + (f"{'ratio':>12s}" if "ratio" in report else ""))
    for key in METRIC_KEYS:
        row = f"{key + ' [' + METRIC_UNITS[key] + ']':28s}" + "".join(f"{report[k][key]:12.4g}" for k in labels)
        if "ratio" in report:
            r = report["ratio"][key]
            row += f"{r:12.3f}" if r is not None else f"{'-':>12s}"
        print(row)
    print(f"energy residual (rel) {report['energy_residual_rel']:.1e}; "
          f"real-time factor {report['realtime_factor']:.1f}")
    for line in summary_lines(report):
        print(line)


def _states(counts: dict[str, int]) -> str:
    return ", ".join(f"{name} {n}" for name, n in counts.items())


def summary_lines(report: dict) -> list[str]:
    """What the ECU did and whether the figure measures the control (``run_check``), in words."""
    lines = []
    if report["level"] == "mil" and "commands_clamped" in report:
        lines.append(f"ECU: none at MIL (firmware step called directly, no bus, no states); "
                     f"{report['commands_clamped']} commands clamped at the speed limit")
    drive = report.get("drive")
    if drive is not None:
        lines.append(f"ECU during the scenario (the commands the drive applied, {drive['control_cycles']} control "
                     f"cycles): {_states(drive['cycles_in_state'])}; {drive['cycles_without_command']} cycles "
                     f"without a command, {drive['watchdog_trips']} drive watchdog trips")
    ecu = report.get("ecu")
    if ecu is not None:
        inputs = [f"{name} {', '.join(f'{k} {n}' for k, n in v.items() if k in INPUT_FAULTS and n)}"
                  for name, v in ecu.get("inputs", {}).items() if any(v.get(k) for k in INPUT_FAULTS)]
        extent = ", start-up wait and stop included" if report["level"] == "hil" else ""
        lines.append(f"ECU over its whole run ({ecu['cycles']} cycles{extent}): {_states(ecu['cycles_in_state'])}; "
                     f"{ecu['transitions']} transitions; faults {ecu['hard_faults']} hard, {ecu['control_faults']} "
                     f"control, {ecu['internal_faults']} internal, {ecu['clock_faults']} clock; input faults: "
                     f"{'; '.join(inputs) if inputs else 'none'}; {ecu['cmd_clamped']} commands clamped")
    timing = (report.get("timing") or {}).get("daemon")
    if timing is not None:
        w, s2c = timing["wake_late_us"], timing["sensor_to_command_us"]
        lines.append(f"daemon timing: wake-up late p50/p99/max {w['p50']:.0f}/{w['p99']:.0f}/{w['max']:.0f} µs, "
                     f"sensor-to-command p50/p99 {s2c['p50']:.0f}/{s2c['p99']:.0f} µs, {timing['overruns']} "
                     f"overruns ({timing['skipped']} deadlines skipped), {timing['misses']} wake-ups later than "
                     f"{timing['miss_threshold_us']:.0f} µs")
    rt = report.get("rt")
    if rt is not None:
        procs = [f"{proc} {r['scheduler']} priority {r['priority']} on CPU {r['affinity']}"
                 for proc, r in rt.items() if r]
        lines.append(f"RT setup: {'; '.join(procs) if procs else 'not reported'}")
    check = report.get("run_check")
    if check is not None:
        lines += [f"RT warning ({w})" for w in check["rt_warnings"]]
        if check["measures"] == "control":
            lines.append("verdict: the figure measures the control law"
                         + (" (MIL has no ECU fail-safe to measure)" if report["level"] == "mil" else
                            " (no fail-safe cycles, stalls or overruns beyond config/run_check.yaml)"))
        else:
            lines.append(fail_safe_line(check))
    return lines


def fail_safe_line(check: dict) -> str:
    """The one-line warning of a run whose figure measures the fail-safe."""
    return ("WARNING: this figure measures the ECU's fail-safe, not the control law: " + "; ".join(check["reasons"])
            + ". Rerun on a quieter machine (or with RT priority); limits in config/run_check.yaml")


def run(args: argparse.Namespace) -> int:
    if args.vehicle == "full":
        return full_car.run_simulate(args)
    if args.level != "hil" and args.bus != "auto":
        how = "over python-can's virtual bus inside one process" if args.level == "sil" else "without a bus"
        raise UserError(f"--bus {args.bus} is for --level hil: {args.level.upper()} runs {how}; "
                        f"use --level hil --bus {args.bus}")
    if args.scenario not in SCENARIO_NAMES:
        raise UserError(f"--scenario {args.scenario}: not a quarter-car scenario ({', '.join(SCENARIO_NAMES)})")
    req = run_request(args, scenario=args.scenario, level=args.level, limits=args.limits, duration_s=args.duration,
                      seed=args.seed, passive_only=args.passive_only, bus=args.bus,
                      out_dir=Path(args.out) if args.out else None, firmware=args.firmware)
    report = runners.run(req).to_json()
    if args.json:
        emit_json(report)
        if report.get("run_check", {}).get("measures") == "fail-safe":
            print(f"savgs simulate: {fail_safe_line(report['run_check'])}", file=sys.stderr)
    else:
        print_table(report)
    return 0
