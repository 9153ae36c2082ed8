"""Lockstep replay speed against real time, Python and C firmware builds in the same run (issue 6 and
issue 15 acceptance: >= 50x for a 60 s log with ``--firmware c``).

One job: time ``savgs replay LOG --firmware F`` on a recorded log (default: a 60 s road_a SIL run
recorded into a temporary directory first) for both builds (daemon/firmware.py: python = the
Python step and cantools codec, c = the generated C step and codec) and say where the time goes.
Measured in the same rounds: python-can's reader alone and ``read_log`` (shared by both builds),
and per build: end to end (``session.replay_lockstep`` as the command runs it after the
interpreter's start-up: config, DBC, log reading, law construction, lockstep, report: the JSON's
``realtime_factor``), the lockstep loop alone, the control law's construction, and the floor the
replay cannot beat: the daemon's cycle code alone (``EcuCore.cycle`` fed the same frames, no log
reading, no comparison). Each part is timed once per round, the parts in turn; the fastest of
``--repeat`` rounds counts. Also printed: the machine's 1-minute load average (a shared VM: the
absolute figures move with it, the python/c ratios much less). Benchmark, not a test: nothing is
asserted (DESIGN.md §7).

    .venv/bin/python bench/bench_replay.py [LOG] [--repeat N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import can  # noqa: E402

from daemon.ecu import EcuCore, status_period_cycles  # noqa: E402
from daemon.main import DaemonConfig, ecu_codec, load_daemon_config, load_network, make_control_laws  # noqa: E402
from dbc.codec import Codec, load_codec  # noqa: E402
from dbc.logs import read_meta  # noqa: E402
from firmware_model.c_law import FIRMWARES  # noqa: E402
from savgs.cli import main as savgs_main  # noqa: E402
from savgs.replay import (  # noqa: E402
    SENSOR_FRAMES,
    RecordedLog,
    ReplaySetup,
    gc_paused,
    plan_cycles,
    read_log,
    session,
)

DEFAULT_SCENARIO = "road_a"
DEFAULT_DURATION_S = 60.0
TARGET_FACTOR = 50.0
US_PER_S = 1e6


def record_log(tmp: Path) -> Path:
    """The benchmark log: a 60 s road_a SIL recording in ``tmp`` (the replay and log-reader benches share it)."""
    log = tmp / "road_a_60s.log"
    rc = savgs_main(["record", str(log), "--sil", "--scenario", DEFAULT_SCENARIO, "--duration",
                     str(DEFAULT_DURATION_S)])
    if rc != 0:
        raise SystemExit(f"recording the benchmark log failed ({rc})")
    return log


def _timed_s(fn: Callable[[], Any]) -> tuple[float, Any]:
    """Wall time of one call, and its result."""
    t0 = time.perf_counter()
    result = fn()
    return time.perf_counter() - t0, result


def _python_can_read(path: Path) -> int:
    """python-can's reader alone, as read_log runs it (collector paused)."""
    reader = can.LogReader(str(path))
    try:
        with gc_paused():
            return len(list(reader))
    finally:
        reader.stop()


def _floor_s(log: RecordedLog, codec: Codec, cfg: DaemonConfig, setup: ReplaySetup) -> float:
    """EcuCore.cycle alone on the default schedule: the daemon's own cost per cycle (``cfg``'s firmware build)."""
    network = load_network(cfg)[1]
    plan = plan_cycles(log, cfg.rate_hz, status_period_cycles(codec, network, cfg.rate_hz))
    sensors = [(m, a) for m, n, a in zip(log.messages, log.names, log.arrival_s, strict=True) if n in SENSOR_FRAMES]
    batches, p = [], 0
    for slot in plan.slots:
        cut = slot.t_cmd_s - setup.cycle_latency_s
        q = p
        while q < len(sensors) and sensors[q][1] <= cut:
            q += 1
        batches.append((cut, [m for m, _ in sensors[p:q]]))
        p = q
    core = EcuCore(cfg.ecu, ecu_codec(cfg, codec), network, make_control_laws(cfg, network), rate_hz=cfg.rate_hz,
                   exo_angle_deg=setup.exo_angle_deg)
    with gc_paused():
        t0 = time.perf_counter()
        for now_s, frames in batches:
            core.cycle(now_s, frames)
        return time.perf_counter() - t0


