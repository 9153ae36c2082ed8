"""Masquerade detection on the ECU's own frame IDs: a frame with an ID the ECU sends (SAVGS_CMD,
SAVGS_STATUS, SAVGS_DIAG) that the ECU did not send is another node speaking in its name.

One job: count the own-ID frames the bus delivers to the ECU against the ones it sent. Buses
differ (DESIGN.md §7): SocketCAN with ``receive_own_messages`` off and python-can's ``virtual``
bus never hand a sender its own frames, so *every* own-ID frame received is foreign;
``udp_multicast`` (multicast loopback) and SocketCAN with ``receive_own_messages`` on echo each
sent frame back once, so the ECU may receive up to one frame per frame it sent (``echoed``).
With echo, each sent frame of an ID adds one expected echo (at most ``echo_window_frames``
outstanding: an echo that never came does not keep a door open for long), each received one
takes one; a received own-ID frame with none expected is a masquerade. A second sender of
SAVGS_CMD at any rate therefore shows in the first cycle it sends in. The echo is counted, not
compared byte by byte, so a replay with another controller (other command values) still pairs
the recorded echoes with its own sends.

What the bus does not deliver cannot be seen here (a receive filter that drops the ECU's own
IDs, a SocketCAN socket without loopback): then the drive node's own rate and counter checks
(``sim_bridge.drive_link``) are the only defence against a spoofed command.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import can


class OwnFrameWatch:
    """Own-ID frames received against frames sent (module docstring)."""

    __slots__ = ("_expected", "_window", "cycle_masquerade", "echoed", "echoes", "masquerade_frames",
                 "window_masquerade")

    def __init__(self, own_ids: Iterable[int], *, echoed: bool, echo_window_frames: int) -> None:
        if echo_window_frames < 1:
            raise ValueError(f"echo_window_frames {echo_window_frames}: must be >= 1")
        self._expected = dict.fromkeys(own_ids, 0)
        self._window = echo_window_frames
        self.echoed = echoed
        self.echoes = 0
        self.masquerade_frames = 0
        self.window_masquerade = False   # since the last status frame
        self.cycle_masquerade = False    # in the current cycle (cleared by the cycle)

    def sent(self, msgs: Iterable[can.Message]) -> None:
        """The frames the ECU sent in a cycle (with echo: one expected echo each)."""
        if not self.echoed:
            return
        expected = self._expected
        for msg in msgs:
            n = expected.get(msg.arbitration_id)
            if n is not None and n < self._window:
                expected[msg.arbitration_id] = n + 1

    def check(self, msg: can.Message) -> bool:
        """One received frame: True if it has one of the own IDs (an echo, or counted as masquerade),
        False if not an own ID."""
        n = self._expected.get(msg.arbitration_id)
        if n is None or msg.is_extended_id:
            return False
        if n > 0:
            self._expected[msg.arbitration_id] = n - 1
            self.echoes += 1
        else:
            self.masquerade_frames += 1
            self.window_masquerade = True
            self.cycle_masquerade = True
        return True

    def counts(self) -> dict[str, Any]:
        return {"echoed_bus": self.echoed, "echoes": self.echoes, "masquerade": self.masquerade_frames}
