"""The ``savgs bench timing`` report: DESIGN.md §8 keys, the baseline, the acceptance verdicts.

One job: assemble the JSON object from the two measurements (pure): ``rate_hz``, ``cycles``,
``wake_late_us`` {p50, p99, p999, max} [µs], ``miss_per_million`` (wake-ups later than the
daemon's miss threshold), ``sensor_to_command_us`` [µs], ``cpu_percent`` [% of one core],
``baseline`` (cyclictest, same keys), ``ratio_p99`` (daemon / cyclictest wake-lateness p99), then
``ratio_miss_per_million``, ``acceptance`` (wake p99 <= 1.5 x cyclictest's, misses <= 2 x
cyclictest's, sensor-to-command p99 <= 300 µs, CPU <= 25 % of a core), ``daemon``, ``sim`` and
``bench`` (how the run was made).
"""

from __future__ import annotations

import math
from typing import Any

from daemon.timing import TRACE_NONE, Histogram
from dbc.busload import LOAD_LIMIT
from savgs.bench.timing.baseline import NS_PER_US, CyclictestResult
from savgs.bench.timing.rate_files import RateFiles
from savgs.bench.timing.request import SCENARIO, US_PER_S, BenchError, BenchRequest, Plan
from savgs.hil import HilRun

# Acceptance, at 1 kHz on the isolated bus.
WAKE_P99_RATIO_MAX = 1.5           # daemon wake-lateness p99 <= 1.5 x cyclictest p99
MISS_RATIO_MAX = 2.0               # misses > 500 us per million <= 2 x cyclictest's
SENSOR_TO_CMD_P99_MAX_US = 300.0
CPU_PERCENT_MAX = 25.0             # of one core
CPU_PERCENT_MAX_FULL_CAR = 35.0    # of one core: four corners in one daemon cycle (issue 12)


def _pick(stats: dict[str, Any]) -> dict[str, float]:
    return {k: stats[k] for k in ("p50", "p99", "p999", "max")}


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def _verdict(value: float, limit: float, *, what: str) -> dict[str, Any]:
    return {"value": value, "limit": limit, "pass": value <= limit, "what": what}


def acceptance(report: dict[str, Any]) -> dict[str, Any]:
    """The acceptance verdicts of a report (values, limits, pass)."""
    base = report["baseline"]
    wake_limit = WAKE_P99_RATIO_MAX * base["wake_late_us"]["p99"]
    miss_limit = MISS_RATIO_MAX * base["miss_per_million"]
    corners = report.get("sensor_to_command_us_per_corner")   # the full car: the worst corner counts
    s2c_p99 = max(c["p99"] for c in corners.values()) if corners else report["sensor_to_command_us"]["p99"]
    per_corner = ", worst corner (its newest frame to its command)" if corners else ""
    cpu_max = CPU_PERCENT_MAX_FULL_CAR if corners else CPU_PERCENT_MAX
    return {
        "wake_late_p99_us": _verdict(report["wake_late_us"]["p99"], wake_limit,
                                     what=f"<= {WAKE_P99_RATIO_MAX:g} x cyclictest p99"),
        "miss_per_million": _verdict(report["miss_per_million"], miss_limit,
                                     what=f"<= {MISS_RATIO_MAX:g} x cyclictest's"),
        "sensor_to_command_p99_us": _verdict(s2c_p99, SENSOR_TO_CMD_P99_MAX_US,
                                             what=f"<= {SENSOR_TO_CMD_P99_MAX_US:g} us" + per_corner),
        "cpu_percent": _verdict(report["cpu_percent"], cpu_max, what=f"<= {cpu_max:g} % of a core"),
    }


