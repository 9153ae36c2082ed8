"""Read: received frames -> validity per input frame -> typed inputs per corner.

One job: the input side of the ECU cycle (openpilot's CarState and CANParser, ros2_control's
read). ``InputValidity`` decides, frame by frame and cycle by cycle, whether each input frame
of the wire contract (``dbc.contract``) may be used, and keeps the last accepted values with
their bus timestamps; a frame that fails any check is never used. ``InputAdapter.read`` then
gives, for every configured corner, a ``CornerInputs``: whether all of its input frames are
valid (and its drive reports no fault, where that counts as invalid), and the measurements the
firmware step takes (``firmware_model.step.ControlInputs``, DBC units and signs).

Per received frame (``ingest``, oldest first), in this order:
1. ID: a configured input frame is checked below. One of the ECU's own output IDs goes to
   ``daemon.ownframes`` (an own frame the ECU did not send is a masquerade); any other ID is
   counted in ``foreign_frames`` and ignored.
2. Frame format (via ``dbc.codec.Codec.decode``): wrong DLC, remote, FD, extended or
   error frames -> ``format`` fault.
3. E2E CRC (profile 2 or 5) -> ``crc`` fault. The counter of a CRC-failed frame is not trusted,
   so the alive-counter state is left alone.
4. Timestamp: non-finite, later than the cycle time plus ``future_tolerance_s``, or older
   than the last CRC-good frame -> ``time`` fault.
4a. SecOC, on the frames a network with ``secoc`` authenticates (``dbc.secoc.AuthCheck``): a MAC
   that does not match the freshness value rebuilt from the bus time -> ``auth`` fault (forged,
   replayed, or delayed past the acceptance window); an authentic frame whose freshness is not
   newer than the last accepted one -> ``freshness`` fault (a replay inside the window). Before
   the counter: the counter of an unauthenticated frame is not trusted either.
5. Alive counter: the first frame after start, or after a silence longer than the
   timeout, only synchronises the counter and is not used (so a frozen counter is never
   used, not even once per restart). Afterwards the
   delta ``(counter - last) mod M`` must be in ``1..max_delta_counter``; delta 0
   (repeated/frozen) or a larger jump -> ``counter`` fault (a jump resynchronises).
6. Rate: ``dbc.e2e.FrameRateCheck`` on bus timestamps, one frame per GenMsgCycleTime with a
   burst of ``rate_burst_frames`` -> ``rate`` fault (a second sender with a valid CRC and its own
   counter, or a flood of the ID). Checked after the counter has seen the frame, so a sender's
   burst costs one fault per excess frame, not a counter fault after it as well.
7. Range: a signal outside its DBC range (``Decoded.out_of_range``) -> ``range`` fault.
8. Plausibility (``daemon.plausibility``, per signal role): ``reject`` -> ``plausibility``
   fault; ``degrade`` -> the values are kept but the input is invalid while they say so;
   ``use`` -> only counted.

Which frame is used (once per cycle, ``update``): of the frames of one ID received in a cycle,
the newest that passed every check — unless any frame of that ID failed a check in the same
cycle: then none of that cycle's values of the ID are used (the ID keeps its previous values,
which age towards the timeout). So an interleaving second sender, whose frames break the
counter sequence every cycle, never gets a value through beside the good frames.

Hysteresis as opendbc's ``counter_fail``: every faulty frame raises the input's error count by
one (saturating at ``error_limit``); every *cycle* whose frames of the ID were all clean (at
least one, none faulty) lowers it by one, so good frames in a faulty cycle pay nothing back.
When the count reaches ``error_limit`` the input is latched invalid until it falls back to
``error_recover_level``. An input is valid at cycle time ``now_s`` iff it has an accepted
value, is not latched, no ``degrade`` rule holds on its values, and its age
``now_s - timestamp_s`` is within ``[-future_tolerance_s, timeout_periods * GenMsgCycleTime]``
(timeout measured from the frame's bus timestamp, DESIGN.md §6). An input that is not fresh
while the ECU itself stalled (``own_stall``, set by ``daemon.ecu``) is reported as the ECU's
stall, not as the input's timeout; one still not fresh once the stall is over (a sensor that fell
silent during it) is then counted as its own timeout as well.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import can

from common.config import ConfigError, bounded
from daemon.ownframes import OwnFrameWatch
from daemon.plausibility import CompiledRule, Reaction
from dbc.codec import Codec
from dbc.contract import CornerWiring, Network
from dbc.e2e import COUNTER_MODULO, AliveCounterCheck, CounterVerdict, FrameRateCheck
from dbc.secoc import AuthCheck, AuthVerdict, SecOc, auth_check
from firmware_model.step import ControlInputs

INF = math.inf


@dataclass(frozen=True)
class InputConfig:
    """One entry of ``ecu.inputs`` in config/daemon.yaml."""

    timeout_periods: float = bounded(gt=0, unit="frame periods")


@dataclass(frozen=True)
class ValidityConfig:
    """``ecu.validity`` section of config/daemon.yaml."""

    error_limit: int = bounded(gt=0)              # errors that latch the input invalid (opendbc MAX_BAD_COUNTER)
    error_recover_level: int = bounded(ge=0)      # latched until the error count is back down to this
    max_delta_counter: int = bounded(ge=1, lt=COUNTER_MODULO)   # accepted counter steps (1 = no lost frame)
    future_tolerance_s: float = bounded(ge=0, unit="s")        # a frame may be stamped this much after now
    rate_burst_frames: float = bounded(ge=1, default=8.0, unit="frames")   # FrameRateCheck bucket size

    def __post_init__(self) -> None:
        if self.error_recover_level >= self.error_limit:
            raise ValueError(f"error_recover_level {self.error_recover_level} must be < "
                             f"error_limit {self.error_limit}")


class InputState:
    """Validity state and last accepted values of one input frame."""

    __slots__ = ("alive", "auth", "auth_faults", "counter_faults", "crc_faults", "cycle_fault", "degraded",
                 "discarded_cycles", "error_count", "faults", "format_faults", "frame_id", "frames_accepted",
                 "frames_passed", "freshness_faults", "latched", "name", "pending", "pending_degraded", "pending_ts",
                 "plaus_events", "plaus_faults", "range_faults", "rate", "rate_faults", "rules", "seen_timestamp_s",
                 "signals", "stall_events", "stall_timed_out", "time_faults", "timed_out", "timeout_events",
                 "timeout_s", "timestamp_s", "valid", "window_auth", "window_counter", "window_crc", "window_drive",
                 "window_format", "window_plaus", "window_range", "window_rate", "window_timeout")

    def __init__(self, name: str, frame_id: int, timeout_s: float, max_delta_counter: int,
                 counter_modulo: int, rate: FrameRateCheck | None = None,
                 rules: tuple[CompiledRule, ...] = (), auth: AuthCheck | None = None) -> None:
        self.name = name
        self.frame_id = frame_id
        self.timeout_s = timeout_s
        self.signals: dict[str, float] | None = None   # last accepted physical values
        self.timestamp_s = math.nan                     # bus timestamp of those values
        self.seen_timestamp_s = math.nan                # bus timestamp of the last CRC-good frame
        self.alive = AliveCounterCheck(max_delta_counter, counter_modulo)
        self.rate = rate
        self.rules = rules
        self.auth = auth
        self.pending: dict[str, float] | None = None    # this cycle's newest frame that passed every check
        self.pending_ts = math.nan
        self.pending_degraded = False
        self.cycle_fault = False                        # a frame of this ID failed a check in this cycle
        self.degraded = False                           # a degrade rule holds on the accepted values
        self.error_count = 0
        self.latched = False
        self.valid = False
        self.timed_out = True
        self.stall_timed_out = False                    # the current timeout began in the ECU's own stall
        self.frames_accepted = 0      # cycles whose values were taken (the newest clean frame of each)
        self.frames_passed = 0        # frames that passed every check
        self.discarded_cycles = 0     # cycles whose clean frames were thrown away beside a faulty one
        self.faults = 0
        self.format_faults = self.crc_faults = self.time_faults = self.counter_faults = self.range_faults = 0
        self.rate_faults = self.plaus_faults = self.plaus_events = 0
        self.auth_faults = self.freshness_faults = 0
        self.timeout_events = self.stall_events = 0
        # "happened since the last status frame" flags (SAVGS_STATUS / SAVGS_DIAG fault bits)
        self.window_timeout = self.window_crc = self.window_counter = self.window_range = False
        self.window_format = self.window_rate = self.window_plaus = self.window_drive = False
        self.window_auth = False

    def clear_window(self) -> None:
        self.window_timeout = self.window_crc = self.window_counter = self.window_range = False
        self.window_format = self.window_rate = self.window_plaus = self.window_drive = False
        self.window_auth = False

    def counts(self) -> dict[str, Any]:
        return {"accepted": self.frames_accepted, "passed": self.frames_passed, "faults": self.faults,
                "format": self.format_faults, "crc": self.crc_faults, "time": self.time_faults,
                "counter": self.counter_faults, "range": self.range_faults, "rate": self.rate_faults,
                "plausibility": self.plaus_faults, "plausibility_events": self.plaus_events,
                "discarded_cycles": self.discarded_cycles, "timeouts": self.timeout_events,
                "own_stall_timeouts": self.stall_events, "latched": self.latched, "valid": self.valid,
                **({"auth": self.auth_faults, "freshness": self.freshness_faults} if self.auth is not None else {})}


class InputValidity:
    """Validity of all configured inputs; ``ingest`` each frame, then ``update`` once per cycle."""

    def __init__(self, codec: Codec, inputs: Mapping[str, InputConfig], config: ValidityConfig,
                 source: str = "<daemon config>", field: str = "ecu.inputs",
                 rules: Mapping[str, tuple[CompiledRule, ...]] | None = None,
                 own: OwnFrameWatch | None = None, secoc: SecOc | None = None) -> None:
        self._codec = codec
        self._config = config
        states = []
        for name, cfg in inputs.items():
            if name not in codec.frames:
                raise ConfigError(source, f"{field}.{name}",
                                  f"no such frame in {codec.source} (known: {', '.join(codec.frames)})")
            spec = codec.frames[name]
            if not spec.cycle_time_s:
                raise ConfigError(source, f"{field}.{name}",
                                  f"frame has no GenMsgCycleTime in {codec.source}: its timeout is undefined")
            states.append(InputState(name, spec.frame_id, cfg.timeout_periods * spec.cycle_time_s,
                                     config.max_delta_counter, spec.e2e.counter_modulo,
                                     FrameRateCheck(spec.cycle_time_s, config.rate_burst_frames),
                                     (rules or {}).get(name, ()), auth_check(secoc, spec.frame_id)))
        if not states:
            raise ConfigError(source, field, "no input frames configured")
        self.inputs: tuple[InputState, ...] = tuple(states)
        self.by_name: Mapping[str, InputState] = {s.name: s for s in states}
        self._by_id = {s.frame_id: s for s in states}
        self._error_limit = config.error_limit
        self._recover_level = config.error_recover_level
        self._future_tol_s = config.future_tolerance_s
        self.own = own
        self.foreign_frames = 0
        self.malformed = 0
        self.all_valid = False
        self.own_stall = False     # set by the cycle: inputs that are not fresh now are the ECU's own stall

    def ingest(self, msg: can.Message, now_s: float) -> bool:
        """Check one received frame against cycle time ``now_s``; True if it passed every check
        (it is then this cycle's candidate of its ID, used by ``update`` unless another frame of
        the ID fails in the same cycle). Never raises on bus input."""
        try:
            state = self._by_id.get(msg.arbitration_id)
        except (AttributeError, TypeError):
            self.malformed += 1
            return False
        if state is None:
            own = self.own
            if own is None or not own.check(msg):
                self.foreign_frames += 1
            return False
        try:
            decoded = self._codec.decode(msg)
            timestamp_s = float(msg.timestamp)
        except Exception:  # a malformed object on the bus path must not stop the cycle
            self.malformed += 1
            state.format_faults += 1
            state.window_format = True
            self._fault(state)
            return False
        if decoded.error is not None:
            state.format_faults += 1
            state.window_format = True
            self._fault(state)
            return False
        if not decoded.crc_ok:
            state.crc_faults += 1
            state.window_crc = True
            self._fault(state)
            return False
        if (not math.isfinite(timestamp_s) or timestamp_s > now_s + self._future_tol_s
                or timestamp_s < state.seen_timestamp_s):
            state.time_faults += 1
            self._fault(state)
            return False
        auth = state.auth
        if auth is not None:
            verdict_auth = auth.check(msg.data, timestamp_s)
            if verdict_auth is not AuthVerdict.OK:
                if verdict_auth is AuthVerdict.MAC_FAIL:
                    state.auth_faults += 1
                else:
                    state.freshness_faults += 1
                state.window_auth = True
                self._fault(state)
                return False
        gap_s = timestamp_s - state.seen_timestamp_s
        state.seen_timestamp_s = timestamp_s
        if gap_s > state.timeout_s:
            state.alive.reset()
        verdict = state.alive.check(decoded.counter)
        rate = state.rate
        if rate is not None and not rate.take(timestamp_s):   # after the counter: a burst is one fault each
            state.rate_faults += 1
            state.window_rate = True
            self._fault(state)
            return False
        if verdict is CounterVerdict.SYNC:   # first frame, or first after a timeout: never used
            return False
        if verdict is CounterVerdict.REPEATED or verdict is CounterVerdict.WRONG_SEQUENCE:
            state.counter_faults += 1
            state.window_counter = True
            self._fault(state)
            return False
        if decoded.out_of_range:
            state.range_faults += 1
            state.window_range = True
            self._fault(state)
            return False
        signals = decoded.signals
        degraded = False
        if state.rules:
            last = state.signals
            dt_s = timestamp_s - state.timestamp_s
            # the rule of daemon.plausibility, unrolled: this runs for every frame of a ruled ID
            for sig, lo, hi, max_rate, tol, bad, reaction, drive in state.rules:
                v = signals[sig]
                if lo <= v <= hi and v != bad and (last is None or max_rate == INF
                                                   or abs(v - last[sig]) <= max_rate * dt_s + tol):
                    continue
                if drive:
                    state.window_drive = True
                else:
                    state.window_plaus = True
                if reaction is Reaction.REJECT:
                    state.plaus_faults += 1
                    self._fault(state)
                    return False
                state.plaus_events += 1
                if reaction is Reaction.DEGRADE:
                    degraded = True
        if verdict is CounterVerdict.LOST:   # used, but frames were lost in between: a health fault
            self._count_fault(state)
        state.pending = signals
        state.pending_ts = timestamp_s
        state.pending_degraded = degraded
        state.frames_passed += 1
        return True

    def _count_fault(self, state: InputState) -> None:
        state.faults += 1
        if state.error_count < self._error_limit:
            state.error_count += 1
        if state.error_count >= self._error_limit:
            state.latched = True

    def _fault(self, state: InputState) -> None:
        state.cycle_fault = True
        self._count_fault(state)

    def update(self, now_s: float) -> bool:
        """Take each input's value of this cycle (module docstring), then evaluate every input at
        cycle time ``now_s``; returns (and stores) whether all inputs are valid."""
        all_valid = True
        earliest_age_s = -self._future_tol_s
        stall = self.own_stall
        for state in self.inputs:
            if state.cycle_fault:
                if state.pending is not None:
                    state.discarded_cycles += 1
                state.cycle_fault = False
                state.pending = None
            elif state.pending is not None:
                state.signals = state.pending
                state.timestamp_s = state.pending_ts
                state.degraded = state.pending_degraded
                state.pending = None
                state.frames_accepted += 1
                if state.error_count > 0:
                    state.error_count -= 1
                if state.latched and state.error_count <= self._recover_level:
                    state.latched = False
            age_s = now_s - state.timestamp_s
            # a negative age beyond the tolerance (the clock stepped back) is not fresh either
            fresh = state.signals is not None and earliest_age_s <= age_s <= state.timeout_s
            if not fresh:
                if not state.timed_out:
                    if stall:
                        state.stall_events += 1
                        state.stall_timed_out = True
                    else:
                        state.timeout_events += 1
                elif state.stall_timed_out and not stall:
                    state.stall_timed_out = False   # still silent after the ECU's stall: its own timeout
                    state.timeout_events += 1
                state.timed_out = True
                if not stall:
                    state.window_timeout = True
            else:
                state.timed_out = state.stall_timed_out = False
            state.valid = fresh and not state.latched and not state.degraded
            all_valid = all_valid and state.valid
        self.all_valid = all_valid
        return all_valid

    def newest_timestamp_s(self) -> float:
        """Newest bus timestamp among the inputs' accepted values (NaN if none)."""
        newest = math.nan
        for state in self.inputs:
            ts = state.timestamp_s
            if ts == ts and not ts <= newest:  # ts not NaN and (newest NaN or ts > newest)
                newest = ts
        return newest

    def clear_window(self) -> None:
        for state in self.inputs:
            state.clear_window()

    def counts(self) -> dict[str, Any]:
        out: dict[str, Any] = {"inputs": {s.name: s.counts() for s in self.inputs},
                               "foreign_frames": self.foreign_frames, "malformed": self.malformed}
        if self.own is not None:
            out["own_frames"] = self.own.counts()
        return out


