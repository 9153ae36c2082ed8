"""The replay's cycle primitives over one log: fresh and copied ECU cores, the default drain rule, the comparison.

One job: what the lockstep loop (``savgs.replay.lockstep``) and the drain-time search
(``savgs.replay.inference``) both run on. The frames a replayed daemon can receive (``rx``: every
frame of the log, the daemon's own IDs only on buses that echo them to it, udp_multicast; or, for
a consumption-order log, exactly the ones it recorded as drained) with their arrivals [s].

Default drain rule (``Harness.default``): cycle k takes every frame that arrived by
``now_k = t_cmd(k) - cycle_latency_s``, oldest first, at most ``max_frames_per_cycle`` (the rest
waits, as in the daemon). The recorder and the daemon read the bus through different sockets, but
a frame carries one kernel receive timestamp to all of them (socketcan and udp_multicast clone
one skb), so the log's timestamps are the daemon's; what the log cannot say is when inside the
cycle the daemon drained (tens to hundreds of µs before its send): ``HIL_CYCLE_LATENCY_S`` is
the measured default for a log without metadata.

Comparison (``Harness.rows``): after DBC decoding, signal by signal,
|a-b| <= max(tol, tol*max(|a|,|b|)); E2E CRC and counters are never compared, nor SAVGS_STATUS's
wall-clock signals, its timing summary and Overrun bit (``IGNORED_SIGNALS``). Payloads equal apart
from CRC and counter decode equal, so only frames whose payloads differ are decoded.
"""

from __future__ import annotations

import copy
import math
from bisect import bisect_right
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import can

from daemon.corner import ControlLaw
from daemon.ecu import EcuConfig, EcuCore
from dbc.codec import Codec, Decoded
from dbc.contract import WALL_CLOCK_SIGNALS, Network
from dbc.secoc import load_secoc
from savgs.replay.contract import CMD_FRAME, SHIPPED_NETWORK, STATUS_FRAME
from savgs.replay.log import RecordedLog
from savgs.replay.plan import CyclePlan, CycleSlot, Decision

DEFAULT_TOL = 1e-7
# HIL on these VMs (measured with the daemon's per-cycle trace, bump at 1 kHz, phase-aligned): frames the
# daemon drained arrived >= 76 us before its command (p1 120 us), frames it left for the next cycle <= 289 us
# before it at p95 (median 53 us). Defaults for a log without metadata; `savgs record` stores its own.
HIL_CYCLE_LATENCY_S = 70e-6
DEFAULT_WINDOW_S = 400e-6
RECORDED_CACHE = 64              # decoded recorded frames kept: a search compares a few cycles' commands many times
IGNORED_SIGNALS: Mapping[str, frozenset[str]] = {CMD_FRAME: frozenset(),
                                                 STATUS_FRAME: frozenset(WALL_CLOCK_SIGNALS)}


@dataclass(frozen=True)
class ReplaySetup:
    """What the replay needs of the daemon (config/daemon.yaml) and the recording."""

    ecu: EcuConfig
    rate_hz: float
    max_frames_per_cycle: int
    exo_angle_deg: float
    own_frames_received: bool = False   # the daemon's bus echoes its own frames to it (udp_multicast)
    tol: float = DEFAULT_TOL
    resolve: bool = True                # the evidence search (savgs.replay.inference); False: default rule only
    cycle_latency_s: float = 0.0        # s; drain-to-send time assumed (0: SIL, the command carries now_s)
    window_s: float = DEFAULT_WINDOW_S  # s; how far before a command a frame may have missed its cycle
    network: Network = SHIPPED_NETWORK  # the wire contract the daemon ran with


def within(a: float, b: float, tol: float) -> bool:
    """|a-b| <= max(tol, tol*max(|a|,|b|))."""
    return abs(a - b) <= max(tol, tol * max(abs(a), abs(b)))