def build_report(req: BenchRequest, plan: Plan, files: RateFiles, ct_cmd: list[str], ct: CyclictestResult,
                 ct_cpu: float, hil: HilRun, daemon_timing: dict[str, Any], n_load: int, qos: bool) -> dict[str, Any]:
    """The report of one run (module docstring) without ``bench.wall_s``."""
    summary = hil.daemon_summary
    timing = summary["timing"]
    ct_stats = ct.histogram.stats()
    miss_threshold_us = plan.daemon.timing.miss_threshold_us
    ct_misses = _misses_above(ct.histogram, miss_threshold_us)
    baseline = {
        "tool": "cyclictest", "command": ct_cmd, "rate_hz": US_PER_S / round(plan.period_us), "cycles": ct.cycles,
        "wake_late_us": _pick(ct_stats), "misses": ct_misses,
        "miss_per_million": ct_misses * US_PER_S / ct.cycles if ct.cycles else 0.0,
        "overflow": ct.overflow, "cpu_percent": ct_cpu,
    }
    report: dict[str, Any] = {
        "rate_hz": req.rate_hz,
        "cycles": timing["cycles"],
        "wake_late_us": timing["wake_late_us"],
        "miss_per_million": timing["miss_per_million"],
        "sensor_to_command_us": timing["sensor_to_command_us"],
        "cpu_percent": summary["cpu_percent"],
        "baseline": baseline,
        "ratio_p99": _ratio(timing["wake_late_us"]["p99"], ct_stats["p99"]),
    }
    if "sensor_to_command_us_per_corner" in timing:
        report["sensor_to_command_us_per_corner"] = timing["sensor_to_command_us_per_corner"]
    report["ratio_miss_per_million"] = _ratio(report["miss_per_million"], baseline["miss_per_million"])
    report["acceptance"] = acceptance(report)
    s2c_trace = [v for v in daemon_timing.get("trace", {}).get("sensor_to_command_ns", []) if v != TRACE_NONE]
    report["daemon"] = {
        "wait": summary["wait"], "phase_us": summary.get("phase_us"), "duration_s": summary["duration_s"],
        "input_wait_periods": summary["input_wait_periods"], "input_wait_expired": summary["input_wait_expired"],
        "reused_input_cycles": timing["reused_input_cycles"],
        "misses": timing["misses"], "miss_threshold_us": miss_threshold_us, "overruns": timing["overruns"],
        "skipped": timing["skipped"], "compute_us": timing["compute_us"], "input_age_us": timing["input_age_us"],
        "sensor_to_command_samples": len(s2c_trace), "ecu_state_cycles": summary["ecu"]["cycles_in_state"],
        "ecu_transitions": summary["ecu"]["transitions"], "rt": summary["rt"],
    }
    report["daemon"]["while_sensors_flow"] = while_sensors_flow(daemon_timing.get("trace", {}), miss_threshold_us)
    report["sim"] = {"scenario": SCENARIO, "timing": hil.sim_metrics.get("timing"),
                     "commands": hil.sim_metrics.get("commands")}
    report["bench"] = {
        "order": "sequential: cyclictest, then daemon + simulator (HIL), back to back",
        "duration_s": req.duration_s, "load": req.load, "load_processes": n_load, "pm_qos_zero_latency": qos,
        "bus": {"kind": hil.bus, "bitrate": plan.bitrate_bps, "load_worst_case": plan.bus_load,
                "design_limit": LOAD_LIMIT, "within_design_limit": plan.bus_load <= LOAD_LIMIT},
        "phase_us": plan.phase_us, "files_dir": str(files.daemon_yaml.parent),
        "rate_files": {"dbc": str(files.dbc) if files.dbc else None, "controller_config": str(files.controller_yaml),
                       "artifact": str(files.artifact)},
    }
    return report


def while_sensors_flow(trace: dict[str, list[int]], miss_threshold_us: float) -> dict[str, Any]:
    """Wake lateness over the traced cycles from the first to the last cycle with a
    sensor-to-command sample (the simulator running), nearest-rank in 1 µs bins as daemon.timing;
    the headline figures cover the whole daemon run, start-up of the simulator included."""
    s2c = trace.get("sensor_to_command_ns", [])
    used = [i for i, v in enumerate(s2c) if v != TRACE_NONE]
    if not used:
        return {"cycles": 0}
    wake = trace["wake_late_ns"][used[0]:used[-1] + 1]
    h = Histogram("wake_late_us", 1, max(1, math.ceil(max(wake) / NS_PER_US)) + 1)
    for v in wake:
        h.record_ns(v)
    misses = sum(1 for v in wake if v > miss_threshold_us * NS_PER_US)
    return {"cycles": len(wake), "wake_late_us": _pick(h.stats()), "miss_per_million": misses * US_PER_S / len(wake)}


def _misses_above(hist: Histogram, threshold_us: float) -> int:
    """Samples above ``threshold_us`` from 1 µs-truncated bins: bins from ``floor(threshold) + 1`` µs
    on, plus the overflow (a sample of 500.x µs reads 500 in cyclictest and is not counted)."""
    if not threshold_us < hist.max_us:
        raise BenchError(f"histogram range {hist.max_us} us must exceed the miss threshold {threshold_us:g} us")
    counts = hist.counts()
    first = math.floor(threshold_us / hist.bin_us) + 1
    return int(sum(counts[first:]))


def _daemon_hist(timing_json: dict[str, Any], name: str) -> Histogram:
    """A Histogram back from the daemon's JSON dump (non-empty bins + overflow + exact max)."""
    h = timing_json["histograms"][name]
    bin_us, n_bins = h["bin_us"], h["range_us"] // h["bin_us"]
    counts = [0] * (n_bins + 1)
    for lower_us, count in h["bins"]:
        counts[lower_us // bin_us] = count
    counts[-1] = h["overflow"]
    return Histogram.from_counts(name, bin_us, counts, max_ns=round(h["max"] * NS_PER_US),
                                 min_ns=round(h["min"] * NS_PER_US), sum_ns=round(h["mean"] * NS_PER_US * h["count"]))


