"""A stand-in sensor side of the full car for the fault tests on a real CAN FD bus: plays every
corner-unit frame of config/network_full.yaml at 1 kHz with constant, plausible values and, inside
a time window, breaks one corner's frame:

* ``silent``: the corner's frame is not sent (its sensor node is dead);
* ``crc``: one payload bit flipped after the E2E profile-5 CRC was computed.

The window is timed from the first command frame in which every corner is ACTIVE, so a daemon slow
to start on a loaded machine still meets the fault in ACTIVE. It runs with the simulator's RT setup
(config/sim.yaml: SCHED_FIFO 70 on CPU 0; a warning where not permitted) and sends payloads encoded
once per alive-counter value, so a loaded machine does not starve the 1 kHz grid. Run as a process (the HIL plan's
simulator command): ``python tests/hil_full_injector.py BUS_YAML MAX_DURATION_S FAULT CORNER START_S END_S``
(START_S/END_S after ACTIVE; the run ends TAIL_S after the window, or at MAX_DURATION_S).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import can
import yaml

from common.rt import RealtimeSetup
from dbc.contract import FULL_NETWORK_PATH, load_contract
from dbc.e2e import next_counter
from savgs.bench.fault_injector import is_active_command
from sim_bridge.node import load_sim_config

PERIOD_S = 1e-3
SPRUNG_ACC_M_S2 = 1.0          # constant input: the controllers answer with non-zero commands
EXO_OFFSET_DEG = 90.0          # the SLs sit at the exogenous command
TAIL_S = 1.0                   # valid traffic after the window: the daemon recovers on record
CRC_BIT_BYTE = 3               # a signal byte (profile 5: CRC in bytes 0-1, counter in byte 2)


def main() -> int:
    bus_yaml, max_duration_s, fault, corner = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
    start_s, end_s = float(sys.argv[5]), float(sys.argv[6])
    cfg = yaml.safe_load(Path(bus_yaml).read_text())
    iface = cfg["interface"]
    codec, network = load_contract(FULL_NETWORK_PATH)
    values: dict[str, dict[str, float]] = {}
    for c in network.corners:
        roles = {"sprung_acc_m_s2": SPRUNG_ACC_M_S2, "unsprung_acc_m_s2": 0.0, "deflection_m": 0.0,
                 "sl_angle_rad": round(math.radians(EXO_OFFSET_DEG), 4), "drive_fault": 0,
                 "sl_speed_rad_s": 0.0, "enabled": 1, "torque_limited": 0, "power_limited": 0,
                 "speed_limited": 0, "over_temp": 0}
        for role, ref in {**c.inputs, **c.drive_status}.items():
            values.setdefault(ref.frame, {})[ref.signal] = roles[role]
    broken = network.corner(corner).input_frames[0]
    counters = dict.fromkeys(values, 0)
    payloads = {name: [codec.encode_data(name, signals, n) for n in range(codec.frame(name).e2e.counter_modulo)]
                for name, signals in values.items()}
    RealtimeSetup(load_sim_config().realtime).apply()
    cmd_frame = network.command_frames[0]
    cmd_id = codec.frame(cmd_frame).frame_id
    mode_signals = [c.command["mode"].signal for c in network.corners]
    active = {v: k for k, v in codec.choices(cmd_frame, mode_signals[0]).items()}["ACTIVE"]
    with can.Bus(interface=iface, fd=cfg.get("fd", False), **cfg[iface]) as bus:
        t0 = time.monotonic()
        t_active = None
        k = 0
        while (now := time.monotonic()) - t0 < max_duration_s:
            while t_active is None and (msg := bus.recv(timeout=0.0)) is not None:
                if is_active_command(msg, codec, cmd_id, mode_signals, active):
                    t_active = now
            since = None if t_active is None else now - t_active
            if since is not None and since >= end_s + TAIL_S:
                break
            in_fault = since is not None and start_s <= since < end_s
            for name in values:
                spec = codec.frame(name)
                data = bytearray(payloads[name][counters[name]])
                counters[name] = next_counter(counters[name], spec.e2e.counter_modulo)
                if name == broken and in_fault:
                    if fault == "silent":
                        continue
                    data[CRC_BIT_BYTE] ^= 0x01
                bus.send(can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False,
                                     is_fd=spec.fd, bitrate_switch=spec.brs))
            k += 1
            delay = t0 + k * PERIOD_S - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
