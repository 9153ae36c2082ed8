"""One ``savgs bench timing`` run: cyclictest, then the daemon and the simulator, back to back.

One job: run the measurements in order and write the report, histograms and plots. Order:
**sequential**: cyclictest first, then the HIL loop (``savgs.hil.run_hil``: daemon and simulator
as two processes on the isolated bus, random road A whose length is the duration), and with
``--uds-poll-hz`` the same HIL run once more with a UDS tester (``savgs.uds_tester poll``, a third
process on the bus) reading ReadDataByIdentifier at that rate: ``uds_poll`` in the report gives
its wake-up and sensor-to-command figures and their p99 ratios to the run without it (with
``--uds-pairs N``, N such pairs in alternating order and the median ratios). Run
concurrently, cyclictest (SCHED_FIFO 80 on the daemon's CPU) and the daemon (SCHED_FIFO 80 on the
same CPU) would delay each other's wake-ups: the figures would measure their interference, not the
kernel and not the daemon. Back to back, both see the same machine within ~2 minutes, which is
what "the baseline measured in the same run" can mean on a shared VM whose noise drifts. At the
shipped rate a second HIL loop follows with the other firmware build (``firmware``: python or c,
daemon/firmware.py), so ``firmware_comparison`` holds the daemon's CPU and compute time with both
builds from the same run; the report's own keys are those of the first (the requested) build.

Leaves nothing behind: cyclictest ends by its ``-D``; the load processes die with the bench; the
HIL namespace ends with its last process (savgs.hil); every child is reaped in ``finally``
blocks, also on Ctrl-C and SIGTERM. The daemon's and simulator's logs are copied to the output
directory, the ground truth (tens of MB) is not.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from common.atomic import write_text
from daemon.diagnostics.host import other_cpus
from daemon.timing import P99
from dbc.busload import LOAD_LIMIT
from firmware_model.full_car import load_full_car
from savgs.bench.timing.baseline import CYCLICTEST_GRACE_S, cyclictest_command, ensure_cyclictest, run_cyclictest
from savgs.bench.timing.environment import cpu_load, pm_qos_zero_latency, sigterm_as_interrupt
from savgs.bench.timing.interleave import interleaved_figures
from savgs.bench.timing.rate_files import RateFiles, prepare_rate_files
from savgs.bench.timing.report import _daemon_hist, build_report
from savgs.bench.timing.request import (
    CORNER,
    SCENARIO,
    TRACE_EXTRA_S,
    BenchError,
    BenchRequest,
    Log,
    preflight,
    stderr_log,
)
from savgs.hil import HilError, HilRequest, HilRun, run_hil
from sim_bridge.node import load_sim_config
from sim_bridge.scenarios import load_scenario

REPORT_FILE = "timing_bench.json"
DAEMON_TIMING_FILE = "daemon_timing.json"
CYCLICTEST_FILE = "cyclictest.txt"
HISTOGRAM_PLOT = "lateness_histograms.png"
TIMELINE_PLOT = "latency_over_time.png"
OTHER_FIRMWARE = {"python": "c", "c": "python"}


def _hil_request(req: BenchRequest, files: RateFiles, workdir: Path) -> HilRequest:
    scenario = load_scenario(load_sim_config(files.sim_yaml).files.scenarios, SCENARIO)
    law_args = full_car_law_args(load_sim_config(files.sim_yaml).files.full_car) if req.full_car else None
    return HilRequest(scenario=SCENARIO, duration_s=req.duration_s, bus=req.bus,
                      exo_angle_deg=scenario.spec.theta_e_offset_deg, artifact_path=str(files.artifact),
                      controller_config=str(files.controller_yaml), vehicle_path=str(req.vehicle), corner=CORNER,
                      sim_config=str(files.sim_yaml), daemon_config=str(files.daemon_yaml),
                      bus_config=str(req.bus_config), workdir=workdir, law_args=law_args)


def full_car_law_args(full_car_yaml: str) -> dict[str, Any]:
    """The four-corner daemon's law arguments: each axle's configured artifact (built when
    missing or stale, as ``savgs simulate --vehicle full`` does), the car's vehicle and weights."""
    from savgs.controller_source import obtain_controller

    car = load_full_car(full_car_yaml)
    artifacts = {}
    for axle, a in car.params.axles.items():
        obtain_controller(None, config_path=car.config_path(a.controller_config), vehicle_path=car.vehicle_path,
                          corner_name=axle)
        artifacts[axle] = str(Path(a.controller_artifact).resolve())
    rear = car.params.axles["rear"]
    return {"vehicle": str(Path(car.vehicle_path).resolve()), "artifacts": artifacts,
            "controller_config": str(car.config_path(rear.controller_config).resolve())}


