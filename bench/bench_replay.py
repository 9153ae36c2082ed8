"""Lockstep replay speed against real time (issue 6 acceptance: >= 50x for a 60 s log).

One job: time ``savgs.replay.lockstep`` on a recorded log (default: a 60 s road_a SIL run
recorded into a temporary directory first) and, in the same run, the floor it cannot beat:
the daemon's cycle code alone (``EcuCore.cycle`` fed the same frames, no log reading, no
comparison). Prints one JSON object: log duration, replay wall time, ``realtime_factor``
(log seconds per wall second), the floor's factor, and the read/replay split.
Benchmark, not a test: nothing is asserted (DESIGN.md §7).

    .venv/bin/python bench/bench_replay.py [LOG] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from daemon.ecu import EcuCore  # noqa: E402
from daemon.main import load_daemon_config, make_control_law  # noqa: E402
from dbc.codec import load_codec  # noqa: E402
from savgs.cli import main as savgs_main  # noqa: E402
from savgs.record import read_meta  # noqa: E402
from savgs.replay import SENSOR_FRAMES, ReplaySetup, lockstep, plan_cycles, read_log  # noqa: E402

DEFAULT_SCENARIO = "road_a"
DEFAULT_DURATION_S = 60.0
TARGET_FACTOR = 50.0


def _record(tmp: Path) -> Path:
    log = tmp / "road_a_60s.log"
    rc = savgs_main(["record", str(log), "--sil", "--scenario", DEFAULT_SCENARIO, "--duration",
                     str(DEFAULT_DURATION_S)])
    if rc != 0:
        raise SystemExit(f"recording the benchmark log failed ({rc})")
    return log


def _floor_s(log, codec, cfg, setup: ReplaySetup) -> float:
    """EcuCore.cycle alone on the default schedule: the daemon's own cost per cycle."""
    plan = plan_cycles(log, codec, cfg.rate_hz, cfg.ecu.status.period_cycles)
    sensors = [(m, a) for m, n, a in zip(log.messages, log.names, log.arrival_s, strict=True) if n in SENSOR_FRAMES]
    batches, p = [], 0
    for slot in plan.slots:
        cut = slot.t_cmd_s - setup.cycle_latency_s
        q = p
        while q < len(sensors) and sensors[q][1] <= cut:
            q += 1
        batches.append((cut, [m for m, _ in sensors[p:q]]))
        p = q
    core = EcuCore(cfg.ecu, codec, make_control_law(cfg), rate_hz=cfg.rate_hz, exo_angle_deg=setup.exo_angle_deg)
    t0 = time.perf_counter()
    for now_s, frames in batches:
        core.cycle(now_s, frames)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", help="recorded log (default: record a 60 s road_a SIL run first)")
    ap.add_argument("--repeat", type=int, default=3, help="timed replays; the fastest counts")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="savgs-bench-replay-") as tmp:
        path = Path(args.log) if args.log else _record(Path(tmp))
        meta = read_meta(path) or {}
        codec = load_codec()
        cfg = load_daemon_config()
        best_read = best_replay = float("inf")
        result = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            log = read_log(path, codec)
            best_read = min(best_read, time.perf_counter() - t0)
            setup = ReplaySetup(cfg.ecu, cfg.rate_hz, cfg.max_frames_per_cycle, meta.get("exo_angle_deg", 90.0),
                                own_frames_received=bool(meta.get("daemon_receives_own_frames")),
                                cycle_latency_s=float(meta.get("cycle_latency_s", 0.0)))
            result = lockstep(log, codec, setup, lambda: make_control_law(cfg))
            best_replay = min(best_replay, result.wall_s)
        floor = min(_floor_s(log, codec, cfg, setup) for _ in range(args.repeat))
        duration = log.duration_s
        total = best_read + best_replay
        out = {"log": str(path), "duration_s": duration, "frames": len(log.messages), "cycles": result.cycles,
               "mismatches": result.mismatches, "read_s": best_read, "replay_s": best_replay, "wall_s": total,
               "realtime_factor": duration / total, "target_factor": TARGET_FACTOR,
               "ecu_cycle_only_s": floor, "ecu_cycle_only_factor": duration / floor,
               "ecu_cycle_us": 1e6 * floor / result.cycles, "replay_us_per_cycle": 1e6 * total / result.cycles}
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
