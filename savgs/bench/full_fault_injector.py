"""The full car's stand-in sensor side that breaks one corner on purpose: the fault process of the
full-car cases of ``savgs bench faults`` and of the full-car HIL fault tests on a real CAN FD bus.

One job: play every corner-unit frame of config/network_full.yaml at 1 kHz with constant, plausible
values and, inside a time window, break one corner's frame:

* ``silent``: the corner's frame is not sent (its sensor node is dead);
* ``crc``: one payload bit flipped after the E2E profile-5 CRC was computed;
* ``mac``: one bit of the SecOC MAC flipped, the CRC computed again (a forger without the key);
* ``replay``: the frame sent 256 frames earlier instead of the new one: its CRC, its MAC for its
  own freshness and its alive counter (8 bits: the same 256 frames later) are all valid, so only
  SecOC's freshness can tell (``dbc.secoc``).

Frames are sent on the simulator's sensor grid (``savgs.bench.fault_injector.paced_fault_run``) and
authenticated with the network's key (config/network_full.yaml ``secoc``), their freshness counted on
the period's slot on ``time.time()``, the clock the bus stamps frames with (as a sensor node stamps
its sample). Counted at the send instead, each frame of a catch-up burst would take the next value
after the last, and the lead would stay until every frame fell outside the acceptance window. The
fault window is timed from the first command frame in which every corner is ACTIVE, so a daemon slow
to start on a loaded machine still meets the fault in ACTIVE. It runs with the simulator's RT setup
(config/sim.yaml: SCHED_FIFO 70 on CPU 0; a warning where not permitted) and encodes payloads once
per alive-counter value, so a loaded machine does not starve the 1 kHz grid.

Run as a process (the HIL plan's simulator command): ``python -m savgs.bench.full_fault_injector
BUS_YAML MAX_DURATION_S FAULT CORNER START_S END_S [REPORT_JSON]`` (START_S/END_S after ACTIVE; the
run ends ``TAIL_S`` after the window, or at MAX_DURATION_S). REPORT_JSON gets, as the quarter car's
injector's (``savgs.bench.fault_injector``), the wall-clock times of ACTIVE, of the window and of the
first and last faulty frame, and the faulty frames themselves (``faulty_frames``: ID and hex data),
written atomically.
"""

from __future__ import annotations

import json
import math
import sys
from collections import deque
from pathlib import Path

import can

from common.atomic import write_text
from common.rt import RealtimeSetup
from dbc.contract import FULL_NETWORK_PATH, load_contract
from dbc.e2e import next_counter
from dbc.secoc import FV_BYTES, load_secoc
from savgs.bench.fault_injector import is_active_command, paced_fault_run
from sim_bridge.node import load_sim_config

SPRUNG_ACC_M_S2 = 1.0          # constant input: the controllers answer with non-zero commands
EXO_OFFSET_DEG = 90.0          # the SLs sit at the exogenous command
CRC_BIT_BYTE = 3               # a signal byte (profile 5: CRC in bytes 0-1, counter in byte 2)
REPLAY_BACK_FRAMES = 256       # the 8-bit alive counter repeats after 256 frames
FAULTS = ("silent", "crc", "mac", "replay")
# valid traffic after the window: four corners back to ACTIVE need 100 clean cycles each, which a
# loaded 2-core VM (the daemon skipping cycles, its inputs timing out now and then) took over 1 s for
TAIL_S = 3.0


def main() -> int:
    bus_yaml, max_duration_s, fault, corner = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4]
    start_s, end_s = float(sys.argv[5]), float(sys.argv[6])
    report_path = Path(sys.argv[7]) if len(sys.argv) > 7 and sys.argv[7] else None
    if fault not in FAULTS:
        print(f"full_fault_injector: unknown fault {fault!r} (faults: {', '.join(FAULTS)})", file=sys.stderr)
        return 2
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
    secoc = load_secoc(codec, network)
    if secoc is None and fault in ("mac", "replay"):
        print(f"full_fault_injector: fault {fault} needs the network's secoc section", file=sys.stderr)
        return 2
    auth = secoc.sender() if secoc is not None else None
    sent: dict[str, deque[bytes]] = {name: deque(maxlen=REPLAY_BACK_FRAMES + 1) for name in values}
    faulty_frames: list[list[int | str]] = []
    RealtimeSetup(load_sim_config().realtime).apply()
    cmd_frame = network.command_frames[0]
    cmd_id = codec.frame(cmd_frame).frame_id
    mode_signals = [c.command["mode"].signal for c in network.corners]
    active = {v: k for k, v in codec.choices(cmd_frame, mode_signals[0]).items()}["ACTIVE"]

    def period(in_fault: bool, due_s: float) -> tuple[list[can.Message], int]:
        out, bad = [], 0
        for name in values:
            spec = codec.frame(name)
            data = payloads[name][counters[name]]
            counters[name] = next_counter(counters[name], spec.e2e.counter_modulo)
            if auth is not None:
                data = auth.protect(spec.frame_id, data, due_s)
            sent[name].append(data)
            if name == broken and in_fault:
                bad += 1
                if fault == "silent":
                    continue
                if fault == "replay":
                    data = sent[name][0]
                else:
                    forged = bytearray(data)
                    if fault == "mac":   # a MAC bit, then a valid CRC over the forgery
                        assert spec.secoc_reserved is not None
                        forged[spec.secoc_reserved[0] + FV_BYTES] ^= 0x01
                        data = spec.e2e.protect(bytes(forged), spec.data_ids[0])
                    else:
                        forged[CRC_BIT_BYTE] ^= 0x01
                        data = bytes(forged)
                faulty_frames.append([spec.frame_id, data.hex()])
            out.append(can.Message(arbitration_id=spec.frame_id, data=data, is_extended_id=False, is_fd=spec.fd,
                                   bitrate_switch=spec.brs))
        return out, bad

    report = paced_fault_run(bus_yaml, max_duration_s, start_s, end_s,
                             lambda msg: is_active_command(msg, codec, cmd_id, mode_signals, active), period,
                             TAIL_S)
    if report_path is not None:
        write_text(report_path, json.dumps({**report, "faulty_frames": faulty_frames}) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
