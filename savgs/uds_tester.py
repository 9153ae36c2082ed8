"""A diagnostic tester for the daemon's UDS server: udsoncan's ``Client`` over can-isotp on any bus
of config/bus.yaml, and a ReadDataByIdentifier poller (``python -m savgs.uds_tester``).

One job: the tester's side of daemon/diagnostics (ISO 14229-1 over ISO 15765-2), from the same
daemon YAML the ECU reads: the request/response IDs, the DIDs and their exact payload lengths
(daemon/diagnostics/dids.py), and SecurityAccess's key (daemon/diagnostics/security.py).

Poller: ``python -m savgs.uds_tester poll DAEMON_YAML BUS_YAML HZ DURATION_S OUT_JSON`` reads the
ECU state, timing and fault-counter DIDs in one request at ``HZ`` for at most ``DURATION_S`` or
until SIGTERM (absolute deadlines, the first request after the ECU answered a TesterPresent) and
writes the request/response counts and the response times (JSON, atomic); CPUS (e.g. ``0``) pins
the tester. With ``WINDOW_S`` it polls for WINDOW_S, stays silent (connected, no requests) for
WINDOW_S, and so on, and writes the polling windows' CLOCK_MONOTONIC bounds (``windows_ns``), so
that the daemon's per-cycle trace of the same run can be split into both (``savgs bench timing
--uds-windows``, savgs/bench/timing/interleave.py).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.common.DidCodec import DidCodec
from udsoncan.connections import PythonIsoTpConnection

from common.atomic import write_text
from common.units import NS_PER_S
from daemon.diagnostics.config import DiagnosticsConfig
from daemon.diagnostics.dids import FAULT_HEADER, FAULT_INPUT, SHA256_BYTES, STATE_CORNER, STATE_HEADER, TIMING
from daemon.diagnostics.host import CAN_STD_MASK, software_version
from daemon.diagnostics.security import compute_key, read_secret
from daemon.main import load_daemon_config
from dbc.bus import BusConfig, load_bus_config, open_bus
from dbc.contract import load_contract

CONFIG_FILES = 4            # daemon YAML, network YAML, DBC, bus YAML (dids.py)
CAL_BYTES = 2
REQUEST_TIMEOUT_S = 5.0
P2_TIMEOUT_S = 1.0           # generous against the server's 50 ms: the VM stalls (DESIGN §6)
CONNECT_TRIES = 50
UDS_ERRORS = (udsoncan.exceptions.TimeoutException, udsoncan.exceptions.NegativeResponseException,
              udsoncan.exceptions.InvalidResponseException, udsoncan.exceptions.UnexpectedResponseException)


class RawCodec(DidCodec):
    """A DID payload of fixed length, returned as bytes (decoded with daemon/diagnostics/dids.py)."""

    def __init__(self, length: int) -> None:
        self.length = length

    def encode(self, *values: Any) -> bytes:
        (payload,) = values
        return bytes(payload)

    def decode(self, payload: bytes) -> bytes:
        return bytes(payload)

    def __len__(self) -> int:
        return self.length


def did_lengths(diag: DiagnosticsConfig, n_corners: int, n_inputs: int) -> dict[int, int]:
    """Payload length of every DID for a network of ``n_corners`` corners and ``n_inputs`` input frames."""
    d = diag.dids
    return {d.part_number: len(diag.identification.part_number), d.software_version: len(software_version()),
            d.serial_number: len(diag.identification.serial_number), d.controller_sha256: SHA256_BYTES * n_corners,
            d.config_sha256: SHA256_BYTES * CONFIG_FILES,
            d.ecu_state: STATE_HEADER.size + STATE_CORNER.size * n_corners,
            d.timing_p99: TIMING.size, d.fault_counters: FAULT_HEADER.size + FAULT_INPUT.size * n_inputs,
            d.cal_exo_angle: CAL_BYTES, d.cal_safe_after_cycles: CAL_BYTES, d.cal_degraded_recover_cycles: CAL_BYTES,
            d.cal_recover_debounce_cycles: CAL_BYTES, d.cal_init_debounce_cycles: CAL_BYTES}


def client_config(diag: DiagnosticsConfig, n_corners: int, n_inputs: int, secret: bytes | None,
                  p2_timeout_s: float = P2_TIMEOUT_S) -> dict[str, Any]:
    """udsoncan client config: every DID's codec, and the seed/key algorithm when ``secret`` is given."""
    config = dict(udsoncan.configs.default_client_config)
    config["data_identifiers"] = {did: RawCodec(n) for did, n in did_lengths(diag, n_corners, n_inputs).items()}
    config["request_timeout"] = max(REQUEST_TIMEOUT_S, 2 * p2_timeout_s)
    config["p2_timeout"] = p2_timeout_s
    config["use_server_timing"] = False
    if secret is not None:
        key_bytes = diag.security.key_bytes
        config["security_algo"] = lambda level, seed, params: compute_key(secret, bytes(seed), key_bytes)
    return config


