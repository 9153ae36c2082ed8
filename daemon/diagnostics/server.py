"""The UDS server (ISO 14229-1): one request in, one response out, dispatched from a table.

One job: the application layer of the ECU's diagnostics, free of any transport (host.py
carries the bytes over ISO-TP). ``UdsServer.handle(request, functional)`` returns the response
bytes (None: no response) and ``poll`` runs the time-driven parts (S3 session timeout, the DTC
tests over the latest loop snapshot).

- 0x10 DiagnosticSessionControl: 0x01 default, 0x03 extended; answers P2 (ms) and P2* (10 ms).
- 0x11 ECUReset: 0x01 hardReset (every corner back to INIT at a cycle boundary, and the server
  reset), 0x03 softReset (the server reset: default session, locked, a new DTC operation cycle).
- 0x3E TesterPresent: 0x00.
- 0x22 ReadDataByIdentifier: one or more DIDs (dids.py).
- 0x19 ReadDTCInformation: 0x01 number by status mask, 0x02 by status mask, 0x0A supported DTCs.
- 0x14 ClearDiagnosticInformation: group 0xFFFFFF (all) or one DTC.
- 0x27 SecurityAccess (extended session only): 0x01 requestSeed, 0x02 sendKey (security.py).
- 0x2E WriteDataByIdentifier (extended session, level 1 unlocked): the calibration DIDs.

Negative responses (ISO 14229-1 annex A): 0x11 unknown service, 0x12 unknown sub-function,
0x13 wrong length, 0x7F service not in the active session, 0x31 unknown DID / value out of
range / unknown DTC group, 0x33 write while locked, 0x24 key without seed, 0x35 invalid key,
0x36 attempts exceeded, 0x37 lockout delay running, 0x22 the loop did not apply a write in
time, 0x72 the calibration could not be stored, 0x78 response pending (while the loop applies a
write). The suppressPosRspMsgIndicationBit (0x80 in the sub-function) suppresses positive
responses; to functional requests NRC 0x11, 0x12, 0x31, 0x7E and 0x7F are not sent
(ISO 14229-1 §7.5).

A calibration write is validated (calibration.py), stored atomically, handed to the loop
(handoff.py) and answered once the loop has applied it at a cycle boundary.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from udsoncan import services as svc
from udsoncan.ResponseCode import ResponseCode as RC

from daemon.diagnostics import calibration, dids
from daemon.diagnostics.calibration import CalibrationRejected, CalibrationSet
from daemon.diagnostics.config import DiagnosticsConfig
from daemon.diagnostics.dids import Identity
from daemon.diagnostics.dtc import AVAILABILITY_MASK, DtcMemory
from daemon.diagnostics.handoff import CommandKind, CommandWriter, Snapshot, SnapshotReader
from daemon.diagnostics.security import SeedKey

NEGATIVE_RESPONSE_SID = 0x7F
POSITIVE_OFFSET = 0x40
SUPPRESS_POSITIVE = 0x80
SUBFUNCTION_MASK = 0x7F
DEFAULT_SESSION = svc.DiagnosticSessionControl.Session.defaultSession
EXTENDED_SESSION = svc.DiagnosticSessionControl.Session.extendedDiagnosticSession
P2_STAR_UNIT_MS = 10
SECURITY_LEVEL = 1                    # requestSeed 0x01 / sendKey 0x02
TESTER_PRESENT_ZERO = 0x00
DID_BYTES = 2
DTC_BYTES = 3
DTC_FORMAT_ISO14229_1 = 0x01          # ReadDTCInformation 0x01: DTCFormatIdentifier
FUNCTIONAL_SILENT_NRCS = frozenset({RC.ServiceNotSupported, RC.SubFunctionNotSupported, RC.RequestOutOfRange,
                                    RC.SubFunctionNotSupportedInActiveSession,
                                    RC.ServiceNotSupportedInActiveSession})
ACK_POLL_S = 0.002


class Nrc(Exception):
    """A negative response with ISO 14229-1 code ``code``."""

    def __init__(self, code: int) -> None:
        super().__init__(RC.get_name(code))
        self.code = code


def _u(data: bytes) -> int:
    return int.from_bytes(data, "big")


class UdsServer:
    """Sessions, security, DIDs, DTCs and calibration (module docstring)."""

    def __init__(self, config: DiagnosticsConfig, identity: Identity, memory: DtcMemory, seed_key: SeedKey,
                 cal: CalibrationSet, exo_range_deg: tuple[float, float], reader: SnapshotReader,
                 commands: CommandWriter, *, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.config = config
        self.identity = identity
        self.memory = memory
        self.security = seed_key
        self.calibration = cal
        self._exo_range_deg = exo_range_deg
        self._reader = reader
        self._commands = commands
        self._clock = clock
        self._sleep = sleep
        self.session = DEFAULT_SESSION
        self._last_request_s = clock()
        self._last_eval_s = -float("inf")
        self._prev: Snapshot | None = None
        self.pending: Callable[[bytes], None] = lambda _msg: None    # sends 0x78 (host.py)
        self.requests = 0
        self.negative = 0
        d = config.dids
        self._static = {d.part_number: identity.part_number.encode("ascii"),
                        d.software_version: identity.software_version.encode("ascii"),
                        d.serial_number: identity.serial_number.encode("ascii"),
                        d.controller_sha256: b"".join(identity.controller_sha256),
                        d.config_sha256: b"".join(identity.config_sha256)}
        self._dynamic: dict[int, Callable[[Snapshot], bytes]] = {
            d.ecu_state: lambda s: dids.ecu_state(identity, s), d.timing_p99: dids.timing_p99,
            d.fault_counters: dids.fault_counters}
        # calibration DID -> (field of CalibrationSet, encoder, decoder)
        self._cal_dids: dict[int, tuple[str, Callable[[float], bytes], Callable[[bytes], float]]] = {
            d.cal_exo_angle: ("exo_angle_deg", dids.encode_exo_angle, dids.decode_exo_angle),
            d.cal_safe_after_cycles: ("safe_after_cycles", dids.encode_cycles, dids.decode_cycles),
            d.cal_degraded_recover_cycles: ("degraded_recover_cycles", dids.encode_cycles, dids.decode_cycles),
            d.cal_recover_debounce_cycles: ("recover_debounce_cycles", dids.encode_cycles, dids.decode_cycles),
            d.cal_init_debounce_cycles: ("init_debounce_cycles", dids.encode_cycles, dids.decode_cycles)}
        self._services: dict[int, tuple[Callable[[bytes], bytes], frozenset[int]]] = {
            svc.DiagnosticSessionControl.request_id(): (self._session_control, _ANY),
            svc.ECUReset.request_id(): (self._ecu_reset, _ANY),
            svc.TesterPresent.request_id(): (self._tester_present, _ANY),
            svc.ReadDataByIdentifier.request_id(): (self._read_did, _ANY),
            svc.ReadDTCInformation.request_id(): (self._read_dtc, _ANY),
            svc.ClearDiagnosticInformation.request_id(): (self._clear_dtc, _ANY),
            svc.SecurityAccess.request_id(): (self._security_access, _EXTENDED),
            svc.WriteDataByIdentifier.request_id(): (self._write_did, _EXTENDED)}
        self._with_subfunction = {svc.DiagnosticSessionControl.request_id(), svc.ECUReset.request_id(),
                                  svc.TesterPresent.request_id(), svc.ReadDTCInformation.request_id(),
                                  svc.SecurityAccess.request_id()}

    # ------------------------------------------------------------------ dispatch

    def handle(self, request: bytes, functional: bool = False) -> bytes | None:
        """The response to ``request`` (None: suppressed or nothing to answer)."""
        if not request:
            return None
        self.requests += 1
        self._last_request_s = self._clock()
        sid = request[0]
        suppress = sid in self._with_subfunction and len(request) > 1 and bool(request[1] & SUPPRESS_POSITIVE)
        try:
            entry = self._services.get(sid)
            if entry is None:
                raise Nrc(RC.ServiceNotSupported)
            handler, sessions = entry
            if self.session not in sessions:
                raise Nrc(RC.ServiceNotSupportedInActiveSession)
            response = handler(bytes(request))
        except Nrc as nrc:
            self.negative += 1
            if functional and nrc.code in FUNCTIONAL_SILENT_NRCS:
                return None
            return bytes((NEGATIVE_RESPONSE_SID, sid, nrc.code))
        return None if suppress else response

    def poll(self) -> None:
        """Time-driven work: the S3 timeout and the DTC tests (every ``dtc_eval_period_s``)."""
        now = self._clock()
        if self.session != DEFAULT_SESSION and now - self._last_request_s > self.config.s3_server_s:
            self._enter_session(DEFAULT_SESSION)
        if now - self._last_eval_s >= self.config.dtc_eval_period_s:
            self._last_eval_s = now
            snap = self._reader.read()
            if snap is not None:
                if self._prev is not None:
                    self.memory.evaluate(self._prev, snap)
                self._prev = snap

    def _enter_session(self, session: int) -> None:
        if session != self.session:
            self.security.lock()
        self.session = session

    def _snapshot(self) -> Snapshot:
        snap = self._reader.read()
        if snap is None:
            raise Nrc(RC.ConditionsNotCorrect)     # the loop has not published yet
        return snap

    # ------------------------------------------------------------------ services

    def _session_control(self, req: bytes) -> bytes:
        if len(req) != 2:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        session = req[1] & SUBFUNCTION_MASK
        if session not in (DEFAULT_SESSION, EXTENDED_SESSION):
            raise Nrc(RC.SubFunctionNotSupported)
        self._enter_session(session)
        c = self.config
        return bytes((req[0] + POSITIVE_OFFSET, session)) + c.p2_server_ms.to_bytes(2, "big") + (
            c.p2_star_server_ms // P2_STAR_UNIT_MS).to_bytes(2, "big")

    def _ecu_reset(self, req: bytes) -> bytes:
        if len(req) != 2:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        kind = req[1] & SUBFUNCTION_MASK
        if kind not in (svc.ECUReset.ResetType.hardReset, svc.ECUReset.ResetType.softReset):
            raise Nrc(RC.SubFunctionNotSupported)
        if kind == svc.ECUReset.ResetType.hardReset:
            self._commands.send(CommandKind.REINIT)
        self._enter_session(DEFAULT_SESSION)
        self.memory.new_operation_cycle()
        return bytes((req[0] + POSITIVE_OFFSET, kind))

    def _tester_present(self, req: bytes) -> bytes:
        if len(req) != 2:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        if req[1] & SUBFUNCTION_MASK != TESTER_PRESENT_ZERO:
            raise Nrc(RC.SubFunctionNotSupported)
        return bytes((req[0] + POSITIVE_OFFSET, TESTER_PRESENT_ZERO))

    def _read_did(self, req: bytes) -> bytes:
        body = req[1:]
        if not body or len(body) % DID_BYTES:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        out = [bytes((req[0] + POSITIVE_OFFSET,))]
        snap: Snapshot | None = None
        for i in range(0, len(body), DID_BYTES):
            did = _u(body[i:i + DID_BYTES])
            if did in self._static:
                payload = self._static[did]
            elif did in self._dynamic:
                snap = snap or self._snapshot()
                payload = self._dynamic[did](snap)
            elif did in self._cal_dids:
                name, encode, _ = self._cal_dids[did]
                payload = encode(getattr(self.calibration, name))
            else:
                continue                      # ISO 14229-1: unsupported DIDs are left out ...
            out.append(body[i:i + DID_BYTES] + payload)
        if len(out) == 1:
            raise Nrc(RC.RequestOutOfRange)   # ... and 0x31 when none is supported
        return b"".join(out)

    def _read_dtc(self, req: bytes) -> bytes:
        sub = req[1] & SUBFUNCTION_MASK if len(req) > 1 else None
        report = svc.ReadDTCInformation.Subfunction
        head = bytes((req[0] + POSITIVE_OFFSET, sub or 0))
        if sub in (report.reportNumberOfDTCByStatusMask, report.reportDTCByStatusMask):
            if len(req) != 3:
                raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
            matching = self.memory.matching(req[2])
            if sub == report.reportNumberOfDTCByStatusMask:
                return head + bytes((AVAILABILITY_MASK, DTC_FORMAT_ISO14229_1)) + len(matching).to_bytes(2, "big")
            return head + bytes((AVAILABILITY_MASK,)) + b"".join(
                dtc.to_bytes(DTC_BYTES, "big") + bytes((st,)) for dtc, st in matching)
        if sub == report.reportSupportedDTCs:
            if len(req) != 2:
                raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
            return head + bytes((AVAILABILITY_MASK,)) + b"".join(
                dtc.to_bytes(DTC_BYTES, "big") + bytes((st,)) for dtc, st in self.memory.status.items())
        if sub is None:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        raise Nrc(RC.SubFunctionNotSupported)

    def _clear_dtc(self, req: bytes) -> bytes:
        if len(req) != 1 + DTC_BYTES:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        try:
            cleared = self.memory.clear(_u(req[1:]))
        except OSError:
            raise Nrc(RC.GeneralProgrammingFailure) from None
        if not cleared:
            raise Nrc(RC.RequestOutOfRange)
        self._prev = None                     # the next tests start from a fresh snapshot
        return bytes((req[0] + POSITIVE_OFFSET,))

    def _security_access(self, req: bytes) -> bytes:
        if len(req) < 2:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        level = req[1] & SUBFUNCTION_MASK
        head = bytes((req[0] + POSITIVE_OFFSET, level))
        if level == SECURITY_LEVEL:
            if len(req) != 2:
                raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
            if self.security.delay_active:
                raise Nrc(RC.RequiredTimeDelayNotExpired)
            return head + self.security.request_seed()
        if level == SECURITY_LEVEL + 1:
            if len(req) != 2 + self.config.security.key_bytes:
                raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
            if self.security.delay_active:
                raise Nrc(RC.RequiredTimeDelayNotExpired)
            verdict = self.security.send_key(req[2:])
            if verdict == "sequence":
                raise Nrc(RC.RequestSequenceError)
            if verdict == "invalid":
                raise Nrc(RC.InvalidKey)
            if verdict == "exceeded":
                raise Nrc(RC.ExceedNumberOfAttempts)
            return head
        raise Nrc(RC.SubFunctionNotSupported)

    def _write_did(self, req: bytes) -> bytes:
        if len(req) < 1 + DID_BYTES + 1:
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        did = _u(req[1:1 + DID_BYTES])
        entry = self._cal_dids.get(did)
        if entry is None:
            raise Nrc(RC.RequestOutOfRange)
        name, encode, decode = entry
        payload = req[1 + DID_BYTES:]
        if len(payload) != len(encode(0)):
            raise Nrc(RC.IncorrectMessageLengthOrInvalidFormat)
        if not self.security.unlocked:
            raise Nrc(RC.SecurityAccessDenied)
        new = self.calibration.with_value(name, decode(payload))
        try:
            calibration.validate(new, self.config.calibration, self._exo_range_deg)
        except CalibrationRejected:
            raise Nrc(RC.RequestOutOfRange) from None
        try:
            calibration.save(self.config.store.calibration, new)
        except OSError:
            raise Nrc(RC.GeneralProgrammingFailure) from None
        self.calibration = new
        self._apply(new, req[0])
        return bytes((req[0] + POSITIVE_OFFSET,)) + req[1:1 + DID_BYTES]

    def _apply(self, cal: CalibrationSet, sid: int) -> None:
        """Hand ``cal`` to the loop and wait until it was applied (0x78 after P2)."""
        seq = self._commands.send(CommandKind.CALIBRATE, cal.values())
        start = self._clock()
        p2_s = self.config.p2_server_ms / 1000.0
        pending_sent = False
        while True:
            snap = self._reader.read()
            if snap is not None and snap.header["ack"] >= seq:
                return
            elapsed = self._clock() - start
            if elapsed > self.config.apply_timeout_s:
                raise Nrc(RC.ConditionsNotCorrect)
            if not pending_sent and elapsed > p2_s / 2:
                self.pending(bytes((NEGATIVE_RESPONSE_SID, sid, RC.RequestCorrectlyReceived_ResponsePending)))
                pending_sent = True
            self._sleep(ACK_POLL_S)


_ANY = frozenset({DEFAULT_SESSION, EXTENDED_SESSION})
_EXTENDED = frozenset({EXTENDED_SESSION})