class Harness:
    """One log, its plan and setup, and the law to replay with: cores, drains and comparisons."""

    def __init__(self, log: RecordedLog, plan: CyclePlan, codec: Codec, setup: ReplaySetup,
                 make_law: Callable[[], ControlLaw | Mapping[str, ControlLaw]],
                 rx_indices: Sequence[int] | None = None) -> None:
        self.log, self.plan, self.codec, self.setup = log, plan, codec, setup
        self.make_law = make_law
        self.secoc = load_secoc(codec, setup.network)   # the network's key: the replay checks what the ECU did
        own = {codec.frames[f].frame_id for f in setup.network.output_frames}
        keep = list(rx_indices) if rx_indices is not None else [
            i for i, m in enumerate(log.messages)
            if setup.own_frames_received or m.arbitration_id not in own or m.is_extended_id]
        self.rx = [log.messages[i] for i in keep]
        self.rx_arrival = [log.arrival_s[i] for i in keep]
        self.units = {(f, s.name): s.unit or "" for f in (CMD_FRAME, STATUS_FRAME)
                      for s in codec.database.get_message_by_name(f).signals}
        self.recorded: dict[int, Decoded] = {}       # log index -> decoded recorded frame (the recent ones)

    def new_core(self) -> EcuCore:
        """A fresh ECU core with fresh control laws: ``make_law()`` gives one law per corner name
        (a vehicle), or one law for the network's only corner."""
        s = self.setup
        law = self.make_law()
        laws = law if isinstance(law, Mapping) else {c.name: law for c in s.network.corners}
        return EcuCore(s.ecu, self.codec, s.network, laws, rate_hz=s.rate_hz, exo_angle_deg=s.exo_angle_deg,
                       own_frames_echoed=s.own_frames_received, secoc=self.secoc)

    def snapshot(self, core: EcuCore) -> EcuCore:
        """An independent copy of ``core`` (the codec and the key shared)."""
        return copy.deepcopy(core, {id(self.codec): self.codec, id(self.secoc): self.secoc})

    def count(self, p: int, limit_s: float) -> int:
        """Frames from ``p`` on that arrived at or before ``limit_s`` (at most max_frames_per_cycle;
        arrivals are a running maximum, so sorted)."""
        return bisect_right(self.rx_arrival, limit_s, p, min(p + self.setup.max_frames_per_cycle, len(self.rx))) - p

    def default(self, k: int, p: int) -> Decision:
        """The default rule: the frames that arrived ``cycle_latency_s`` or more before the command."""
        cut = self.plan.slots[k].t_cmd_s - self.setup.cycle_latency_s
        return Decision(self.count(p, cut), cut)

    def rows(self, frame: str, replayed: can.Message, index: int) -> list[tuple[str, float, float]]:
        """(signal, recorded, replayed) of every compared signal of ``replayed`` out of tolerance
        with the recorded frame at log ``index``; decoded only if the payloads differ."""
        recorded_msg = self.log.messages[index]
        if self.codec.frame(frame).e2e.same_but_e2e(replayed.data, recorded_msg.data):
            return []
        recorded = self.recorded.get(index)
        if recorded is None:
            if len(self.recorded) >= RECORDED_CACHE:
                self.recorded.clear()
            recorded = self.recorded[index] = self.codec.decode(recorded_msg)
        if not recorded.signals:
            return []
        signals = self.codec.decode(replayed).signals
        ignored, tol = IGNORED_SIGNALS.get(frame, frozenset()), self.setup.tol
        rows = []
        for sig, b in recorded.signals.items():
            if sig in ignored:
                continue
            a = signals.get(sig, math.nan)
            if not within(b, a, tol):
                rows.append((sig, b, a))
        return rows

    def cmd_matches(self, out: list[can.Message], slot: CycleSlot) -> bool:
        """Whether the replayed command ``out[0]`` matches the slot's recorded one (or there is none)."""
        return slot.cmd_index is None or not self.rows(CMD_FRAME, out[0], slot.cmd_index)