class CornerInputs(NamedTuple):
    """One corner's inputs at a cycle."""

    corner: str
    valid: bool                       # every input frame valid, no drive fault (where configured)
    drive_fault: bool                 # the drive reported a fault in a valid frame
    values: ControlInputs | None      # None unless every input frame has an accepted value


class _CornerReader:
    __slots__ = ("frames", "name", "roles")

    def __init__(self, wiring: CornerWiring, by_name: Mapping[str, InputState]) -> None:
        self.name = wiring.name
        self.frames = tuple(by_name[f] for f in wiring.input_frames)
        # (input state, signal) per role, in ControlInputs order, then the drive-fault flag
        self.roles = tuple((by_name[ref.frame], ref.signal) for ref in wiring.inputs.values())


class InputAdapter:
    """Frames in, ``CornerInputs`` per corner out (module docstring)."""

    def __init__(self, codec: Codec, network: Network, inputs: Mapping[str, InputConfig],
                 validity: ValidityConfig, *, drive_fault_is_invalid: bool, source: str,
                 rules: Mapping[str, tuple[CompiledRule, ...]] | None = None,
                 own: OwnFrameWatch | None = None, secoc: SecOc | None = None) -> None:
        self.validity = InputValidity(codec, inputs, validity, source, "ecu.inputs", rules, own, secoc)
        self._readers = tuple(_CornerReader(c, self.validity.by_name) for c in network.corners)
        self._drive_fault_invalid = drive_fault_is_invalid
        self.ingest = self.validity.ingest
        self.newest_timestamp_s = self.validity.newest_timestamp_s
        self.drive_fault_cycles = 0

    def read(self, now_s: float) -> tuple[CornerInputs, ...]:
        """Every corner's inputs at cycle time ``now_s`` (after this cycle's ``ingest`` calls)."""
        self.validity.update(now_s)
        out = []
        for r in self._readers:
            valid = complete = True
            for s in r.frames:   # plain loops: this runs every cycle
                if not s.valid:
                    valid = False
                if s.signals is None:
                    complete = False
            values = None
            fault = False
            if complete:
                (sa, s0), (ua, u0), (da, d0), (aa, a0), (fa, f0) = r.roles
                values = ControlInputs(sa.signals[s0], ua.signals[u0], da.signals[d0], aa.signals[a0])
                fault = not fa.timed_out and not fa.latched and bool(fa.signals[f0])
            if fault:
                fa.window_drive = True
            if fault and self._drive_fault_invalid:
                self.drive_fault_cycles += 1
                valid = False
            out.append(CornerInputs(r.name, valid, fault, values))
        return tuple(out)

    @property
    def frames(self) -> tuple[InputState, ...]:
        return self.validity.inputs

