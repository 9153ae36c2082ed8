"""One ``savgs bench timing`` run: cyclictest, then the daemon and the simulator, back to back.

One job: run the two measurements in order and write the report, histograms and plots. Order:
**sequential**: cyclictest first, then the HIL loop (``savgs.hil.run_hil``: daemon and simulator
as two processes on the isolated bus, random road A whose length is the duration). Run
concurrently, cyclictest (SCHED_FIFO 80 on the daemon's CPU) and the daemon (SCHED_FIFO 80 on the
same CPU) would delay each other's wake-ups: the figures would measure their interference, not the
kernel and not the daemon. Back to back, both see the same machine within ~2 minutes, which is
what "the baseline measured in the same run" can mean on a shared VM whose noise drifts.

Leaves nothing behind: cyclictest ends by its ``-D``; the load processes die with the bench; the
HIL namespace ends with its last process (savgs.hil); every child is reaped in ``finally``
blocks, also on Ctrl-C and SIGTERM. The daemon's and simulator's logs are copied to the output
directory, the ground truth (tens of MB) is not.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from common.atomic import write_text
from daemon.timing import P99
from dbc.busload import LOAD_LIMIT
from firmware_model.full_car import load_full_car
from savgs.bench.timing.baseline import CYCLICTEST_GRACE_S, cyclictest_command, ensure_cyclictest, run_cyclictest
from savgs.bench.timing.environment import cpu_load, pm_qos_zero_latency, sigterm_as_interrupt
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
from savgs.hil import HilError, HilRequest, run_hil
from sim_bridge.node import load_sim_config
from sim_bridge.scenarios import load_scenario

REPORT_FILE = "timing_bench.json"
DAEMON_TIMING_FILE = "daemon_timing.json"
CYCLICTEST_FILE = "cyclictest.txt"
HISTOGRAM_PLOT = "lateness_histograms.png"
TIMELINE_PLOT = "latency_over_time.png"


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
    busy_s = 2 * req.duration_s + TRACE_EXTRA_S + CYCLICTEST_GRACE_S
    with sigterm_as_interrupt(), cpu_load(req.load, busy_s, log) as n_load, pm_qos_zero_latency() as qos:
        log(f"cyclictest {' '.join(ct_cmd[1:])}")
        ct, ct_cpu = run_cyclictest(ct_cmd, req.duration_s, raw)
        log(f"cyclictest p99 {ct.histogram.percentile_us(P99):.0f} us, max {ct.max_us} us; "
            f"HIL {SCENARIO} {req.duration_s:g} s on the {req.bus} bus")
        try:
            hil = run_hil(hil_req)
            daemon_timing = json.loads((workdir / DAEMON_TIMING_FILE).read_text())
            shutil.copyfile(workdir / DAEMON_TIMING_FILE, out / f"daemon_timing_{rate_tag}.json")
        except HilError as exc:
            raise BenchError(f"{exc} (logs copied to {out})".replace(f"logs in {workdir}", "")) from None
        finally:   # the logs are kept, the ground truth (tens of MB) is not
            for name in ("daemon.log", "sim.log"):
                if (workdir / name).exists():
                    shutil.copyfile(workdir / name, out / f"{name.removesuffix('.log')}_{rate_tag}.log")
            shutil.rmtree(workdir, ignore_errors=True)
    report = build_report(req, plan, files, ct_cmd, ct, ct_cpu, hil, daemon_timing, n_load, qos)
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
