"""``savgs bench timing|faults|soak``: the benchmarks of DESIGN.md §8.

One job: parse the command line into the bench's request, run it, and print either a short table
or, with ``--json``, the one JSON object of DESIGN.md §8. ``timing`` (``savgs.bench.timing``):
daemon timing against cyclictest in the same run (``rate_hz``, ``cycles``, ``wake_late_us``,
``miss_per_million``, ``sensor_to_command_us``, ``cpu_percent``, ``baseline``, ``ratio_p99``, plus
``acceptance``, ``daemon``, ``sim``, ``bench``). ``faults`` (``savgs.bench.faults``): the input
fault matrix on a real bus (``cases``, ``all_passed``; exit 1 unless all pass). ``soak``
(``savgs.bench.soak``): a long HIL road run (``rss_growth_bytes``, ``fd_growth``, ``overruns``,
``state_changes``). A refused request is one line, exit 2. The bench modules are imported only
when their bench runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from savgs.bench.timing import (
    DEFAULT_BUS_CONFIG,
    DEFAULT_DAEMON_CONFIG,
    DEFAULT_DURATION_S,
    DEFAULT_OUT_DIR,
    DEFAULT_RATE_HZ,
    DEFAULT_SIM_CONFIG,
    BenchError,
    BenchRequest,
    run_bench,
)
from savgs.cli import UserError, emit_json

WAITS = ("sleep", "timerfd", "spin")
BUSES = ("isolated", "vcan0", "auto")


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("bench", help="benchmarks (timing, faults, soak)",
                              description="benchmarks; timing: the daemon against cyclictest in the same run; "
                              "faults: the input fault matrix on a real bus; soak: a long HIL run")
    sub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    t = sub.add_parser("timing", help="daemon wake-up lateness, sensor-to-command and CPU vs cyclictest",
                       description="daemon timing against cyclictest measured in the same run")
    t.add_argument("--rate-hz", type=float, default=DEFAULT_RATE_HZ, metavar="R",
                   help=f"daemon and cyclictest rate (default {DEFAULT_RATE_HZ:g})")
    t.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help=f"seconds of each measurement (default {DEFAULT_DURATION_S:g}; cyclictest rounds up)")
    t.add_argument("--load", action="store_true", help="a busy-loop process per CPU during both measurements")
    t.add_argument("--out", default=str(DEFAULT_OUT_DIR), metavar="DIR",
                   help=f"report, histograms, plots and per-rate configs (default {DEFAULT_OUT_DIR})")
    t.add_argument("--wait", choices=WAITS, help="override the daemon's scheduler.wait")
    t.add_argument("--rt-priority", type=int, metavar="P",
                   help="override the daemon's realtime.sched_fifo_priority (0: none); cyclictest uses it too")
    phase = t.add_mutually_exclusive_group()
    phase.add_argument("--phase-us", type=float, metavar="US",
                       help="override the daemon's scheduler.phase_us (wake-up after the sensors' grid)")
    phase.add_argument("--free-running", action="store_true",
                       help="no phase alignment: daemon and sensors at an arbitrary phase")
    t.add_argument("--bus", choices=BUSES, default="isolated", help="HIL bus (default isolated)")
    t.add_argument("--daemon-config", default=str(DEFAULT_DAEMON_CONFIG), metavar="PATH", help="daemon YAML")
    t.add_argument("--sim-config", default=str(DEFAULT_SIM_CONFIG), metavar="PATH", help="simulator node YAML")
    t.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), metavar="PATH", help="bus YAML")
    t.add_argument("--firmware", choices=("python", "c"),
                   help="firmware build measured (default: the daemon YAML's); the other one runs right after "
                   "for the same-run comparison (firmware_comparison: CPU and compute time of both)")
    t.add_argument("--vehicle", choices=("quarter", "full"), default="quarter",
                   help="quarter: the rear corner on classic CAN; full: four corners in one daemon on the CAN FD "
                   "network (configs left at the quarter car's defaults become sim_full/daemon_full/bus_full.yaml)")
    t.add_argument("--uds-poll-hz", type=float, default=None, metavar="HZ",
                   help="also run the HIL loop with a UDS tester polling ReadDataByIdentifier at HZ, right after "
                        "the run without it; the report's uds_poll compares the two")
    t.add_argument("--uds-pairs", type=int, default=1, metavar="N",
                   help="with --uds-poll-hz: N pairs of runs without and with the tester, in alternating order "
                        "(uds_poll.pairs and the median p99 ratios; default 1)")
    t.add_argument("--uds-windows", type=float, default=None, metavar="S",
                   help="with --uds-poll-hz, instead of pairs: one run with the tester polling for S seconds, "
                        "silent for S, and so on; uds_poll compares the daemon's cycles in the polling windows "
                        "with those in the silent windows of the same run (uds_poll.interleaved, with a "
                        "bootstrap 95 %% interval)")
    t.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    t.add_argument("--json", action="store_true", help="one JSON object on stdout")
    t.set_defaults(func=run)
    f = sub.add_parser("faults", help="input fault matrix on a real bus: detection, reaction, recovery",
                       description="every input fault of the contract against the real daemon on a real bus")
    f.add_argument("--case", action="append", metavar="NAME",
                   help="run only this case (repeatable; default: every case)")
    f.add_argument("--out", metavar="DIR", help="keep each case's logs here (default: a temporary directory)")
    f.add_argument("--daemon-config", default=str(DEFAULT_DAEMON_CONFIG), metavar="PATH", help="daemon YAML")
    f.add_argument("--sim-config", default=str(DEFAULT_SIM_CONFIG), metavar="PATH", help="simulator node YAML")
    f.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), metavar="PATH", help="bus YAML")
    f.add_argument("--json", action="store_true", help="one JSON object on stdout")
    f.set_defaults(func=run_faults)
    k = sub.add_parser("soak", help="long HIL road run: memory, descriptors, overruns, state changes",
                       description="a long HIL road run watching the daemon's memory and descriptors")
    k.add_argument("--duration", type=float, default=600.0, metavar="S", help="seconds of the run (default 600)")
    k.add_argument("--warmup", type=float, default=30.0, metavar="S",
                   help="seconds before the memory baseline is taken (default 30)")
    k.add_argument("--scenario", default="road_a", metavar="NAME", help="road scenario (default road_a)")
    k.add_argument("--out", metavar="DIR", help="keep the run's files here (default: a temporary directory)")
    k.add_argument("--daemon-config", default=str(DEFAULT_DAEMON_CONFIG), metavar="PATH", help="daemon YAML")
    k.add_argument("--sim-config", default=str(DEFAULT_SIM_CONFIG), metavar="PATH", help="simulator node YAML")
    k.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), metavar="PATH", help="bus YAML")
    k.add_argument("--json", action="store_true", help="one JSON object on stdout")
    k.set_defaults(func=run_soak)


def _fmt(d: dict[str, float]) -> str:
    return " / ".join(f"{d[k]:.0f}" for k in ("p50", "p99", "p999", "max"))


def print_table(r: dict[str, Any]) -> None:
    b = r["baseline"]
    print(f"timing at {r['rate_hz']:g} Hz, {r['bench']['duration_s']:g} s each, {r['bench']['order']}"
          f"{', under load' if r['bench']['load'] else ''}; phase {r['bench']['phase_us']} us")
    print(f"{'':28s}{'daemon':>28s}{'cyclictest':>28s}")
    print(f"{'cycles':28s}{r['cycles']:>28d}{b['cycles']:>28d}")
    print(f"{'wake late p50/p99/p999/max':28s}{_fmt(r['wake_late_us']):>28s}{_fmt(b['wake_late_us']):>28s}")
    print(f"{'misses > 500 us per million':28s}{r['miss_per_million']:>28.0f}{b['miss_per_million']:>28.0f}")
    print(f"{'cpu % of a core':28s}{r['cpu_percent']:>28.1f}{b['cpu_percent']:>28.1f}")
    print(f"{'sensor-to-command us':28s}{_fmt(r['sensor_to_command_us']):>28s}")
    for name, v in r.get("sensor_to_command_us_per_corner", {}).items():
        print(f"{'  corner ' + name:28s}{_fmt(v):>28s}")
    ratio = r["ratio_p99"]
    print(f"ratio p99 {ratio:.2f}" if ratio is not None else "ratio p99 -")
    for name, v in r["acceptance"].items():
        print(f"  {name:26s} {v['value']:10.1f}  limit {v['limit']:10.1f} ({v['what']}): "
              f"{'PASS' if v['pass'] else 'FAIL'}")
    fc = r.get("firmware_comparison", {})
    if "python" in fc and "c" in fc:
        print(f"firmware {r['firmware']}; daemon cpu % python {fc['python']['cpu_percent']:.1f}, "
              f"c {fc['c']['cpu_percent']:.1f}; compute p50 us python {fc['python']['compute_us']['p50']:.0f}, "
              f"c {fc['c']['compute_us']['p50']:.0f} ({fc['order']})")
    uds = r.get("uds_poll")
    if uds:
        print(f"with a UDS tester at {uds['poll_hz']:g} Hz ({uds['tester']['responses']} responses, "
              f"{uds['tester']['errors']} errors): wake late p99 {uds['wake_late_us']['p99']:.0f} us "
              f"(x{uds['ratio_wake_late_p99']:.3f}), sensor-to-command p99 {uds['sensor_to_command_us']['p99']:.0f} us "
              f"(x{uds['ratio_sensor_to_command_p99']:.3f})")
        if "interleaved" in uds:
            iv = uds["interleaved"]
            print(f"  {iv['windows']} polling windows of {uds['window_s']:g} s against the silent ones between, "
                  f"95 % intervals: wake late {iv['ci95_wake_late_p99']}, sensor-to-command "
                  f"{iv['ci95_sensor_to_command_p99']}")
        if "pairs" in uds:
            print(f"  {len(uds['pairs'])} pairs, median p99 ratios: "
                  f"wake late x{uds['median_ratio_wake_late_p99']:.3f}, "
                  f"sensor-to-command x{uds['median_ratio_sensor_to_command_p99']:.3f}")
    print(f"bench wall time {r['bench']['wall_s']:.0f} s; files in {r['bench']['files_dir']}/..")


def _config(given: str, quarter: Path, full_name: str, full_car: bool) -> Path:
    from common.paths import config_file

    return config_file(full_name) if full_car and Path(given) == Path(quarter) else Path(given)


def run(args: argparse.Namespace) -> int:
    full = args.vehicle == "full"
    req = BenchRequest(rate_hz=args.rate_hz, duration_s=args.duration, load=args.load, out_dir=Path(args.out),
                       wait=args.wait, rt_priority=args.rt_priority, phase_us=args.phase_us,
                       free_running=args.free_running, bus=args.bus,
                       daemon_config=_config(args.daemon_config, DEFAULT_DAEMON_CONFIG, "daemon_full.yaml", full),
                       sim_config=_config(args.sim_config, DEFAULT_SIM_CONFIG, "sim_full.yaml", full),
                       bus_config=_config(args.bus_config, DEFAULT_BUS_CONFIG, "bus_full.yaml", full),
                       plots=not args.no_plots, full_car=full,
                       firmware=args.firmware, uds_poll_hz=args.uds_poll_hz, uds_pairs=args.uds_pairs,
                       uds_window_s=args.uds_windows)
    try:
        report = run_bench(req)
    except BenchError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        emit_json(report)
    else:
        print_table(report)
    return 0


def run_faults(args: argparse.Namespace) -> int:
    from savgs.bench.faults import FaultsRequest
    from savgs.bench.faults import run_faults as run_matrix

    req = FaultsRequest(cases=tuple(args.case) if args.case else None,
                        out_dir=Path(args.out) if args.out else None, daemon_config=Path(args.daemon_config),
                        sim_config=Path(args.sim_config), bus_config=Path(args.bus_config))
    report = run_matrix(req)
    if args.json:
        emit_json(report)
    else:
        for row in report["cases"]:
            print(f"{row['name']:28s} {row['bus']:9s} detected {row['detected_ms']} ms  safe {row['safe_ms']} ms  "
                  f"recovered {row['recovered_ms']} ms  max |speed| {row['max_abs_speed_radps']} rad/s  "
                  f"used {row['faulty_frames_used']}  {'PASS' if row['passed'] else 'FAIL'}")
        print(f"all passed: {report['all_passed']}")
    return 0 if report["all_passed"] else 1


def run_soak(args: argparse.Namespace) -> int:
    from savgs.bench.soak import SoakError, SoakRequest
    from savgs.bench.soak import run_soak as run_long

    req = SoakRequest(duration_s=args.duration, warmup_s=args.warmup, scenario=args.scenario,
                      out_dir=Path(args.out) if args.out else None, daemon_config=Path(args.daemon_config),
                      sim_config=Path(args.sim_config), bus_config=Path(args.bus_config))
    try:
        report = run_long(req)
    except SoakError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        emit_json(report)
    else:
        print(f"soak {report['duration_s']:.0f} s: RSS growth {report['rss_growth_bytes']} B after warm-up, "
              f"fd growth {report['fd_growth']}, overruns {report['overruns']}, state changes "
              f"{report['state_changes']}")
    return 0
