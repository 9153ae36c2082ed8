"""The UDS acceptance scenario against a running daemon, with udsoncan + can-isotp as the tester.

Used by tests/test_uds*.py on each bus: in-process on python-can's virtual bus (the daemon in a
thread), and as a program (``python tests/uds_scenario.py BUS_YAML DAEMON_YAML WORKDIR OUT_JSON
[--setup-lo]``) inside a lo-only network namespace (udp_multicast) or inside uml-vcan (vcan0),
where the daemon is a ``savgs daemon`` process. A sensor node thread plays BODY_ACC, WHEEL_NODE
and ACT_DRIVE at 200 Hz, or at the daemon's DBC cycle time where that is slower (the ECU's rate
check, ``dbc.e2e.FrameRateCheck``, makes a faster sender a fault: the 100 Hz contract of
uml-vcan), with plausible values and can hold BODY_ACC back (a sensor timeout);
an observer records the SlAngleCmd the ECU sends. Steps:

1. wait for ACTIVE (ecu_state DID); read every DID; TesterPresent and ReadDataByIdentifier
   sent functionally;
2. BODY_ACC silent for ``GAP_S``: wait for SAFE and back to ACTIVE; read DTCs by status mask;
3. calibration: write in the default session (0x7F), in the extended session without security
   (0x33), wrong key (0x35), with the key (accepted; read back; on the wire), an out-of-range
   angle and R >= N (0x31), a wrong length (0x13);
4. restart the daemon: the calibration is back (DID and wire), the DTCs are still stored;
   clear them; read again.

Everything observed goes into one dict (the tests assert on it); nothing is asserted here.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import udsoncan
from udsoncan import services

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from daemon.diagnostics import dids  # noqa: E402
from daemon.diagnostics.host import CAN_STD_MASK  # noqa: E402
from daemon.diagnostics.security import read_secret  # noqa: E402
from daemon.main import load_daemon_config  # noqa: E402
from dbc.bus import load_bus_config, open_bus  # noqa: E402
from dbc.codec import load_codec  # noqa: E402
from dbc.contract import load_contract  # noqa: E402
from dbc.e2e import next_counter  # noqa: E402
from savgs.uds_tester import UDS_ERRORS, load_tester_setup, tester  # noqa: E402

PERIOD_S = 5e-3             # the test config's inputs time out after 100 ms: 200 Hz keeps them valid at 1/5 the load
GAP_S = 1.5                  # BODY_ACC silent this long: timeout (0.3 s in the test config), DEGRADED, SAFE
WAIT_S = 120.0               # for a state (a loaded VM, a daemon starting on uml-vcan's one vCPU)
CAL_EXO_DEG = 100.0          # a calibration inside 20..160 deg
OUT_OF_RANGE_EXO_DEG = 170.0
ACTIVE, SAFE = 1, 3
UNKNOWN_DID = 0xFDEE
P2_TIMEOUT_S = 10.0          # uml-vcan's one vCPU runs daemon, server, node and tester: answers take seconds
EXTENDED = services.DiagnosticSessionControl.Session.extendedDiagnosticSession
DEFAULT = services.DiagnosticSessionControl.Session.defaultSession
SL_ANGLE_RAD = round(math.radians(90.0), 4)


class SensorNode(threading.Thread):
    """Plays the three input frames every ``period_s``; ``hold`` names frames not to send."""

    def __init__(self, bus: can.BusABC, period_s: float) -> None:
        super().__init__(daemon=True)
        self.bus, self.codec, self.period_s = bus, load_codec(), period_s
        self.hold: set[str] = set()
        self.stop = threading.Event()
        self.values = {"BODY_ACC": {"SprungAccZ_mps2": 0.5},
                       "WHEEL_NODE": {"UnsprungAccZ_mps2": -1.0, "SuspDeflection_m": 0.01},
                       "ACT_DRIVE": {"SlAngle_rad": SL_ANGLE_RAD, "SlSpeed_radps": 0.0, "DriveEnabled": 1,
                                     "TorqueLimited": 0, "PowerLimited": 0, "SpeedLimited": 0, "OverTemp": 0,
                                     "DriveFault": 0}}

    def run(self) -> None:
        counters = dict.fromkeys(self.values, 0)
        ids = {name: self.codec.frame(name).frame_id for name in self.values}
        t0, k = time.monotonic(), 0
        while not self.stop.is_set():
            for name, signals in self.values.items():
                if name in self.hold:
                    continue
                data = self.codec.encode_data(name, signals, counters[name])
                counters[name] = next_counter(counters[name])
                with contextlib.suppress(can.CanError):
                    self.bus.send(can.Message(arbitration_id=ids[name], data=data, is_extended_id=False))
            k += 1
            delay = t0 + k * self.period_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:     # a stall: do not burst to catch up
                t0, k = time.monotonic(), 0


class AngleObserver(can.Listener):
    """The last SlAngleCmd_rad of a valid SAVGS_CMD."""

    def __init__(self) -> None:
        self.codec = load_codec()
        self.cmd_id = self.codec.frame("SAVGS_CMD").frame_id
        self.angle_rad = math.nan

    def on_message_received(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.cmd_id:
            d = self.codec.decode(msg)
            if d.usable:
                self.angle_rad = d.signals["SlAngleCmd_rad"]


def _nrc(call: Callable[[], Any]) -> int | None:
    try:
        call()
    except udsoncan.exceptions.NegativeResponseException as exc:
        return exc.response.code
    return None


def _wait(pred: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            if pred():
                return True
        except UDS_ERRORS:
            pass
        time.sleep(0.02)
    return False


def run_scenario(bus_yaml: str | Path, daemon_yaml: str | Path, start_daemon: Callable[[], Any],
                 stop_daemon: Callable[[Any], Any]) -> dict[str, Any]:
    """The steps of the module docstring; ``start_daemon()`` returns a handle ``stop_daemon`` ends."""
    diag, n_corners, inputs = load_tester_setup(daemon_yaml)
    d = diag.dids
    secret = read_secret(diag.security.key_path)
    bus_config = load_bus_config(bus_yaml)
    out: dict[str, Any] = {"inputs": list(inputs)}
    node_bus, tester_bus, func_bus, obs_bus = (open_bus(bus_config) for _ in range(4))
    contract_codec, _ = load_contract(load_daemon_config(daemon_yaml).network_path)
    node = SensorNode(node_bus, max(PERIOD_S, *(contract_codec.frame(name).cycle_time_s or 0.0 for name in inputs)))
    observer = AngleObserver()
    for b in (node_bus, obs_bus):          # the node only sends; the observer reads the commands
        b.set_filters([{"can_id": observer.cmd_id, "can_mask": CAN_STD_MASK}])
    obs_notifier = can.Notifier(obs_bus, [observer], timeout=0.01)
    daemon = start_daemon()
    client: Any = None

    def state() -> int:
        payload = client.read_data_by_identifier_first(d.ecu_state)
        return next(iter(dids.decode_ecu_state(payload)["corners"].values()))["state"]

    try:
        # one tester at a time listens on the response ID: the functional one first
        with tester(func_bus, diag, n_corners, len(inputs), functional=True, p2_timeout_s=P2_TIMEOUT_S) as fclient:
            t0 = time.monotonic()
            out["functional_tester_present"] = _wait(lambda: fclient.tester_present().positive)
            out["server_up_s"] = time.monotonic() - t0
            node.start()                     # after the daemon is up: one vCPU in uml-vcan
            # a single-frame response (a multi-frame one needs the tester's flow control on the physical
            # request ID, ISO 15765-4; can-isotp's functional tester sends it on the functional one)
            out["functional_exo_deg"] = dids.decode_exo_angle(fclient.read_data_by_identifier_first(d.cal_exo_angle))
        with tester(tester_bus, diag, n_corners, len(inputs), secret=secret, p2_timeout_s=P2_TIMEOUT_S) as client:

            out["active_at_start"] = _wait(lambda: state() == ACTIVE)
            read = client.read_data_by_identifier([d.part_number, d.software_version, d.serial_number,
                                                   d.controller_sha256, d.config_sha256])
            v = read.service_data.values
            out["part_number"] = v[d.part_number].decode()
            out["software_version"] = v[d.software_version].decode()
            out["serial_number"] = v[d.serial_number].decode()
            out["controller_sha256"] = v[d.controller_sha256].hex()
            out["config_sha256"] = v[d.config_sha256].hex()
            out["ecu_state"] = dids.decode_ecu_state(client.read_data_by_identifier_first(d.ecu_state))
            out["timing"] = dids.decode_timing_p99(client.read_data_by_identifier_first(d.timing_p99))
            out["faults_before"] = dids.decode_fault_counters(client.read_data_by_identifier_first(d.fault_counters),
                                                              tuple(inputs))
            out["unknown_did_nrc"] = _nrc(lambda: client.send_request(
                udsoncan.Request(services.ReadDataByIdentifier, data=UNKNOWN_DID.to_bytes(2, "big"))))
            # 2. a sensor timeout
            node.hold.add("BODY_ACC")
            out["safe_after_gap"] = _wait(lambda: state() == SAFE, GAP_S + WAIT_S)
            time.sleep(GAP_S)
            node.hold.clear()
            out["active_after_gap"] = _wait(lambda: state() == ACTIVE)
            # testFailed clears at the first DTC test window without the fault (a loaded VM may bring a
            # spurious timeout of its own: wait for a clean window)
            out["test_failed_cleared"] = _wait(lambda: not client.get_dtc_by_status_mask(0x01).service_data.dtcs)
            dtcs = client.get_dtc_by_status_mask(0xFF).service_data.dtcs
            out["dtcs_after_gap"] = {f"{x.id:06X}": x.status.get_byte_as_int() for x in dtcs}
            out["faults_after"] = dids.decode_fault_counters(client.read_data_by_identifier_first(d.fault_counters),
                                                             tuple(inputs))

            # 3. calibration
            exo = dids.encode_exo_angle(CAL_EXO_DEG)
            out["write_default_session_nrc"] = _nrc(lambda: client.write_data_by_identifier(d.cal_exo_angle, exo))
            client.change_session(EXTENDED)
            out["write_locked_nrc"] = _nrc(lambda: client.write_data_by_identifier(d.cal_exo_angle, exo))
            seed = client.request_seed(1).service_data.seed
            out["wrong_key_nrc"] = _nrc(lambda: client.send_key(2, bytes(b ^ 0xFF for b in seed[:4])))
            out["unlock"] = client.unlock_security_access(1).positive
            out["angle_on_wire_before_deg"] = math.degrees(observer.angle_rad)
            out["write_ok"] = client.write_data_by_identifier(d.cal_exo_angle, exo).positive
            out["exo_read_back_deg"] = dids.decode_exo_angle(client.read_data_by_identifier_first(d.cal_exo_angle))
            time.sleep(0.1)
            out["angle_on_wire_after_deg"] = math.degrees(observer.angle_rad)
            out["out_of_range_nrc"] = _nrc(lambda: client.write_data_by_identifier(
                d.cal_exo_angle, dids.encode_exo_angle(OUT_OF_RANGE_EXO_DEG)))
            safe_after = dids.decode_cycles(client.read_data_by_identifier_first(d.cal_safe_after_cycles))
            out["recover_not_below_safe_nrc"] = _nrc(lambda: client.write_data_by_identifier(
                d.cal_degraded_recover_cycles, dids.encode_cycles(safe_after)))
            out["wrong_length_nrc"] = _nrc(lambda: client.write_data_by_identifier(d.cal_exo_angle, exo + b"\x00"))
            out["debounce_write_ok"] = client.write_data_by_identifier(d.cal_recover_debounce_cycles,
                                                                       dids.encode_cycles(50)).positive
            client.change_session(DEFAULT)

        # 4. restart
        out["first_run"] = stop_daemon(daemon)
        observer.angle_rad = math.nan
        daemon = start_daemon()
        with tester(tester_bus, diag, n_corners, len(inputs), secret=secret, p2_timeout_s=P2_TIMEOUT_S) as client:
            # the stored DTCs as soon as the server answers: before a stall of this loaded VM could fail a test
            out["restart_answered"] = _wait(lambda: client.tester_present().positive)
            dtcs = client.get_dtc_by_status_mask(0xFF).service_data.dtcs
            out["dtcs_after_restart"] = {f"{x.id:06X}": x.status.get_byte_as_int() for x in dtcs}
            out["active_after_restart"] = _wait(lambda: state() == ACTIVE)
            out["exo_after_restart_deg"] = dids.decode_exo_angle(
                client.read_data_by_identifier_first(d.cal_exo_angle))
            out["recover_debounce_after_restart"] = dids.decode_cycles(
                client.read_data_by_identifier_first(d.cal_recover_debounce_cycles))
            time.sleep(0.1)
            out["angle_on_wire_after_restart_deg"] = math.degrees(observer.angle_rad)
            out["clear_ok"] = client.clear_dtc(0xFFFFFF).positive
            out["clear_unknown_group_nrc"] = _nrc(lambda: client.clear_dtc(0x123456))
            dtcs = client.get_dtc_by_status_mask(0xFF).service_data.dtcs
            out["dtcs_after_clear"] = {f"{x.id:06X}": x.status.get_byte_as_int() for x in dtcs}
    finally:
        node.stop.set()
        if node.is_alive():
            node.join(2.0)
        obs_notifier.stop()
        out["second_run"] = stop_daemon(daemon)
        for b in (node_bus, tester_bus, func_bus, obs_bus):
            b.shutdown()
    return out


def main(argv: list[str]) -> int:
    import subprocess

    bus_yaml, daemon_yaml, workdir, out_json = argv[:4]
    if "--setup-lo" in argv:
        from savgs.hil import _setup_lo

        _setup_lo()
    logs = Path(workdir)
    runs = iter(range(2))

    def start() -> subprocess.Popen:
        log = open(logs / f"daemon_{next(runs)}.log", "w")  # noqa: SIM115 - closed with the process
        return subprocess.Popen([sys.executable, "-m", "savgs", "daemon", "--daemon-config", daemon_yaml,
                                 "--bus-config", bus_yaml], cwd=REPO, stdout=subprocess.DEVNULL, stderr=log)

    def stop(proc: subprocess.Popen) -> dict[str, Any]:
        if proc.poll() is None:
            proc.terminate()
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        return {"exit": code}

    result = run_scenario(bus_yaml, daemon_yaml, start, stop)
    Path(out_json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
