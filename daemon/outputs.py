"""Write: typed corner commands -> command frames; the ECU's state and diagnosis -> status frame.

One job: the output adapter of the ECU cycle (openpilot's CarController, ros2_control's
write). Each corner's ``CornerCommand`` fills its roles (``dbc.contract``: mode, SL speed,
SL angle) in its command frame; frames shared by several corners are filled by all of them
and sent once. The status frame carries the ECU state, one fault bit per cause and input
frame (set when it happened since the last status frame), the clamp flag and the timing
figures of the last window, saturated to their DBC range; the ECU's own causes (DriveFault,
Masquerade, Overrun, OwnStall) and the inputs' FormatFail/RateFail/PlausFail bits go in the
status frame or, where the contract has one (classic CAN: no room), its diagnosis frame sent
right after it; a network with SecOC has an AuthFail bit per authenticated input frame. Every frame
goes through one ``dbc.e2e.E2ESender`` (alive counters per frame; with SecOC, the freshness values
and authenticators of ``dbc.secoc``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import can

from daemon.corner import CornerCommand
from daemon.inputs import InputState
from daemon.state import State
from daemon.timing import NO_STATUS_TIMING, StatusTiming
from dbc.codec import Codec
from dbc.contract import STATUS_TIMING_SIGNALS, Network
from dbc.e2e import E2ESender
from dbc.secoc import SecOc

SIG_WAKE_P99, SIG_WAKE_MAX, SIG_S2C_P99, SIG_OVERRUNS = STATUS_TIMING_SIGNALS


class StatusTimingSource(Protocol):
    """Anything with the compact timing summary of the last window (daemon.timing.CycleTiming)."""

    @property
    def status(self) -> StatusTiming: ...


class OutputAdapter:
    """``CornerCommand``s in, command and status frames out (module docstring)."""

    def __init__(self, codec: Codec, network: Network, inputs: Sequence[InputState],
                 timing: StatusTimingSource | None, secoc: SecOc | None = None) -> None:
        self._sender = E2ESender(codec, secoc.sender() if secoc is not None else None)
        self._timing = timing
        self._frames = {f: dict.fromkeys(codec.frames[f].signal_names, 0) for f in network.command_frames}
        self._frame_items = tuple(self._frames.items())
        # per corner, in the network's order: (frame signals, signal name) of mode, speed and angle
        roles = ("mode", "sl_speed_cmd_rad_s", "sl_angle_cmd_rad")
        self._slots = tuple(tuple((self._frames[c.command[r].frame], c.command[r].signal) for r in roles)
                            for c in network.corners)
        layout = network.status
        self._status_frame = layout.frame
        self._status = dict.fromkeys(codec.frames[layout.frame].signal_names, 0)
        self._diag_frame = layout.diag_frame
        self._diag = dict.fromkeys(codec.frames[layout.diag_frame].signal_names, 0) if layout.diag_frame else {}
        frames = {layout.frame: self._status, **({layout.diag_frame: self._diag} if layout.diag_frame else {})}
        self._state_sig, self._clamped_sig = layout.state.signal, layout.cmd_clamped.signal
        self._bits = tuple((s, layout.fault_bits[s.name]) for s in inputs)
        # (signals dict, name) of each input's FormatFail/RateFail/PlausFail bits, and of the ECU causes
        self._cause_bits = tuple((s, tuple((frames[r.frame], r.signal) for r in layout.cause_bits[s.name]))
                                 for s in inputs)
        self._ecu_bits = tuple((frames[r.frame], r.signal) for r in layout.ecu_bits.values())
        self._auth_bits = tuple((s, frames[layout.auth_bits[s.name].frame], layout.auth_bits[s.name].signal)
                                for s in inputs if s.name in layout.auth_bits)
        self._last_overruns = 0
        ranges = codec.frames[layout.frame].ranges
        self._status_max = {sig: ranges[sig][1] for sig in (SIG_WAKE_P99, SIG_WAKE_MAX, SIG_S2C_P99)}
        self._overrun_modulo = int(ranges[SIG_OVERRUNS][1]) + 1
        self.commands_built = 0
        self.status_built = 0

    def commands(self, now_s: float, commands: Sequence[CornerCommand]) -> list[can.Message]:
        """One frame per command frame, filled from every corner that maps into it (``commands``
        in the network's corner order)."""
        for k, cmd in enumerate(commands):
            (mode, mode_sig), (speed, speed_sig), (angle, angle_sig) = self._slots[k]
            mode[mode_sig] = int(cmd.state)
            speed[speed_sig] = cmd.sl_speed_cmd_rad_s
            angle[angle_sig] = cmd.sl_angle_cmd_rad
        encode = self._sender.encode
        out = []
        for frame, signals in self._frame_items:
            out.append(encode(frame, signals, now_s))
        self.commands_built += 1
        return out

    def status(self, now_s: float, state: State, clamped: bool, *, masquerade: bool = False,
               own_stall: bool = False) -> list[can.Message]:
        """The status frame (and the diagnosis frame, where the contract has one); clears the
        inputs' "since the last status" fault flags."""
        st = self._status
        st[self._state_sig] = int(state)
        drive = False
        for inp, (timeout, crc, counter, rng) in self._bits:
            st[timeout] = int(inp.window_timeout)
            st[crc] = int(inp.window_crc)
            st[counter] = int(inp.window_counter)
            st[rng] = int(inp.window_range)
        for inp, auth_d, auth in self._auth_bits:   # before the cause loop clears the window
            auth_d[auth] = int(inp.window_auth)
        for inp, ((fmt_d, fmt), (rate_d, rate), (plaus_d, plaus)) in self._cause_bits:
            fmt_d[fmt] = int(inp.window_format)
            rate_d[rate] = int(inp.window_rate)
            plaus_d[plaus] = int(inp.window_plaus)
            drive = drive or inp.window_drive
            inp.clear_window()
        st[self._clamped_sig] = int(clamped)
        timing = self._timing.status if self._timing is not None else NO_STATUS_TIMING
        overruns = getattr(self._timing, "overruns", timing.overrun_count)   # live count, not the last window's
        overrun = overruns != self._last_overruns
        self._last_overruns = overruns
        for (d, sig), bit in zip(self._ecu_bits, (drive, masquerade, overrun, own_stall), strict=True):
            d[sig] = int(bit)
        top = self._status_max
        st[SIG_WAKE_P99] = min(max(timing.wake_late_p99_us, 0.0), top[SIG_WAKE_P99])
        st[SIG_WAKE_MAX] = min(max(timing.wake_late_max_us, 0.0), top[SIG_WAKE_MAX])
        st[SIG_S2C_P99] = min(max(timing.sensor_to_cmd_p99_us, 0.0), top[SIG_S2C_P99])
        st[SIG_OVERRUNS] = timing.overrun_count % self._overrun_modulo
        out = [self._sender.encode(self._status_frame, st, now_s)]
        if self._diag_frame is not None:
            out.append(self._sender.encode(self._diag_frame, self._diag, now_s))
        self.status_built += 1
        return out