def _end_to_end(path: Path, firmware: str) -> tuple[float, dict[str, Any]]:
    """What ``savgs replay LOG --firmware F --json`` does after the interpreter's start-up, timed."""
    t0 = time.perf_counter()
    report, _ = session.replay_lockstep(session.ReplayRequest(log=path, firmware=firmware), load_codec(), started_s=t0)
    return time.perf_counter() - t0, report


def _one_round(path: Path, codec: Codec, cfgs: dict[str, DaemonConfig], setup: ReplaySetup
               ) -> tuple[dict[str, dict[str, float]], RecordedLog, dict[str, dict[str, Any]]]:
    """Each part timed once, in turn, for each build (a busy moment of the machine then hits them alike)."""
    times: dict[str, dict[str, float]] = {f: {} for f in cfgs}
    reports: dict[str, dict[str, Any]] = {}
    shared: dict[str, float] = {}
    shared["python_can_read_s"], _ = _timed_s(lambda: _python_can_read(path))
    shared["read_s"], log = _timed_s(lambda: read_log(path, codec))
    for firmware, cfg in cfgs.items():
        t = times[firmware]
        t.update(shared)
        t["end_to_end_s"], reports[firmware] = _end_to_end(path, firmware)
        t["lockstep_s"] = reports[firmware]["lockstep_wall_s"]
        t["law_build_s"], _ = _timed_s(lambda cfg=cfg: next(iter(make_control_laws(cfg, load_network(cfg)[1])
                                                                   .values())))
        t["ecu_cycle_only_s"] = _floor_s(log, codec, cfg, setup)
    return times, log, reports


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", help="recorded log (default: record a 60 s road_a SIL run first)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of each part; the fastest counts")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    with tempfile.TemporaryDirectory(prefix="savgs-bench-replay-") as tmp:
        path = Path(args.log) if args.log else record_log(Path(tmp))
        meta = read_meta(path) or {}
        codec = load_codec()
        base = load_daemon_config()
        cfgs = {f: dataclasses.replace(base, firmware=f) for f in FIRMWARES}
        setup = ReplaySetup(base.ecu, base.rate_hz, base.max_frames_per_cycle, meta.get("exo_angle_deg", 90.0),
                            own_frames_received=bool(meta.get("daemon_receives_own_frames")),
                            cycle_latency_s=float(meta.get("cycle_latency_s", 0.0)))
        best: dict[str, dict[str, float]] = {f: {} for f in cfgs}
        for _ in range(args.repeat):
            times, log, reports = _one_round(path, codec, cfgs, setup)
            for f in cfgs:
                best[f] = {k: min(v, best[f].get(k, v)) for k, v in times[f].items()}
        duration = log.duration_s
        out: dict[str, Any] = {"log": str(path), "repeat": args.repeat, "duration_s": duration,
                               "frames": len(log.messages), "target_factor": TARGET_FACTOR, "machine_load_1min":
                               os.getloadavg()[0], "cpus": os.cpu_count()}
        for f in cfgs:
            b, rep = best[f], reports[f]
            cycles = rep["cycles"]
            out[f] = {"mismatches": rep["mismatches"], "commands_compared": rep["commands_compared"],
                      "realtime_factor": duration / b["end_to_end_s"],
                      "lockstep_only_factor": duration / b["lockstep_s"],
                      "ecu_cycle_only_factor": duration / b["ecu_cycle_only_s"], **b,
                      "us_per_cycle": {"end_to_end": US_PER_S * b["end_to_end_s"] / cycles,
                                       "read": US_PER_S * b["read_s"] / cycles,
                                       "lockstep": US_PER_S * b["lockstep_s"] / cycles,
                                       "ecu_cycle": US_PER_S * b["ecu_cycle_only_s"] / cycles}}
        out["ratio_python_to_c"] = {k: best["python"][k] / best["c"][k]
                                    for k in ("end_to_end_s", "lockstep_s", "ecu_cycle_only_s", "law_build_s")}
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
