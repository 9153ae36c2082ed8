"""Where the UDS server runs: its own python-can bus and ISO-TP stacks (can-isotp), in a thread or a
forked child process, never on the RT loop.

One job: build the server before the loop starts (identity, DTC memory, persisted calibration,
security secret, shared region: every mistake is a one-line ``ConfigError``), start it, and stop
it after the loop. The loop only calls ``DiagnosticsHandle.tick`` (link.py) at each cycle
boundary.

Transport (ISO 15765-2 normal 11-bit addressing): ``isotp.NotifierBasedCanStack`` receiving
physical requests on ``physical_request_id`` and answering on ``physical_response_id``, and a
second stack receiving functional requests on ``functional_request_id`` (single frames; answered
on the physical response ID, ISO 15765-4). The server's bus only passes those two IDs (kernel
filters on SocketCAN, python-can's filter elsewhere).

Host (``diagnostics.host``): ``process`` forks a child before the loop's RT setup (so it has
none: normal priority, not pinned, not memory-locked) that shares only the region; it has its own
interpreter lock, so the frames it receives and filters never delay the loop, and it is pinned to
the CPUs the loop is not pinned to. ``thread`` runs
it in a thread of the daemon (started before the RT setup, so at normal priority). ``auto`` is
``process`` except on python-can's in-process ``virtual`` bus, which a child process cannot reach.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import multiprocessing
import os
import signal
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import can
import isotp

from common.config import ConfigError
from daemon.diagnostics import calibration
from daemon.diagnostics.config import DiagnosticsConfig, check_ids_free
from daemon.diagnostics.dids import Identity, file_sha256
from daemon.diagnostics.dtc import DtcMemory, dtc_table
from daemon.diagnostics.handoff import CommandWriter, Layout, SharedRegion, SnapshotReader
from daemon.diagnostics.link import LoopLink
from daemon.diagnostics.security import SeedKey, read_secret
from daemon.diagnostics.server import UdsServer
from daemon.ecu import EcuCore
from daemon.state import StateConfig
from daemon.timing import CycleTiming
from dbc.bus import BusConfig, open_bus
from dbc.codec import Codec
from dbc.contract import Network
from firmware_model.step import DEFAULT_ARTIFACTS

PACKAGE = "savgs-hil"
UNKNOWN_VERSION = "0+unknown"
SERVE_POLL_S = 0.01          # request wait per loop of the server (its housekeeping granularity)
STOP_JOIN_S = 3.0
CAN_STD_MASK = 0x7FF
PR_SET_PDEATHSIG = 1         # <linux/prctl.h>: the child gets a signal when its parent dies


def software_version() -> str:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        return UNKNOWN_VERSION


def exo_range_deg(codec: Codec, network: Network) -> tuple[float, float]:
    """DBC range of the exogenous angle command, deg (the tightest over the corners)."""
    lo, hi = -math.inf, math.inf
    for c in network.corners:
        ref = c.command["sl_angle_cmd_rad"]
        r_lo, r_hi = codec.frames[ref.frame].ranges[ref.signal]
        lo, hi = max(lo, math.degrees(r_lo)), min(hi, math.degrees(r_hi))
    return lo, hi


def _isotp_params(config: DiagnosticsConfig, source: str) -> dict[str, Any]:
    params = dict(config.isotp)
    probe = isotp.TransportLayerLogic.Params()
    try:
        for key, value in params.items():
            if not hasattr(probe, key):
                raise ValueError(f"unknown ISO-TP parameter {key!r}")
            probe.set(key, value, validate=False)
        probe.validate()
    except ValueError as exc:
        raise ConfigError(source, "diagnostics.isotp", str(exc)) from None
    return params


@dataclass(frozen=True)
class Transport:
    """What the serving side needs to reach the bus."""

    bus_config: BusConfig
    request_id: int
    response_id: int
    functional_id: int
    params: Mapping[str, Any]


def serve(server: UdsServer, transport: Transport, stop: threading.Event | Any) -> None:
    """Answer requests until ``stop`` is set (module docstring)."""
    bus = open_bus(transport.bus_config)
    bus.set_filters([{"can_id": transport.request_id, "can_mask": CAN_STD_MASK},
                     {"can_id": transport.functional_id, "can_mask": CAN_STD_MASK}])
    notifier = can.Notifier(bus, [], timeout=SERVE_POLL_S)
    mode = isotp.AddressingMode.Normal_11bits
    params = dict(transport.params)
    phys = isotp.NotifierBasedCanStack(bus, notifier, address=isotp.Address(
        mode, txid=transport.response_id, rxid=transport.request_id), params=params)
    func = isotp.NotifierBasedCanStack(bus, notifier, address=isotp.Address(
        mode, txid=transport.response_id, rxid=transport.functional_id), params=params)
    server.pending = phys.send
    phys.start()
    func.start()
    try:
        while not stop.is_set():
            request = phys.recv(block=True, timeout=SERVE_POLL_S)
            if request is not None:
                response = server.handle(bytes(request))
                if response is not None:
                    phys.send(response)
            request = func.recv()
            if request is not None:
                response = server.handle(bytes(request), functional=True)
                if response is not None:
                    phys.send(response)
            server.poll()
    finally:
        func.stop()
        phys.stop()
        notifier.stop()
        bus.shutdown()


def other_cpus(loop_cpus: tuple[int, ...]) -> set[int]:
    """The CPUs this process may use that the loop is not pinned to (all of them if none is left)."""
    allowed = os.sched_getaffinity(0)
    rest = allowed - set(loop_cpus)
    return rest or allowed


def _child(server: UdsServer, transport: Transport, stop: Any, cpus: set[int]) -> None:
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, cpus)                       # off the loop's CPU
    signal.signal(signal.SIGINT, signal.SIG_IGN)              # the daemon stops us on its own stop
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    serve(server, transport, stop)


class DiagnosticsHandle:
    """The running server as the daemon sees it."""

    def __init__(self, link: LoopLink, mode: str, runner: threading.Thread | multiprocessing.Process,
                 stop: Any, startup_lines: list[str]) -> None:
        self.link = link
        self.tick = link.tick
        self.mode = mode
        self._runner = runner
        self._stop = stop
        self.startup_lines = startup_lines

    def stop(self) -> None:
        self._stop.set()
        self._runner.join(STOP_JOIN_S)
        if isinstance(self._runner, multiprocessing.Process) and self._runner.is_alive():
            self._runner.kill()
            self._runner.join(STOP_JOIN_S)

    def summary(self) -> dict[str, Any]:
        cal = self.link.on_calibration
        return {"host": self.mode, "publishes": self.link.publishes, "commands_applied": self.link.applied_commands,
                "tick_faults": self.link.faults, "calibration": None if cal is None else vars(cal)}


def start_diagnostics(config: DiagnosticsConfig, *, core: EcuCore, timing: CycleTiming, codec: Codec,
                      network: Network, bus_config: BusConfig, state_config: StateConfig,
                      files: Mapping[str, str | Path | None], artifacts: Mapping[str, str | None],
                      source: str, loop_cpus: tuple[int, ...] = ()) -> DiagnosticsHandle:
    """Build and start the server; apply the persisted calibration to ``core`` first. A child
    process is pinned to the CPUs the loop (``loop_cpus``, realtime.cpu_affinity) does not use."""
    used = {spec.frame_id: name for name, spec in codec.frames.items()}
    check_ids_free(config, used, source)
    params = _isotp_params(config, source)
    exo_range = exo_range_deg(codec, network)
    lines: list[str] = []
    cal = calibration.load(config.store.calibration, config.calibration, exo_range)
    if cal is None:
        cal = calibration.from_ecu(math.degrees(core.exo_angle_rad), state_config)
    else:
        calibration.apply(core, cal)
        lines.append(f"diagnostics: calibration from {config.store.calibration}: {vars(cal)}")
    identity = Identity(config.identification.part_number, software_version(), config.identification.serial_number,
                        tuple(c.name for c in network.corners),
                        tuple(file_sha256(artifacts.get(c.name) or DEFAULT_ARTIFACTS.get(c.axle))
                              for c in network.corners),
                        tuple(file_sha256(files.get(k)) for k in ("daemon", "network", "dbc", "bus")))
    inputs = tuple(s.name for s in core.validity.inputs)
    memory = DtcMemory(dtc_table(network, inputs, config.dtc_base), config.store.dtc_memory)
    seed_key = SeedKey(config.security, read_secret(config.security.key_path))
    region = SharedRegion(Layout(len(network.corners), len(inputs)))
    link = LoopLink(region, core, timing, config.publish_period_cycles)
    server = UdsServer(config, identity, memory, seed_key, cal, exo_range, SnapshotReader(region),
                       CommandWriter(region))
    transport = Transport(bus_config, config.physical_request_id, config.physical_response_id,
                          config.functional_request_id, params)
    mode = config.host
    if mode == "auto":
        mode = "thread" if bus_config.interface == "virtual" else "process"
    if mode == "process" and bus_config.interface == "virtual":
        raise ConfigError(source, "diagnostics.host", "process cannot reach the in-process virtual bus: use thread "
                          "or auto")
    runner: threading.Thread | multiprocessing.Process
    if mode == "process":
        ctx = multiprocessing.get_context("fork")
        stop = ctx.Event()
        runner = ctx.Process(target=_child, args=(server, transport, stop, other_cpus(loop_cpus)), name="savgs-uds",
                             daemon=True)
    else:
        stop = threading.Event()
        runner = threading.Thread(target=serve, args=(server, transport, stop), name="savgs-uds", daemon=True)
    runner.start()
    lines.append(f"diagnostics: UDS server ({mode}) on 0x{config.physical_request_id:03X}/"
                 f"0x{config.physical_response_id:03X}, functional 0x{config.functional_request_id:03X}")
    return DiagnosticsHandle(link, mode, runner, stop, lines)