def _hil_run(hil_req: HilRequest, workdir: Path, out: Path, tag: str) -> tuple[HilRun, dict[str, Any]]:
    """One HIL loop; its daemon timing file, UDS tester result (if any) and logs copied to ``out``,
    ``workdir`` removed."""
    try:
        hil = run_hil(hil_req)
        daemon_timing = json.loads((workdir / DAEMON_TIMING_FILE).read_text())
        shutil.copyfile(workdir / DAEMON_TIMING_FILE, out / f"daemon_timing_{tag}.json")
        tester = workdir / UDS_TESTER_FILE
        if tester.exists():
            shutil.copyfile(tester, out / f"uds_tester_{tag}.json")
    except HilError as exc:
        raise BenchError(f"{exc} (logs copied to {out})".replace(f"logs in {workdir}", "")) from None
    finally:   # the logs are kept, the ground truth (tens of MB) is not
        for name in ("daemon.log", "sim.log", "extra.log"):
            if (workdir / name).exists():
                shutil.copyfile(workdir / name, out / f"{name.removesuffix('.log')}_{tag}.log")
        shutil.rmtree(workdir, ignore_errors=True)
    return hil, daemon_timing


def _firmware_figures(hil: HilRun) -> dict[str, Any]:
    summary = hil.daemon_summary
    timing = summary["timing"]
    return {"firmware": summary.get("firmware"), "cpu_percent": summary["cpu_percent"],
            "compute_us": timing["compute_us"], "wake_late_us": timing["wake_late_us"],
            "sensor_to_command_us": timing["sensor_to_command_us"], "cycles": timing["cycles"]}


def firmware_comparison(measured: str, hil: HilRun, other: tuple[str, HilRun] | None,
                        skipped: str | None = None) -> dict[str, Any]:
    """The daemon's CPU and timing with each firmware build, same bench run (python / c ratios);
    ``{"skipped": reason}`` where no other build ran."""
    if other is None:
        return {"skipped": skipped}
    runs = {measured: _firmware_figures(hil), other[0]: _firmware_figures(other[1])}
    py, c = runs["python"], runs["c"]
    return {**runs, "order": f"{measured} first, then {other[0]}",
            "cpu_ratio_python_to_c": py["cpu_percent"] / c["cpu_percent"] if c["cpu_percent"] else None,
            "compute_p50_ratio_python_to_c": (py["compute_us"]["p50"] / c["compute_us"]["p50"]
                                              if c["compute_us"]["p50"] else None)}


UDS_TESTER_FILE = "uds_tester.json"
UDS_POLL_MAX_S_PER_RUN_S = 3.0      # the tester's own limit; the orchestrator ends it with the simulator
UDS_RATIO_KEYS = ("ratio_wake_late_p99", "ratio_sensor_to_command_p99")
UDS_PAIR_KEYS = (*UDS_RATIO_KEYS, "baseline_wake_late_us_p99", "baseline_sensor_to_command_us_p99")


def _uds_hil(req: BenchRequest, files: RateFiles, out: Path, tag: str, cpus: tuple[int, ...],
             tester: bool, window_s: float | None = None) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """One HIL run with the UDS tester polling at ``req.uds_poll_hz`` (pinned off the daemon's
    ``cpus``, as a separate tester device would be; in alternate windows of ``window_s``), or
    without it: (the tester's result, the daemon's timing)."""
    workdir = Path(tempfile.mkdtemp(prefix="savgs-bench-uds-"))
    hil_req = _hil_request(req, files, workdir)
    if not tester:
        return None, _hil_run(hil_req, workdir, out, tag)[1]
    hil_req = dataclasses.replace(hil_req, extra_cmd_templates=((
        sys.executable, "-m", "savgs.uds_tester", "poll", "{daemon_yaml}", "{bus_yaml}", repr(req.uds_poll_hz),
        repr(UDS_POLL_MAX_S_PER_RUN_S * req.duration_s), str(workdir / UDS_TESTER_FILE),
        ",".join(str(c) for c in sorted(other_cpus(cpus))),
        *(() if window_s is None else ("--window-s", repr(window_s)))),))
    try:
        _, timing = _hil_run(hil_req, workdir, out, tag)
        return json.loads((out / f"uds_tester_{tag}.json").read_text()), timing
    except (OSError, ValueError) as exc:
        raise BenchError(f"the UDS tester left no result ({exc}); its log: {out}/extra_{tag}.log") from None


