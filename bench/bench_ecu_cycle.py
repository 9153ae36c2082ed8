"""ECU cycle cost of two source trees, same run: ``EcuCore.cycle`` on nominal sensor frames.

One job: time the daemon's per-cycle code (read -> update -> write with the firmware step, three
input frames per cycle, a status frame every tenth) of this checkout against another checkout
(e.g. main) in alternating rounds (A B A B ...), each round a fresh subprocess with that tree first
on ``sys.path``, and print the median per-cycle time of each tree and their ratio. Figures are only
comparable within one run (DESIGN.md §6: the VMs are shared).

    .venv/bin/python bench/bench_ecu_cycle.py --other /work/main [--rounds 6] [--cycles 20000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

ROUND = r"""
import gc, json, math, sys, time
from daemon.main import load_daemon_config, load_network, make_control_laws
from daemon.ecu import EcuCore
from dbc.e2e import next_counter
cfg = load_daemon_config()
codec, network = load_network(cfg)
laws = make_control_laws(cfg, network)
core = EcuCore(cfg.ecu, codec, network, laws, rate_hz=cfg.rate_hz)
values = {"BODY_ACC": {"SprungAccZ_mps2": 0.5}, "WHEEL_NODE": {"UnsprungAccZ_mps2": -1.0, "SuspDeflection_m": 0.01},
          "ACT_DRIVE": {"DriveEnabled": 1, "TorqueLimited": 0, "PowerLimited": 0, "SpeedLimited": 0,
                        "SlAngle_rad": 1.5708, "SlSpeed_radps": 0.0, "OverTemp": 0, "DriveFault": 0}}
n = int(sys.argv[1])
period = 1e-3
t0 = 1.7e9
frames = []
for k in range(n + 1):
    c = k % 16
    frames.append([codec.encode(name, v, c, t0 + (k - 1) * period + 3e-4) for name, v in values.items()])
gc.collect(); gc.disable()
for k in range(200):
    core.cycle(t0 + k * period, frames[k])
times = []
for k in range(200, n + 1):
    a = time.perf_counter_ns()
    core.cycle(t0 + k * period, frames[k])
    times.append(time.perf_counter_ns() - a)
times.sort()
print(json.dumps({"median_us": times[len(times) // 2] / 1e3, "p90_us": times[int(0.9 * len(times))] / 1e3,
                  "state": core.state.name}))
"""


def one_round(tree: Path, cycles: int) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    res = subprocess.run([sys.executable, "-c", ROUND, str(cycles)], cwd=HERE, env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--other", required=True, help="the other checkout (e.g. /work/main)")
    p.add_argument("--rounds", type=int, default=6, help="rounds per tree, alternating (default 6)")
    p.add_argument("--cycles", type=int, default=20000, help="cycles per round (default 20000)")
    args = p.parse_args()
    trees = {"this": HERE, "other": Path(args.other).resolve()}
    got: dict[str, list[float]] = {k: [] for k in trees}
    for _ in range(args.rounds):
        for name, tree in trees.items():
            r = one_round(tree, args.cycles)
            assert r["state"] == "ACTIVE", (name, r)
            got[name].append(r["median_us"])
    med = {k: statistics.median(v) for k, v in got.items()}
    print(json.dumps({"this_us": med["this"], "other_us": med["other"], "ratio": med["this"] / med["other"],
                      "rounds": got, "cycles": args.cycles}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
