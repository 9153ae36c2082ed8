"""A stand-in sensor side that breaks one thing on purpose: the fault process of ``savgs bench
faults`` and of the HIL fault tests on a real bus.

One job: play the quarter car's input frames of the wire contract (``dbc.contract``: BODY_ACC,
WHEEL_NODE, ACT_DRIVE) at their cycle time, on the simulator's sensor grid (a slot it missed is
skipped, never sent late in a burst), with constant, plausible values and, inside a time
window, inject one fault (with the simulator's RT setup, config/sim.yaml ``realtime``). The
window is timed from the first ACTIVE command it hears, so a daemon slow to start on a loaded
machine still meets the fault in ACTIVE. Faulty frames carry a
*marker* in their values (``MARKERS``), so that whoever reads the daemon's consumption log can
tell whether a faulty value ever reached the control law.

Faults (``FAULTS``): ``none``; ``silence`` (no input frame at all); ``crc`` (a payload bit of
BODY_ACC flipped after the CRC); ``counter_frozen`` (each faulty frame repeats the last good
counter); ``counter_jump`` (+3 per frame); ``dlc`` (BODY_ACC one byte long); ``range`` (BODY_ACC raw
code beyond the DBC range, valid CRC); ``masquerade_<N>x`` (a second BODY_ACC sender with a valid
CRC and its own counter, N frames per period between the real node's); ``spoof_cmd`` (a second
SAVGS_CMD sender, one per period, valid CRC, own counter, ACTIVE at the speed limit);
``angle_travel`` (encoder angle 0 rad: inside the DBC range, outside the SL's travel);
``angle_rate`` (encoder square wave ±``ANGLE_STEP_RAD`` around nominal, within the travel: faster
than the link can move); ``drive_disabled`` (DriveEnabled 0); ``drive_overtemp`` (OverTemp 1);
``unknown_flood`` (``FLOOD_PER_PERIOD`` frames of an ID outside the contract per period beside the
normal traffic).

Run as a process: ``python -m savgs.bench.fault_injector BUS_YAML MAX_DURATION_S FAULT START_S
END_S [REPORT_JSON [SPRUNG_ACC_M_S2]]`` (START_S/END_S after ACTIVE; the run ends ``TAIL_S``
after the window, or at MAX_DURATION_S). REPORT_JSON gets the wall-clock (``time.time()``) times
of the window and of the first and last faulty frame, written atomically.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import yaml

from common.atomic import write_text
from common.clock import grid_deadline_ns, realtime_offset_ns, sleep_until_monotonic
from common.rt import RealtimeSetup
from common.units import NS_PER_S
from dbc.codec import Codec, load_codec
from dbc.e2e import next_counter
from savgs.paths import DEFAULT_SIM_CONFIG
from sim_bridge.node import load_sim_config

PERIOD_S = 1e-3                # the input frames' GenMsgCycleTime in dbc/savgs.dbc
DEFAULT_SPRUNG_ACC_M_S2 = 1.0  # constant input: the controller answers with a non-zero command
EXO_OFFSET_DEG = 90.0          # the SL sits at the exogenous command
OUT_OF_RANGE_RAW = 0x7FFF      # 65.5 m/s² at 0.002 m/s² per bit, beyond the DBC's ±50
TAIL_S = 1.0                   # valid traffic after the window: the daemon recovers on record
COUNTER_JUMP = 3               # counter_jump: each faulty frame's counter 3 ahead of the last
ATTACK_ACC_M_S2 = 37.5         # the marker a faulty BODY_ACC frame carries (nominal: 0..1 m/s²)
ATTACK_SPEED_RAD_S = 14.0      # a spoofed command's speed (the clamp is 14.346 rad/s)
ANGLE_STEP_RAD = 0.5           # angle_rate: ±0.5 rad between two 1 ms frames (500 rad/s)
ANGLE_MARK_RAD = 1e-4          # drive flag faults: the angle one code off nominal marks the frame
FLOOD_ID = 0x555               # not in the DBC
FLOOD_PER_PERIOD = 4           # 4 x 135 bits per ms: what a 1 Mbit/s bus has left beside the contract (47 %)
UNKNOWN_FLOOD_DLC = 8
BODY, WHEEL, DRIVE, CMD = "BODY_ACC", "WHEEL_NODE", "ACT_DRIVE", "SAVGS_CMD"
FAULTS = ("none", "silence", "crc", "counter_frozen", "counter_jump", "dlc", "range", "masquerade_1x",
          "masquerade_3x", "masquerade_10x", "spoof_cmd", "angle_travel", "angle_rate", "drive_disabled",
          "drive_overtemp", "unknown_flood")
NOMINAL_ANGLE_RAD = round(math.radians(EXO_OFFSET_DEG), 4)
# frame -> signal whose value marks a faulty frame, and the marker test
MARKERS = {
    BODY: ("SprungAccZ_mps2", lambda v: abs(v - ATTACK_ACC_M_S2) < 0.01 or abs(v) > 50.0),
    DRIVE: ("SlAngle_rad", lambda v: abs(v - NOMINAL_ANGLE_RAD) > ANGLE_MARK_RAD / 2),
}


def nominal_values(sprung_acc_m_s2: float) -> dict[str, dict[str, float]]:
    return {
        BODY: {"SprungAccZ_mps2": sprung_acc_m_s2},
        WHEEL: {"UnsprungAccZ_mps2": 0.0, "SuspDeflection_m": 0.0},
        DRIVE: {"SlAngle_rad": NOMINAL_ANGLE_RAD, "SlSpeed_radps": 0.0, "DriveEnabled": 1, "TorqueLimited": 0,
                "PowerLimited": 0, "SpeedLimited": 0, "OverTemp": 0, "DriveFault": 0},
    }


def is_active_command(msg: can.Message, codec: Codec, cmd_id: int, mode_signals: list[str], active: int) -> bool:
    """Whether ``msg`` is a usable command frame with every corner's mode ACTIVE (the fault window
    is timed from the first one)."""
    if msg.arbitration_id != cmd_id:
        return False
    decoded = codec.decode(msg)
    return decoded.usable and all(int(decoded.signals[m]) == active for m in mode_signals)


def paced_fault_run(bus_yaml: str | Path, max_duration_s: float, start_s: float, end_s: float,
                    is_active: Callable[[can.Message], bool],
                    period: Callable[[bool, float], tuple[list[can.Message], int]],
                    tail_s: float = TAIL_S) -> dict[str, Any]:
    """The injectors' loop: on the bus of ``bus_yaml``, every ``PERIOD_S`` on the simulator's sensor
    grid send ``period(in_fault, due_s)``'s frames (the second value: how many are faulty; ``due_s``: the
    period's slot on the bus clock, ``time.time()``, so freshness follows the grid and not a late
    send), the fault window ``start_s``..``end_s`` after the first frame ``is_active`` accepts; stop
    ``tail_s`` after the window or at ``max_duration_s``. Returns the report: wall-clock
    (``time.time()``) times of ACTIVE, the window and the first and last faulty frame, and the
    slots skipped because the injector itself ran late (``skipped_slots``)."""
    cfg = yaml.safe_load(Path(bus_yaml).read_text())
    iface = cfg["interface"]
    report: dict[str, Any] = {"active_s": None, "window_start_s": None, "window_end_s": None,
                              "first_faulty_s": None, "last_faulty_s": None, "skipped_slots": 0}
    with can.Bus(interface=iface, fd=cfg.get("fd", False), **cfg[iface]) as bus:
        # the sensors' grid of the simulator (config/sim.yaml align_to_grid): slots at multiples of the
        # period on CLOCK_REALTIME, where the daemon's input wait expects them (daemon.yaml phase_us)
        offset_ns = realtime_offset_ns()
        t0_ns = grid_deadline_ns(time.monotonic_ns(), offset_ns, round(PERIOD_S * NS_PER_S), 0)
        t0, wall0_s = t0_ns / NS_PER_S, (t0_ns + offset_ns) / NS_PER_S
        sleep_until_monotonic(t0)
        t_active = None
        k = 0
        while (now := time.monotonic()) - t0 < max_duration_s:
            while t_active is None and (msg := bus.recv(timeout=0.0)) is not None:
                if is_active(msg):
                    t_active = now
                    report["active_s"] = time.time()
            since = None if t_active is None else now - t_active
            if since is not None and since >= end_s + tail_s:
                break
            in_fault = since is not None and start_s <= since < end_s
            if in_fault and report["window_start_s"] is None:
                report["window_start_s"] = time.time()
            if not in_fault and report["window_start_s"] is not None and report["window_end_s"] is None:
                report["window_end_s"] = time.time()
            frames, bad = period(in_fault, wall0_s + k * PERIOD_S)
            for msg in frames:
                bus.send(msg)
            if bad:
                sent_s = time.time()
                report["last_faulty_s"] = sent_s
                if report["first_faulty_s"] is None:
                    report["first_faulty_s"] = sent_s
            k += 1
            # a slot already past is skipped, not sent late: a sensor node whose task ran late sends
            # its current sample, never a burst of old ones (which the ECU's rate check would reject)
            missed = int((time.monotonic() - t0) / PERIOD_S) - k
            if missed > 0:
                k += missed
                report["skipped_slots"] += missed
            delay = t0 + k * PERIOD_S - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return report


def masquerade_rate(fault: str) -> int:
    """Frames per period of the second BODY_ACC sender of ``masquerade_<N>x`` (0 otherwise)."""
    if fault.startswith("masquerade_") and fault.endswith("x"):
        return int(fault[len("masquerade_"):-1])
    return 0


class Injector:
    """The frames of one period, with the fault applied while ``in_fault`` (module docstring)."""

    def __init__(self, codec: Codec, fault: str, sprung_acc_m_s2: float) -> None:
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r} (faults: {', '.join(FAULTS)})")
        self.codec = codec
        self.fault = fault
        self.values = nominal_values(sprung_acc_m_s2)
        self.counters = dict.fromkeys(self.values, 0)
        self.attacker_counter = 7        # the second sender's own sequence
        self.k = 0

    def _frame(self, name: str, data: bytes | bytearray) -> can.Message:
        return can.Message(arbitration_id=self.codec.frame(name).frame_id, data=bytes(data), is_extended_id=False)

    def period(self, in_fault: bool) -> tuple[list[can.Message], int]:
        """This period's frames in sending order, and how many of them are faulty."""
        fault, codec = self.fault, self.codec
        self.k += 1
        out: list[can.Message] = []
        bad = 0
        if in_fault and fault == "silence":
            return out, 0
        for name, signals in self.values.items():
            sig = dict(signals)
            body_fault = in_fault and name == BODY and fault in ("crc", "counter_frozen", "counter_jump", "dlc",
                                                                 "range")
            drive_fault = in_fault and name == DRIVE and fault in ("angle_travel", "angle_rate", "drive_disabled",
                                                                   "drive_overtemp")
            if body_fault and fault != "range":
                sig["SprungAccZ_mps2"] = ATTACK_ACC_M_S2
            if drive_fault:
                if fault == "angle_travel":
                    sig["SlAngle_rad"] = 0.0
                elif fault == "angle_rate":
                    sig["SlAngle_rad"] = NOMINAL_ANGLE_RAD + (ANGLE_STEP_RAD if self.k % 2 else -ANGLE_STEP_RAD)
                else:
                    sig["SlAngle_rad"] = NOMINAL_ANGLE_RAD + ANGLE_MARK_RAD
                    sig["DriveEnabled" if fault == "drive_disabled" else "OverTemp"] = (
                        0 if fault == "drive_disabled" else 1)
            if body_fault and fault == "counter_jump":   # the faulty frame itself is out of sequence
                self.counters[name] = (self.counters[name] + COUNTER_JUMP - 1) % 16
            counter = self.counters[name]
            if body_fault and fault == "counter_frozen":  # the faulty frame repeats the last good one's counter
                counter = (counter - 1) % 16
            data = bytearray(codec.encode_data(name, sig, counter))
            if body_fault:
                if fault == "crc":
                    data[2] ^= 0x01
                elif fault == "dlc":
                    data += b"\x00"
                elif fault == "range":
                    data[2:4] = OUT_OF_RANGE_RAW.to_bytes(2, "little")
                    data = bytearray(codec.frame(name).e2e.protect(bytes(data),
                                                                   codec.frame(name).data_ids[counter]))
            if not (body_fault and fault == "counter_frozen"):
                self.counters[name] = next_counter(self.counters[name])
            out.append(self._frame(name, data))
            bad += body_fault or drive_fault
        if in_fault:
            n = masquerade_rate(fault)
            for _ in range(n):
                data = codec.encode_data(BODY, {"SprungAccZ_mps2": ATTACK_ACC_M_S2}, self.attacker_counter)
                self.attacker_counter = next_counter(self.attacker_counter)
                out.insert(1, self._frame(BODY, data))
                bad += 1
            if fault == "spoof_cmd":
                data = codec.encode_data(CMD, {"Mode": 1, "SlSpeedCmd_radps": ATTACK_SPEED_RAD_S,
                                               "SlAngleCmd_rad": 2.0}, self.attacker_counter)
                self.attacker_counter = next_counter(self.attacker_counter)
                out.append(self._frame(CMD, data))
                bad += 1
            if fault == "unknown_flood":
                out.extend(can.Message(arbitration_id=FLOOD_ID, data=bytes(UNKNOWN_FLOOD_DLC), is_extended_id=False)
                           for _ in range(FLOOD_PER_PERIOD))
                bad += FLOOD_PER_PERIOD
        return out, bad


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    bus_yaml, max_duration_s, fault, start_s, end_s = args[0], float(args[1]), args[2], float(args[3]), float(args[4])
    report_path = Path(args[5]) if len(args) > 5 and args[5] else None
    sprung = float(args[6]) if len(args) > 6 else DEFAULT_SPRUNG_ACC_M_S2
    codec = load_codec()
    rt = RealtimeSetup(load_sim_config(DEFAULT_SIM_CONFIG).realtime)   # as the simulator it stands in for
    for warning in rt.apply().warnings:
        print(f"fault injector: {warning}", file=sys.stderr)
    injector = Injector(codec, fault, sprung)
    cmd_id = codec.frame(CMD).frame_id
    active = {v: k for k, v in codec.choices(CMD, "Mode").items()}["ACTIVE"]
    report = paced_fault_run(bus_yaml, max_duration_s, start_s, end_s,
                             lambda msg: is_active_command(msg, codec, cmd_id, ["Mode"], active),
                             lambda in_fault, _due_s: injector.period(in_fault))   # classic CAN: no SecOC
    if report_path is not None:
        write_text(report_path, json.dumps(report) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