def _uds_figures(with_timing: dict[str, Any], without_timing: dict[str, Any]) -> dict[str, Any]:
    figures: dict[str, Any] = {}
    for key in ("wake_late_us", "sensor_to_command_us"):
        with_tester = _daemon_hist(with_timing, key)
        without = _daemon_hist(without_timing, key)
        figures[key] = {"p50": with_tester.percentile_us(0.5), "p99": with_tester.percentile_us(P99),
                        "max": with_tester.max_ns / 1e3}
        base_p99 = without.percentile_us(P99)
        ratio = with_tester.percentile_us(P99) / base_p99 if base_p99 else None
        figures[f"ratio_{key.removesuffix('_us')}_p99"] = ratio
        figures[f"baseline_{key}_p99"] = base_p99
    return figures


def _uds_poll(req: BenchRequest, files: RateFiles, out: Path, tag: str, base_timing: dict[str, Any],
              cpus: tuple[int, ...], log: Log) -> dict[str, Any]:
    """The HIL run again with the UDS tester, against the run without it (``base_timing``); with
    ``req.uds_pairs`` > 1 that many pairs, each further pair run in alternating order (tester
    second, then first, ...) so that drift between runs minutes apart cancels in the median; with
    ``req.uds_window_s`` one run with the tester in alternate windows (``_uds_windows``)."""
    if req.uds_window_s is not None:
        return _uds_windows(req, files, out, tag, base_timing, cpus)
    tester, timing = _uds_hil(req, files, out, f"{tag}_uds", cpus, tester=True)
    report = {"poll_hz": req.uds_poll_hz, "tester": tester, **_uds_figures(timing, base_timing)}
    if req.uds_pairs == 1:
        return report
    pairs = [{k: report[k] for k in UDS_PAIR_KEYS}]
    for i in range(1, req.uds_pairs):
        tester_first = i % 2 == 1
        log(f"UDS pair {i + 1}/{req.uds_pairs}: {'with' if tester_first else 'without'} the tester first")
        runs = {}
        for with_tester in ((True, False) if tester_first else (False, True)):
            runs[with_tester] = _uds_hil(req, files, out, f"{tag}_uds{i + 1}_{'with' if with_tester else 'without'}",
                                         cpus, tester=with_tester)
        figures = _uds_figures(runs[True][1], runs[False][1])
        pairs.append({"tester_first": tester_first, "responses": runs[True][0]["responses"],
                      "errors": runs[True][0]["errors"], **{k: figures[k] for k in UDS_PAIR_KEYS}})
    report["pairs"] = pairs
    for key in UDS_RATIO_KEYS:
        ratios = [p[key] for p in pairs if p[key] is not None]
        report[f"median_{key}"] = statistics.median(ratios) if ratios else None
    return report


UDS_WINDOW_GUARD_S = 0.05   # left out after each switch: a request in flight, the tester waking up


def _uds_windows(req: BenchRequest, files: RateFiles, out: Path, tag: str, base_timing: dict[str, Any],
                 cpus: tuple[int, ...]) -> dict[str, Any]:
    """One HIL run with the tester polling in alternate windows: its effect from the daemon's
    per-cycle trace, polling against silent windows of the same run (``interleave``); the figures
    against the separate run without the tester (``base_timing``) beside them."""
    window_s = req.uds_window_s
    assert window_s is not None
    tester, timing = _uds_hil(req, files, out, f"{tag}_uds_windows", cpus, tester=True, window_s=window_s)
    assert tester is not None
    if "trace" not in timing:
        raise BenchError("--uds-windows needs the daemon's per-cycle trace (timing.trace_cycles); it is off")
    try:
        figures = interleaved_figures(timing["trace"], tester["windows_ns"], UDS_WINDOW_GUARD_S)
    except ValueError as exc:
        raise BenchError(f"--uds-windows: {exc} (the run is shorter than two windows while the sensors flow)") from None
    report: dict[str, Any] = {"poll_hz": req.uds_poll_hz, "mode": "windows", "window_s": window_s,
                              "tester": {k: v for k, v in tester.items() if k != "windows_ns"}}
    for key in ("wake_late", "sensor_to_command"):
        f = figures[key]
        report[f"{key}_us"] = {"p50": f["polling_p50_us"], "p99": f["polling_p99_us"]}
        report[f"ratio_{key}_p99"] = figures[f"ratio_{key}_p99"]
        report[f"baseline_{key}_us_p99"] = f["silent_p99_us"]
    report["interleaved"] = figures
    report["separate_runs"] = {k: v for k, v in _uds_figures(timing, base_timing).items()
                               if k.startswith(("ratio_", "baseline_"))}
    return report