@contextlib.contextmanager
def tester(bus: can.BusABC, diag: DiagnosticsConfig, n_corners: int, n_inputs: int, *,
           secret: bytes | None = None, functional: bool = False,
           p2_timeout_s: float = P2_TIMEOUT_S) -> Iterator[Client]:
    """A connected udsoncan ``Client`` on ``bus`` (physical requests, or functional ones). The bus
    is set to pass only the ECU's response ID (in the kernel on SocketCAN): a tester's Python thread
    need not see the control traffic."""
    bus.set_filters([{"can_id": diag.physical_response_id, "can_mask": CAN_STD_MASK}])
    notifier = can.Notifier(bus, [], timeout=0.01)
    txid = diag.functional_request_id if functional else diag.physical_request_id
    stack = isotp.NotifierBasedCanStack(bus, notifier, address=isotp.Address(
        isotp.AddressingMode.Normal_11bits, txid=txid, rxid=diag.physical_response_id), params=dict(diag.isotp))
    conn = PythonIsoTpConnection(stack)
    try:
        with Client(conn, config=client_config(diag, n_corners, n_inputs, secret, p2_timeout_s)) as client:
            yield client
    finally:
        notifier.stop()


def load_tester_setup(daemon_yaml: str | Path) -> tuple[DiagnosticsConfig, int, tuple[str, ...]]:
    """The daemon's diagnostics config, its corner count and its input frames (ECU order)."""
    config = load_daemon_config(daemon_yaml)
    if config.diagnostics is None:
        raise ValueError(f"{daemon_yaml}: no diagnostics section")
    _, network = load_contract(config.network_path)
    return config.diagnostics, len(network.corners), network.input_frames


def poll(daemon_yaml: str | Path, bus_config: BusConfig, hz: float, duration_s: float,
         stop: threading.Event | None = None, window_s: float | None = None) -> dict[str, Any]:
    """Poll the state, timing and fault DIDs at ``hz`` for ``duration_s`` or until ``stop`` is set,
    all the time or (``window_s``) in alternate windows (module docstring); returns the counts."""
    stop = stop or threading.Event()
    diag, n_corners, inputs = load_tester_setup(daemon_yaml)
    d = diag.dids
    poll_dids = [d.ecu_state, d.timing_p99, d.fault_counters]
    times: list[float] = []
    errors = 0
    windows: list[list[int]] = []     # polling windows, [start, end) CLOCK_MONOTONIC ns
    bus = open_bus(bus_config)
    try:
        with tester(bus, diag, n_corners, len(inputs), secret=read_secret(diag.security.key_path)) as client:
            for _ in range(CONNECT_TRIES):          # the daemon may still be starting
                if stop.is_set():
                    break
                try:
                    client.tester_present()
                    break
                except UDS_ERRORS:
                    continue
            period_ns = round(NS_PER_S / hz)
            window_ns = None if window_s is None else round(window_s * NS_PER_S)
            start = time.monotonic_ns()
            end = start + round(duration_s * NS_PER_S)
            polling_since = start
            k = 0
            while (now := time.monotonic_ns()) < end and not stop.is_set():
                m = 0 if window_ns is None else (now - start) // window_ns
                if m % 2:   # a silent window: connected, no requests
                    windows.append([polling_since, start + m * window_ns])
                    polling_since = start + (m + 1) * window_ns
                    stop.wait((min(polling_since, end) - now) / NS_PER_S)
                    k = -(-(polling_since - start) // period_ns)   # the next request on the grid
                    continue
                t0 = time.perf_counter()
                try:
                    client.read_data_by_identifier(poll_dids)
                    times.append(time.perf_counter() - t0)
                except UDS_ERRORS:
                    errors += 1
                k += 1
                delay = start + k * period_ns - time.monotonic_ns()
                if delay > 0:
                    stop.wait(delay / NS_PER_S)
            if window_ns is not None and polling_since < (closed := min(time.monotonic_ns(), end)):
                windows.append([polling_since, closed])
    finally:
        bus.shutdown()
    times.sort()
    return {"poll_hz": hz, "requests": len(times) + errors, "responses": len(times), "errors": errors,
            "response_ms_p50": 1e3 * times[len(times) // 2] if times else None,
            "response_ms_max": 1e3 * times[-1] if times else None,
            **({} if window_s is None else {"window_s": window_s, "windows_ns": windows})}


USAGE = "usage: python -m savgs.uds_tester poll DAEMON_YAML BUS_YAML HZ DURATION_S OUT_JSON [CPUS] [--window-s S]"


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    window_s = None
    if "--window-s" in args:   # poll in alternate windows of this length (module docstring)
        i = args.index("--window-s")
        try:
            window_s = float(args[i + 1])
        except (IndexError, ValueError):
            window_s = math.nan
        del args[i:i + 2]
        if not window_s > 0:
            print(f"{USAGE}\n--window-s must be a number > 0", file=sys.stderr)
            return 2
    if len(args) not in (6, 7) or args[0] != "poll":
        print(USAGE, file=sys.stderr)
        return 2
    _, daemon_yaml, bus_yaml, hz, duration, out = args[:6]
    if len(args) == 7:             # e.g. "0": away from the daemon's CPU, as a separate tester device would be
        os.sched_setaffinity(0, {int(c) for c in args[6].split(",")})
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())      # the HIL orchestrator ends us before the daemon
    result = poll(daemon_yaml, load_bus_config(bus_yaml), float(hz), float(duration), stop, window_s)
    write_text(out, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
