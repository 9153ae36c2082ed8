"""One ECU daemon for the four corners, or one per corner: the ECU cycle's cost both ways (issue 12).

One job: measure, in the same run, the daemon's cycle code (``EcuCore.cycle``) on the full car's
CAN FD network (dbc/savgs_fd.dbc, config/network_full.yaml) as one daemon for all four corners
and as four one-corner daemons (each its own ``EcuCore`` on a one-corner copy of the contract,
each fed every frame of the shared bus, as a per-corner process would be: its own corner's
frame, the other three corners' and the other daemons' commands), with the quarter car's
one-corner classic-CAN cycle beside them as the baseline. The frames are those a full-car
simulator node (``sim_bridge.full_car_node``) sends on the bump; each variant is timed once per
round, the variants in turn, and the fastest of ``--repeat`` rounds counts. Also the worst-case
bus load of the two command layouts (one 24-byte SAVGS_CMD for four corners, the shipped DBC,
against four per-corner command frames of the same layout per corner) from
``dbc.busload.fd_frame_bits_worst_case``. Prints one JSON object. Benchmark, not a test.

    .venv/bin/python bench/bench_full_daemon.py [--cycles N] [--repeat N]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import can  # noqa: E402

from common.paths import config_file  # noqa: E402
from daemon.ecu import EcuCore  # noqa: E402
from daemon.main import load_daemon_config, load_network, make_control_laws  # noqa: E402
from dbc.bus import load_bus_config  # noqa: E402
from dbc.busload import fd_frame_bits_worst_case  # noqa: E402
from dbc.contract import resolve_network  # noqa: E402
from dbc.secoc import load_secoc  # noqa: E402
from sim_bridge.full_car_node import node_for_config  # noqa: E402
from sim_bridge.node import load_sim_config  # noqa: E402

US_PER_S = 1e6
PERIOD_S = 1e-3
PERCENT = 100.0


def _frames_per_cycle(n_cycles: int) -> list[list[can.Message]]:
    node = node_for_config(load_sim_config(config_file("sim_full.yaml")), "bump")
    return [node.advance(k * PERIOD_S) for k in range(n_cycles)]


def _time_core(core: EcuCore, cycles: list[list[can.Message]]) -> float:
    cycle = core.cycle
    gc.disable()
    t0 = time.perf_counter()
    for k, frames in enumerate(cycles):
        cycle(k * PERIOD_S + 1e-4, frames)
    dt = time.perf_counter() - t0
    gc.enable()
    return dt / len(cycles) * US_PER_S


def _one_corner_network(corner: str, all_corners: list[str], workdir: Path) -> Path:
    patch = workdir / f"network_{corner}.yaml"
    others = "".join(f"    {c}: null\n" for c in all_corners if c != corner)
    patch.write_text(f"base: {config_file('network_full.yaml')}\ncorners:\n{others}status:\n  corner_state: null\n")
    return patch


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000, help="ECU cycles per variant and round (1 ms each)")
    ap.add_argument("--repeat", type=int, default=3, help="rounds; the fastest counts")
    args = ap.parse_args(argv)
    cycles = _frames_per_cycle(args.cycles)
    full_cfg = load_daemon_config(config_file("daemon_full.yaml"))
    codec, network = load_network(full_cfg)
    corners = [c.name for c in network.corners]
    quarter_cfg = load_daemon_config(config_file("daemon.yaml"))
    q_codec, q_network = load_network(quarter_cfg)
    with tempfile.TemporaryDirectory(prefix="bench-full-daemon-") as tmp:
        singles = {}
        for name in corners:
            net = resolve_network(codec, _one_corner_network(name, corners, Path(tmp)))
            frame = net.corner(name).input_frames[0]
            ecu = dataclasses.replace(full_cfg.ecu, inputs={frame: full_cfg.ecu.inputs[frame]})
            singles[name] = (ecu, net)
    # The quarter car's inputs: the same count of cycles of its own frames (its SIL node).
    q_node = node_for_config(load_sim_config(config_file("sim.yaml")), "bump")
    q_cycles = [q_node.advance(k * PERIOD_S) for k in range(args.cycles)]
    q_laws = make_control_laws(quarter_cfg, q_network)
    secoc = load_secoc(codec, network)
    best: dict[str, float] = {}
    for _ in range(args.repeat):
        # fresh cores each round: the same state sequence every round
        runs = {"four_corner_daemon": _time_core(
            EcuCore(full_cfg.ecu, codec, network, make_control_laws(full_cfg, network), rate_hz=full_cfg.rate_hz,
                    secoc=secoc), cycles)}
        per = 0.0
        for name, (ecu, net) in singles.items():
            law = {name: make_control_laws(full_cfg, net)[name]}
            per += _time_core(EcuCore(ecu, codec, net, law, rate_hz=full_cfg.rate_hz, secoc=secoc), cycles)
        runs["four_one_corner_daemons_sum"] = per
        runs["quarter_car_daemon"] = _time_core(
            EcuCore(quarter_cfg.ecu, q_codec, q_network, q_laws, rate_hz=quarter_cfg.rate_hz), q_cycles)
        for k, v in runs.items():
            best[k] = min(best.get(k, float("inf")), v)
    bus = load_bus_config(config_file("bus_full.yaml"))
    cmd = codec.frame("SAVGS_CMD")
    per_corner_cmd_dlc = per_corner_command_dlc(cmd.dlc, len(corners))

    def us(dlc: int) -> float:
        nominal, data = fd_frame_bits_worst_case(dlc)
        return (nominal / bus.bitrate + data / bus.data_bitrate) * US_PER_S

    report: dict[str, Any] = {
        "cycles": args.cycles, "repeat": args.repeat,
        "ecu_cycle_us": best,
        "ratio_four_daemons_to_one": best["four_one_corner_daemons_sum"] / best["four_corner_daemon"],
        "ratio_four_corner_to_quarter": best["four_corner_daemon"] / best["quarter_car_daemon"],
        "cpu_percent_of_ecu_cycle_at_1khz": {k: v / (PERIOD_S * US_PER_S) * PERCENT for k, v in best.items()},
        "command_frames_wire_us_per_cycle": {"one_for_four": us(cmd.dlc),
                                             "one_per_corner": len(corners) * us(per_corner_cmd_dlc),
                                             "per_corner_dlc": per_corner_cmd_dlc},
    }
    print(json.dumps(report, indent=1))
    return 0


FD_DLCS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
E2E5_BYTES = 3        # CRC-16 + 8-bit counter (profile 5)
SECOC_BYTES = 4       # the reserved authenticator of every command frame (network_full.yaml)


def per_corner_command_dlc(four_dlc: int, n_corners: int) -> int:
    """The FD DLC of one corner's own command frame: E2E and SecOC bytes plus the corner's share
    of the four-corner frame's signal bytes."""
    signal_bytes = (four_dlc - E2E5_BYTES - SECOC_BYTES) / n_corners
    need = E2E5_BYTES + SECOC_BYTES + signal_bytes
    return next(d for d in FD_DLCS if d >= need)


if __name__ == "__main__":
    raise SystemExit(main())