def run_bench(req: BenchRequest, log: Log = stderr_log) -> dict[str, Any]:
    """The whole bench (module docstring); returns the report (also written to the out dir)."""
    t_start = time.monotonic()
    plan = preflight(req)
    out = Path(req.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rate_tag = f"{req.rate_hz:g}hz"
    files = prepare_rate_files(req, plan, out / f"config_{rate_tag}", log)
    cyclictest = ensure_cyclictest(log)
    hist_max_us = plan.daemon.timing.histogram_max_us
    ct_cmd = cyclictest_command(cyclictest, req.duration_s, plan.period_us, plan.cyclictest_priority, hist_max_us,
                                plan.cpus)
    if plan.bus_load > LOAD_LIMIT:
        log(f"rate {req.rate_hz:g} Hz: worst-case bus load {plan.bus_load:.0%} of {plan.bitrate_bps} bit/s, "
            f"allowed (<= 100 %) but above the {LOAD_LIMIT:.0%} design target (DESIGN.md §5)")
    raw = out / f"{CYCLICTEST_FILE.removesuffix('.txt')}_{rate_tag}.txt"
    workdir = Path(tempfile.mkdtemp(prefix="savgs-bench-hil-"))
    hil_req = _hil_request(req, files, workdir)
    # cyclictest, HIL, (HIL with the other firmware,) (HIL with the UDS tester, two more per further pair)
    runs = 2 + (plan.comparison_skipped is None) + (0 if req.uds_poll_hz is None else 2 * req.uds_pairs - 1)
    busy_s = runs * req.duration_s + (runs - 1) * TRACE_EXTRA_S + CYCLICTEST_GRACE_S
    with sigterm_as_interrupt(), cpu_load(req.load, busy_s, log) as n_load, pm_qos_zero_latency() as qos:
        log(f"cyclictest {' '.join(ct_cmd[1:])}")
        ct, ct_cpu = run_cyclictest(ct_cmd, req.duration_s, raw)
        log(f"cyclictest p99 {ct.histogram.percentile_us(P99):.0f} us, max {ct.max_us} us; "
            f"HIL {SCENARIO} {req.duration_s:g} s on the {req.bus} bus")
        hil, daemon_timing = _hil_run(hil_req, workdir, out, rate_tag)
        other = None
        if plan.comparison_skipped is None:   # the other firmware build, same road, right after
            other_build = OTHER_FIRMWARE[plan.daemon.firmware]
            log(f"HIL {SCENARIO} {req.duration_s:g} s with firmware {other_build} (comparison)")
            other_dir = Path(tempfile.mkdtemp(prefix="savgs-bench-hil-"))
            other = other_build, _hil_run(dataclasses.replace(hil_req, firmware=other_build, workdir=other_dir),
                                          other_dir, out, f"{rate_tag}_{other_build}")[0]
        uds = None
        if req.uds_poll_hz is not None:
            windows = "" if req.uds_window_s is None else f" in alternate {req.uds_window_s:g} s windows"
            log(f"HIL {SCENARIO} {req.duration_s:g} s again, with a UDS tester polling at {req.uds_poll_hz:g} Hz"
                f"{windows}")
            uds = _uds_poll(req, files, out, rate_tag, daemon_timing, plan.cpus, log)
    report = build_report(req, plan, files, ct_cmd, ct, ct_cpu, hil, daemon_timing, n_load, qos)
    report["firmware"] = plan.daemon.firmware
    report["firmware_comparison"] = firmware_comparison(plan.daemon.firmware, hil, other, plan.comparison_skipped)
    if uds is not None:
        report["uds_poll"] = uds
    miss_threshold_us = plan.daemon.timing.miss_threshold_us
    if req.plots:
        from savgs.bench.timing.plots import latency_over_time, lateness_histograms

        hists = {"cyclictest": ct.histogram,
                 "daemon": _daemon_hist(daemon_timing, "wake_late_us"),
                 "daemon sensor-to-command": _daemon_hist(daemon_timing, "sensor_to_command_us")}
        lateness_histograms(out / f"{HISTOGRAM_PLOT.removesuffix('.png')}_{rate_tag}.png", hists, miss_threshold_us,
                            f"wake-up lateness at {req.rate_hz:g} Hz, {req.duration_s:g} s"
                            f"{', under load' if req.load else ''}")
        latency_over_time(out / f"{TIMELINE_PLOT.removesuffix('.png')}_{rate_tag}.png",
                          daemon_timing.get("trace", {}), req.rate_hz, miss_threshold_us)
    report["bench"]["wall_s"] = time.monotonic() - t_start
    write_text(out / f"{REPORT_FILE.removesuffix('.json')}_{rate_tag}.json", json.dumps(report, indent=1) + "\n")
    return report
