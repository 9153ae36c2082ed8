"""The simulator node in real time (HIL): paced to the wall clock on a real bus (DESIGN.md §6).

One job: ``run_realtime`` wakes at each next sample instant of a ``SimNode`` (absolute
deadlines on CLOCK_MONOTONIC), drains the bus without blocking, advances the node to *now*
(after a late wake-up it integrates several steps and sends the missed frames at once: the
plant keeps real time and never runs ahead of it by more than the step in progress), and sends
the frames stamped with ``time.time()`` at the send (the timebase of socketcan and
udp_multicast receive timestamps); received timestamps are mapped back to virtual time. With
``align_to_grid`` virtual time 0 lies on a multiple of the sample period on CLOCK_REALTIME from
the epoch (``common.clock``), so the sensors sample on the grid the daemon's
``scheduler.phase_us`` is counted from. RT setup (priority, affinity, GC) is ``common.rt``;
SIGINT/SIGTERM stop the run cleanly.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np

from common.atomic import write_text
from common.clock import grid_start_monotonic_s, realtime_offset_ns, sleep_until_monotonic
from common.rt import RealtimeConfig, RealtimeSetup
from common.signals import StopFlag, stop_on_signals
from common.units import NS_PER_S, PERCENT, US_PER_S
from sim_bridge.node import SimNode

log = logging.getLogger(__name__)

PERCENTILES = {"p50": 50.0, "p99": 99.0, "p999": 99.9}
GROUND_TRUTH_FILE = "groundtruth.npz"
METRICS_FILE = "metrics.json"


def _percentiles_us(values_s: Sequence[float]) -> dict[str, float | None]:
    if not values_s:
        return {**dict.fromkeys(PERCENTILES), "max": None}
    arr = np.asarray(values_s) * US_PER_S
    return {**{k: float(np.percentile(arr, q)) for k, q in PERCENTILES.items()}, "max": float(np.max(arr))}


def write_outputs(node: SimNode, out_dir: str | Path, report: Mapping[str, Any]) -> dict[str, str]:
    """Ground truth (npz) and the report (JSON), both atomic; returns their paths."""
    out = Path(out_dir)
    paths = {"ground_truth": str(out / GROUND_TRUTH_FILE), "metrics": str(out / METRICS_FILE)}
    node.ground_truth().save(paths["ground_truth"])
    write_text(paths["metrics"], json.dumps(report, indent=2) + "\n")
    return paths


def run_realtime(node: SimNode, bus: can.BusABC, duration_s: float, rt: RealtimeConfig, *, align_to_grid: bool = False,
                 out_dir: str | Path | None = None, stop: threading.Event | None = None,
                 bus_info: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run ``node`` for ``duration_s`` of wall-clock time on ``bus`` (HIL; DESIGN §6).

    Wakes at each next sample instant (absolute deadline on ``time.monotonic``), drains the
    bus without blocking, advances the node to *now* (so after a late wake-up it integrates
    several steps and sends the missed frames at once), and sends the frames stamped with
    ``time.time()`` at the send. Stops at ``duration_s`` (clipped to the scenario), on
    SIGINT/SIGTERM or when ``stop`` is set; then writes ``groundtruth.npz`` and
    ``metrics.json`` into ``out_dir`` (if given) and returns the report: ``node.metrics()``
    plus ``realtime_factor``, ``timing`` (wake-up and frame-send lateness in µs,
    p50/p99/p999/max), ``bus`` (the bus class and ``bus_info``, e.g. interface/channel) and ``rt``
    (``common.rt.RtReport``: the RT setup in force and its warnings)."""
    if not duration_s > 0.0:
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    stop = threading.Event() if stop is None else stop
    signalled = StopFlag()
    setup = RealtimeSetup(rt)
    rt_report = setup.apply()
    for warning in rt_report.warnings:
        log.warning("sim: %s; pacing jitter will be larger", warning)
    while bus.recv(timeout=0.0) is not None:  # traffic from before the run has no virtual time
        pass
    wake_late: list[float] = []
    send_late: list[float] = []
    send_errors = 0
    max_catch_up = 0
    start_v = node.until_s
    end_v = min(start_v + duration_s, node.end_time_s)
    t0_mono = time.monotonic() - start_v
    align_grid_s = node.sample_period_s if align_to_grid else 0.0
    if align_to_grid:  # virtual 0 on the wall-clock grid (sensor instants on it too)
        t0_mono = grid_start_monotonic_s(t0_mono, align_grid_s)
    epoch_of_v0 = t0_mono + realtime_offset_ns() / NS_PER_S
    node.set_time_base(epoch_of_v0)   # SecOC freshness on the bus's clock, as the ECU counts it
    wall_start = time.monotonic()
    cpu_start = time.process_time()
    with stop_on_signals(signalled):
        while True:  # at least one advance, so a run stopped at once still has a ground truth
            nxt = node.next_frame_time_s()
            deadline = end_v if nxt is None or nxt > end_v else nxt
            sleep_until_monotonic(t0_mono + deadline)
            now_v = time.monotonic() - t0_mono
            wake_late.append(now_v - deadline)
            received = []
            while (msg := bus.recv(timeout=0.0)) is not None:
                msg.timestamp = msg.timestamp - epoch_of_v0 if msg.timestamp > 0.0 else now_v
                received.append(msg)
            k_before = node.step_index
            frames = node.advance(min(now_v, end_v), received)
            max_catch_up = max(max_catch_up, node.step_index - k_before)
            for msg in frames:
                send_late.append(time.monotonic() - t0_mono - msg.timestamp)
                msg.timestamp = time.time()
                try:
                    bus.send(msg)
                except can.CanError as exc:
                    send_errors += 1
                    log.warning("sim: send failed: %s", exc)
            if deadline >= end_v or stop.is_set() or signalled.requested:
                break
    wall_s = time.monotonic() - wall_start
    cpu_s = time.process_time() - cpu_start
    setup.restore()
    stopped_by = signalled.reason if signalled.requested else ("stop" if stop.is_set() else "duration")
    report = node.metrics()
    report["realtime_factor"] = (node.until_s - start_v) / wall_s if wall_s > 0.0 else None
    report["timing"] = {"wakeups": len(wake_late), "wake_late_us": _percentiles_us(wake_late),
                        "frame_send_late_us": _percentiles_us(send_late), "max_catch_up_steps": max_catch_up,
                        "send_errors": send_errors, "wall_s": wall_s, "align_grid_s": align_grid_s,
                        "cpu_percent": PERCENT * cpu_s / wall_s if wall_s > 0.0 else None, "stopped_by": stopped_by}
    report["bus"] = {"class": type(bus).__name__, "channel_info": str(bus.channel_info), **(bus_info or {})}
    report["rt"] = dataclasses.asdict(rt_report)
    if out_dir is not None:
        report["files"] = write_outputs(node, out_dir, report)
    return report
