"""Software in the loop (DESIGN.md §1): the daemon's real cycle code (``EcuCore``) and the
real simulator node (``SimNode``) in one process, over python-can's ``virtual`` bus, on a
virtual clock.

Each control period the node integrates the plant up to t_k and puts the sensor frames of
every sample instant ≤ t_k on the bus; the ECU drains the bus, runs its cycle at t_k and
puts its command (stamped t_k) back; the node applies it from the plant step at t_k. So the
codec, quantisation, E2E and validity logic are all exercised, deterministically and as fast
as the CPU allows, with zero computation or wire delay (those are what HIL adds).
"""

from __future__ import annotations

import contextlib
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import can

from daemon.corner import ControlLaw
from daemon.ecu import EcuCore
from daemon.main import DaemonConfig, ecu_codec
from dbc.codec import Codec
from dbc.contract import resolve_network
from dbc.secoc import load_secoc
from firmware_model.c_law import as_firmware
from firmware_model.step import FirmwareController
from savgs import progress
from sim_bridge.full_car_node import FullCarNode
from sim_bridge.node import SimNode

PROGRESS_STEP_S = 0.5   # simulated seconds between progress updates
SIL_BAR = "{desc}: {percentage:3.0f}% {n:.1f} of {total:.1f} s simulated [{elapsed} wall, {remaining} left]"


@dataclass(frozen=True)
class SilResult:
    metrics: dict[str, Any]
    ecu_summary: dict[str, Any]
    wall_s: float
    cycles: int
    frames_to_ecu: int
    frames_to_sim: int


def _drain(bus: can.BusABC) -> list[can.Message]:
    frames = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        frames.append(msg)
    return frames


def run_sil(node: SimNode | FullCarNode, daemon_cfg: DaemonConfig, codec: Codec,
            law: FirmwareController | Mapping[str, ControlLaw], exo_angle_deg: float,
            listener: can.Listener | None = None,
            sensor_fault: Callable[[can.Message], can.Message | None] | None = None,
            third_node: Callable[[float], Sequence[can.Message]] | None = None,
            on_cycle: Callable[[float, EcuCore, Sequence[can.Message]], None] | None = None) -> SilResult:
    """Run ``node``'s scenario to its end with the ECU cycle in the loop, on the firmware build
    ``daemon_cfg.firmware`` says (c: each Python step's compiled twin and the C codec). ``law``: one law for
    every corner's controller (each corner gets it: one-corner networks), or one per corner name.
    ``listener`` (e.g. a ``can.Logger``: ``savgs record --sil``) is given every frame put on the
    bus, in bus order. ``sensor_fault`` (fault injection) sees every sensor frame before it goes
    on the bus and returns the frame to send (possibly altered) or None to drop it.
    ``third_node(now_s)``: frames another node (a fault injector) puts on the bus each period,
    after the simulator's and before the ECU drains; ``on_cycle(now_s, ecu, out)`` sees each
    ECU cycle's output."""
    network = resolve_network(codec, daemon_cfg.network_path)
    # the daemon YAML's build: python, or the C step (each Python step's compiled twin) and the C codec
    build = daemon_cfg.firmware
    if isinstance(law, Mapping):
        laws = {name: as_firmware(x, build) if isinstance(x, FirmwareController) else x for name, x in law.items()}
    else:
        one = as_firmware(law, build)
        laws = {c.name: one for c in network.corners}
    ecu = EcuCore(daemon_cfg.ecu, ecu_codec(daemon_cfg, codec), network, laws, rate_hz=daemon_cfg.rate_hz,
                  exo_angle_deg=exo_angle_deg, secoc=load_secoc(codec, network))
    channel = f"savgs-sil-{uuid.uuid4().hex}"  # private channel: runs in one process never meet
    options = {"interface": "virtual", "channel": channel, "preserve_timestamps": True,
               "receive_own_messages": False}
    period_s = 1.0 / daemon_cfg.rate_hz
    end_s = node.end_time_s
    to_ecu = to_sim = 0
    progress_every = max(1, round(PROGRESS_STEP_S / period_s))
    with contextlib.ExitStack() as stack:
        sim_bus, ecu_bus = stack.enter_context(can.Bus(**options)), stack.enter_context(can.Bus(**options))
        other_bus = stack.enter_context(can.Bus(**options)) if third_node is not None else None
        shown = stack.enter_context(progress.bar("SIL run", total=round(end_s, 3), bar_format=SIL_BAR))
        t0 = time.perf_counter()
        k = 0
        while (now_s := k * period_s) <= end_s:
            if k % progress_every == 0 and k:
                shown.update(progress_every * period_s)
            for sent in node.advance(now_s, _drain(sim_bus)):
                frame = sent if sensor_fault is None else sensor_fault(sent)
                if frame is None:
                    continue
                sim_bus.send(frame)
                to_ecu += 1
                if listener is not None:
                    listener.on_message_received(frame)
            if other_bus is not None and third_node is not None:
                for frame in third_node(now_s):
                    other_bus.send(frame)
                _drain(other_bus)
            out = ecu.cycle(now_s, _drain(ecu_bus))
            if on_cycle is not None:
                on_cycle(now_s, ecu, out)
            for frame in out:
                ecu_bus.send(frame)
                to_sim += 1
                if listener is not None:
                    listener.on_message_received(frame)
            k += 1
        node.advance(end_s, _drain(sim_bus))
        wall = time.perf_counter() - t0
    return SilResult(node.metrics(), ecu.summary(), wall, k, to_ecu, to_sim)
