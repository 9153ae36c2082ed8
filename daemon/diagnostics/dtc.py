"""Diagnostic trouble codes: one per (corner, input frame, cause) and per corner's drive fault,
set from the causes that took a corner out of ACTIVE (DEGRADED/SAFE, daemon/state.py), with the
ISO 14229-1 status byte, kept in non-volatile memory (JSON, written atomically).

One job: the DTC table of the wire contract's corners (``dbc.contract``) and the status of each
DTC, updated from two successive loop snapshots (handoff.py; counters are cumulative, so no
event between two samples is lost).

DTC number (3 bytes, ISO 14229-1 D.1 / SAE J2012 format): the 2-byte code
``dtc_base + 0x10 * corner + slot`` (corner: index in FL, FR, RL, RR, so a corner keeps its
codes on the quarter and the full car; slot: 1 + the input frame's index among the corner's
input frames, 0 for the drive) and the SAE J2012 failure type byte of the cause
(``FAILURE_TYPE``). With the shipped base 0x5A00 (chassis C1A00) the quarter car's corner RL
has C1A21 (BODY_ACC), C1A22 (WHEEL_NODE), C1A23 (ACT_DRIVE) and C1A20 (drive fault).

Test result per evaluation window (two snapshots): a DTC's test *fails* when its corner spent
a cycle in DEGRADED or SAFE in the window and the cause was present: for ``timeout`` a new
timeout event or the input still timed out, for the other causes a new fault of that kind,
for the drive fault the drive's fault flag at the snapshot. Otherwise it *passes*. A window
in which the loop ran completes every test (every input is checked every cycle).

Status bits (ISO 14229-1 D.2) on a failed test: testFailed, testFailedThisOperationCycle,
pendingDTC, testFailedSinceLastClear set; the two testNotCompleted bits cleared;
confirmedDTC set when the corner was in SAFE in that window (the fault matured into the
latched fail-safe). On a passed test testFailed is cleared. An operation cycle is a daemon
run: at start pendingDTC becomes "failed in the last operation cycle", testFailedThisOperationCycle
is cleared and testNotCompletedThisOperationCycle set. ClearDiagnosticInformation sets the
status to 0x50 (the two testNotCompleted bits) and the occurrence counter to 0. Confirmed DTCs
do not age out: only a clear removes them. warningIndicatorRequested is not supported
(``AVAILABILITY_MASK``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from common.atomic import write_text
from common.config import ConfigError
from daemon.diagnostics.handoff import InputSnapshot, Snapshot
from daemon.state import State
from dbc.contract import CORNER_NAMES, Network

# ISO 14229-1 D.2 DTC status bits
TEST_FAILED = 0x01
TEST_FAILED_THIS_OP_CYCLE = 0x02
PENDING = 0x04
CONFIRMED = 0x08
NOT_COMPLETED_SINCE_CLEAR = 0x10
FAILED_SINCE_CLEAR = 0x20
NOT_COMPLETED_THIS_OP_CYCLE = 0x40
WARNING_INDICATOR = 0x80
AVAILABILITY_MASK = 0x7F        # every bit but warningIndicatorRequested
CLEARED_STATUS = NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_OP_CYCLE
GROUP_ALL_DTCS = 0xFFFFFF       # ISO 14229-1 ClearDiagnosticInformation: all groups

# SAE J2012-DA failure type bytes of the causes (daemon/inputs.py fault kinds)
FAILURE_TYPE = {
    "timeout": 0x87,    # missing message
    "crc": 0x83,        # value of signal protection calculation incorrect
    "counter": 0x82,    # alive / sequence counter incorrect / not updated
    "range": 0x86,      # signal invalid
    "format": 0x81,     # invalid serial data received
    "time": 0x8F,       # erratic
    "drive": 0x96,      # component internal failure
}
INPUT_CAUSES = ("timeout", "crc", "counter", "range", "format", "time")
MAX_SLOTS_PER_CORNER = 0x10
STORE_FORMAT = "savgs-dtc-memory-1"


@dataclass(frozen=True)
class DtcSpec:
    """One DTC: its number and what sets it."""

    dtc: int
    corner: str
    corner_index: int        # in the network's corner order
    frame: str | None        # the input frame; None for the drive fault
    input_index: int         # in the ECU's input order; -1 for the drive fault
    cause: str

    @property
    def label(self) -> str:
        return f"{self.corner} {self.frame or 'drive'} {self.cause}"


def dtc_table(network: Network, input_order: Sequence[str], dtc_base: int) -> tuple[DtcSpec, ...]:
    """Every DTC of the network's corners, in a stable order."""
    table = []
    for k, corner in enumerate(network.corners):
        code_base = dtc_base + MAX_SLOTS_PER_CORNER * CORNER_NAMES.index(corner.name)
        frames = corner.input_frames
        if len(frames) >= MAX_SLOTS_PER_CORNER:
            raise ConfigError(network.source, f"corners.{corner.name}", f"more than {MAX_SLOTS_PER_CORNER - 1} "
                              "input frames: no room for their DTC codes")
        table.append(DtcSpec(code_base << 8 | FAILURE_TYPE["drive"], corner.name, k, None, -1, "drive"))
        for slot, frame in enumerate(frames, start=1):
            for cause in INPUT_CAUSES:
                table.append(DtcSpec((code_base + slot) << 8 | FAILURE_TYPE[cause], corner.name, k, frame,
                                     input_order.index(frame), cause))
    return tuple(table)


