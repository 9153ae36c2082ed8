"""SecOC's CPU cost at 1 kHz: the full car's ECU cycle with and without authentication (issue 13 item 3).

One job: measure, in the same run, ``EcuCore.cycle`` on the full car's CAN FD network
(config/network_full.yaml) checking the four corner frames' MACs and authenticating its SAVGS_CMD
(``dbc.secoc``), against the same core on the same network with its ``secoc`` section removed (no
check, reserved bytes 0), fed the same frames a full-car simulator node sends on the bump. The two
variants are timed in turn each round and the fastest of ``--repeat`` rounds counts; the ratio is
the figure (the VM is shared and noisy). Also the per-frame cost of authenticating (sender) and
checking (receiver) one frame. Prints one JSON object. Benchmark, not a test.

    .venv/bin/python bench/bench_secoc.py [--cycles N] [--repeat N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from bench.bench_full_daemon import PERIOD_S, US_PER_S, _frames_per_cycle, _time_core  # noqa: E402
from common.paths import config_file  # noqa: E402
from daemon.ecu import EcuCore  # noqa: E402
from daemon.main import load_daemon_config, load_network, make_control_laws  # noqa: E402
from dbc.secoc import load_secoc  # noqa: E402

FRAME_REPEAT = 20000


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000, help="ECU cycles per variant and round (1 ms each)")
    ap.add_argument("--repeat", type=int, default=5, help="rounds; the fastest counts")
    args = ap.parse_args(argv)
    cycles = _frames_per_cycle(args.cycles)
    cfg = load_daemon_config(config_file("daemon_full.yaml"))
    codec, network = load_network(cfg)
    secoc = load_secoc(codec, network)
    assert secoc is not None, "config/network_full.yaml has no secoc section"
    plain = dataclasses.replace(network, secoc=None)
    best: dict[str, float] = {}
    for _ in range(args.repeat):
        runs = {"secoc": _time_core(EcuCore(cfg.ecu, codec, network, make_control_laws(cfg, network),
                                            rate_hz=cfg.rate_hz, secoc=secoc), cycles),
                "no_secoc": _time_core(EcuCore(cfg.ecu, codec, plain, make_control_laws(cfg, plain),
                                               rate_hz=cfg.rate_hz), cycles)}
        for k, v in runs.items():
            best[k] = min(best.get(k, float("inf")), v)
    frame = next(m for m in cycles[1] if m.arbitration_id in secoc.frame_ids)
    data, t = bytes(frame.data), frame.timestamp
    sender = secoc.sender()
    t0 = time.perf_counter()
    for k in range(FRAME_REPEAT):
        sender.protect(frame.arbitration_id, data, t + k * PERIOD_S)
    protect_us = (time.perf_counter() - t0) / FRAME_REPEAT * US_PER_S
    t0 = time.perf_counter()
    for _ in range(FRAME_REPEAT):
        secoc.check(frame.arbitration_id).check(data, t)
    check_us = (time.perf_counter() - t0) / FRAME_REPEAT * US_PER_S
    n_auth = sum(1 for m in cycles[1] if m.arbitration_id in secoc.frame_ids)
    print(json.dumps({
        "cycles": args.cycles, "repeat": args.repeat, "rate_hz": cfg.rate_hz,
        "cycle_us": {k: round(v, 2) for k, v in best.items()},
        "secoc_over_no_secoc": round(best["secoc"] / best["no_secoc"], 3),
        "secoc_cost_us_per_cycle": round(best["secoc"] - best["no_secoc"], 2),
        "secoc_cpu_percent_at_rate": round((best["secoc"] - best["no_secoc"]) * cfg.rate_hz / US_PER_S * 100.0, 2),
        "frames_checked_per_cycle": n_auth, "frames_authenticated_per_cycle": len(network.command_frames),
        "protect_us_per_frame": round(protect_us, 2), "check_us_per_frame": round(check_us, 2),
    }, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