def _cause_present(cause: str, prev: InputSnapshot, cur: InputSnapshot) -> bool:
    if cause == "timeout":
        return bool(cur.timed_out) or cur.timeouts > prev.timeouts
    return getattr(cur, cause) > getattr(prev, cause)


class DtcMemory:
    """Status and occurrence count of every DTC, persisted at ``path`` (module docstring)."""

    def __init__(self, table: Sequence[DtcSpec], path: str | Path) -> None:
        self.table = tuple(table)
        self.by_dtc: Mapping[int, DtcSpec] = {s.dtc: s for s in self.table}
        self.path = Path(path)
        self.status = dict.fromkeys(self.by_dtc, CLEARED_STATUS)
        self.occurrences = dict.fromkeys(self.by_dtc, 0)
        self.writes = 0
        if self._load():
            self.new_operation_cycle()

    def _load(self) -> bool:
        if not self.path.exists():
            return False
        try:
            data = json.loads(self.path.read_text())
            if data.get("format") != STORE_FORMAT:
                raise ValueError(f"format is {data.get('format')!r}, expected {STORE_FORMAT!r}")
            for key, rec in data["dtcs"].items():
                dtc = int(key, 16)
                if dtc in self.status:            # a DTC of another network is dropped
                    self.status[dtc] = int(rec["status"]) & AVAILABILITY_MASK
                    self.occurrences[dtc] = int(rec["occurrences"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(str(self.path), "", f"unreadable DTC memory: {exc}") from None
        return True

    def new_operation_cycle(self) -> None:
        """A new operation cycle (daemon start, ECUReset): pendingDTC = failed in the last one."""
        for dtc, st in self.status.items():
            pending = PENDING if st & TEST_FAILED_THIS_OP_CYCLE else 0
            self.status[dtc] = (st & ~(PENDING | TEST_FAILED_THIS_OP_CYCLE)) | pending | NOT_COMPLETED_THIS_OP_CYCLE
        self.save()

    def save(self) -> None:
        data = {"format": STORE_FORMAT,
                "dtcs": {f"{dtc:06X}": {"label": self.by_dtc[dtc].label, "status": st,
                                        "occurrences": self.occurrences[dtc]} for dtc, st in self.status.items()}}
        write_text(self.path, json.dumps(data, indent=1) + "\n")
        self.writes += 1

    def evaluate(self, prev: Snapshot, cur: Snapshot) -> bool:
        """Run every DTC's test over the window ``prev`` -> ``cur``; True when a status changed.
        Persisted when a bit other than the two testNotCompleted ones changed (so a run without
        any fault writes nothing; those two bits are saved with the next real change)."""
        if cur.header["cycles"] <= prev.header["cycles"]:
            return False                       # the loop did not run: no test completed
        changed = significant = False
        for spec in self.table:
            pc, cc = prev.corners[spec.corner_index], cur.corners[spec.corner_index]
            out_of_active = cc.degraded_cycles > pc.degraded_cycles or cc.safe_cycles > pc.safe_cycles
            if spec.input_index < 0:
                present = bool(cc.drive_fault)
            else:
                present = _cause_present(spec.cause, prev.inputs[spec.input_index], cur.inputs[spec.input_index])
            old = self.status[spec.dtc]
            new = old & ~(NOT_COMPLETED_SINCE_CLEAR | NOT_COMPLETED_THIS_OP_CYCLE)
            if out_of_active and present:
                if not old & TEST_FAILED:
                    self.occurrences[spec.dtc] += 1
                new |= TEST_FAILED | TEST_FAILED_THIS_OP_CYCLE | PENDING | FAILED_SINCE_CLEAR
                if cc.safe_cycles > pc.safe_cycles or cc.state == State.SAFE:
                    new |= CONFIRMED
            else:
                new &= ~TEST_FAILED
            if new != old:
                self.status[spec.dtc] = new
                changed = True
                significant = significant or bool((new ^ old) & ~CLEARED_STATUS)
        if significant:
            self.save()
        return changed

    def matching(self, mask: int) -> list[tuple[int, int]]:
        """(DTC, status) of every DTC whose status has a bit of ``mask`` (ReadDTCInformation 0x02)."""
        return [(dtc, st) for dtc, st in self.status.items() if st & mask & AVAILABILITY_MASK]

    def clear(self, group: int) -> bool:
        """Clear every DTC (``GROUP_ALL_DTCS``) or one; False if ``group`` names no DTC."""
        targets = list(self.status) if group == GROUP_ALL_DTCS else [group] if group in self.status else []
        if not targets:
            return False
        for dtc in targets:
            self.status[dtc] = CLEARED_STATUS
            self.occurrences[dtc] = 0
        self.save()
        return True
