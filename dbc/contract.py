"""The wire contract per corner: which frame and signal carries each input and output.

One job: read config/network.yaml (the quarter car, classic CAN) or config/network_full.yaml
(the full car, CAN FD), resolve every "FRAME.Signal" reference against the DBC through the
codec, and give daemon, simulator and replay the same typed table — corners (FL, FR, RL, RR;
the quarter car is one) with their axle and their input, command and drive-status signals,
the ECU's input and output frames, the status frame's layout (and its diagnosis frame where the
status frame has no room for every cause bit) (and, where the file has it,
each corner's state signal), the bus config the network runs on (``bus:``, a file of the
config package; absent: config/bus.yaml) and, where the network authenticates its frames
(``secoc:``, ``dbc.secoc``), the key file and freshness time base with each authenticated input
frame's AuthFail status bit. Nothing else names a frame or signal. A wrong
reference is one ``ConfigError`` line naming the file and the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

from common.config import ConfigError, load_yaml
from common.paths import config_file, resolve_portable
from dbc.secoc import SecOcConfig

if TYPE_CHECKING:
    from collections.abc import Mapping

    from dbc.codec import Codec

DEFAULT_NETWORK_PATH = config_file("network.yaml")
FULL_NETWORK_PATH = config_file("network_full.yaml")
DEFAULT_BUS_FILE = "bus.yaml"
DEFAULT_BUS_PATH = config_file(DEFAULT_BUS_FILE)
DBC_DIR = Path(__file__).resolve().parent
CORNER_NAMES = ("FL", "FR", "RL", "RR")
INPUT_ROLES = ("sprung_acc_m_s2", "unsprung_acc_m_s2", "deflection_m", "sl_angle_rad", "drive_fault")
COMMAND_ROLES = ("mode", "sl_speed_cmd_rad_s", "sl_angle_cmd_rad")
DRIVE_STATUS_ROLES = ("sl_speed_rad_s", "enabled", "torque_limited", "power_limited", "speed_limited", "over_temp")
FAULT_PREFIXES = ("Timeout", "CrcFail", "CounterFail", "RangeFail")
# Per input frame, beside FAULT_PREFIXES: in the status frame or its diagnosis frame.
CAUSE_PREFIXES = ("FormatFail", "RateFail", "PlausFail")
# Per authenticated input frame of a network with ``secoc``: a MAC or freshness failure.
AUTH_PREFIX = "AuthFail"
# The ECU's own fault causes, one bit each for the whole network.
ECU_CAUSE_SIGNALS = ("DriveFault", "Masquerade", "Overrun", "OwnStall")
STATUS_TIMING_SIGNALS = ("WakeLateP99_us", "WakeLateMax_us", "SensorToCmdP99_us", "OverrunCount")
# Status signals taken from the scheduler's wall clock (timing summary, the Overrun cause bit): a
# replay of the log, which has no wall clock, cannot reproduce them.
WALL_CLOCK_SIGNALS = (*STATUS_TIMING_SIGNALS, "Overrun")


@dataclass(frozen=True)
class _CornerFile:
    axle: str
    inputs: dict[str, str]
    command: dict[str, str]
    drive_status: dict[str, str]


@dataclass(frozen=True)
class _StatusFile:
    frame: str
    state: str
    cmd_clamped: str
    input_suffix: dict[str, str]
    corner_state: dict[str, str] = field(default_factory=dict)
    diag_frame: str | None = None


@dataclass(frozen=True)
class _NetworkFile:
    dbc: str
    corners: dict[str, _CornerFile]
    status: _StatusFile
    bus: str = DEFAULT_BUS_FILE
    secoc: SecOcConfig | None = None


@dataclass(frozen=True)
class SignalRef:
    """One signal of one frame of the DBC."""

    frame: str
    signal: str

    def __str__(self) -> str:
        return f"{self.frame}.{self.signal}"


@dataclass(frozen=True)
class CornerWiring:
    """One corner: its name, its axle's design data key and its signals by role."""

    name: str
    axle: str
    inputs: Mapping[str, SignalRef]
    command: Mapping[str, SignalRef]
    drive_status: Mapping[str, SignalRef]

    @property
    def input_frames(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(ref.frame for ref in self.inputs.values()))


@dataclass(frozen=True)
class StatusLayout:
    """The ECU's status frame: state, clamp flag, one fault bit per (cause, input frame)."""

    frame: str
    state: SignalRef
    cmd_clamped: SignalRef
    fault_bits: Mapping[str, tuple[str, ...]]   # input frame -> its Timeout/CrcFail/CounterFail/RangeFail bits
    corner_state: Mapping[str, SignalRef] = field(default_factory=lambda: MappingProxyType({}))  # corner -> state
    # input frame -> its FormatFail/RateFail/PlausFail bits; ECU cause -> its bit (status or diag frame)
    cause_bits: Mapping[str, tuple[SignalRef, ...]] = field(default_factory=lambda: MappingProxyType({}))
    ecu_bits: Mapping[str, SignalRef] = field(default_factory=lambda: MappingProxyType({}))
    diag_frame: str | None = None    # a second status frame, sent right after the first (classic CAN: no room)
    auth_bits: Mapping[str, SignalRef] = field(default_factory=lambda: MappingProxyType({}))  # frame -> AuthFail

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame,) if self.diag_frame is None else (self.frame, self.diag_frame)


@dataclass(frozen=True)
class Network:
    """The resolved contract (module docstring)."""

    source: str
    dbc_path: Path
    corners: tuple[CornerWiring, ...]
    status: StatusLayout
    bus_path: Path = DEFAULT_BUS_PATH
    secoc: SecOcConfig | None = None     # None: no frame is authenticated
    secoc_key_path: Path | None = None   # the key file ``secoc.key_file`` names

    @property
    def input_frames(self) -> tuple[str, ...]:
        """Every frame the ECU reads, in first-use order over the corners."""
        return tuple(dict.fromkeys(f for c in self.corners for f in c.input_frames))

    @property
    def command_frames(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(ref.frame for c in self.corners for ref in c.command.values()))

    @property
    def output_frames(self) -> tuple[str, ...]:
        return (*self.command_frames, *self.status.frames)

    def corner(self, name: str) -> CornerWiring:
        for c in self.corners:
            if c.name == name:
                return c
        raise KeyError(name)


def network_dbc_path(path: str | Path = DEFAULT_NETWORK_PATH) -> Path:
    """The DBC a network file names (relative names are in the dbc package)."""
    raw = load_yaml(_NetworkFile, path)
    return _dbc_path(raw.dbc)


def _dbc_path(name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else DBC_DIR / p


def _ref(text: str, codec: Codec, source: str, field: str) -> SignalRef:
    frame, dot, signal = text.partition(".")
    if not dot or not frame or not signal:
        raise ConfigError(source, field, f"{text!r} is not FRAME.Signal")
    if frame not in codec.frames:
        raise ConfigError(source, field, f"no frame {frame} in {codec.source} (known: {', '.join(codec.frames)})")
    if signal not in codec.frames[frame].signal_names:
        raise ConfigError(source, field, f"frame {frame} of {codec.source} has no signal {signal} "
                          f"(signals: {', '.join(codec.frames[frame].signal_names)})")
    return SignalRef(frame, signal)


def _roles(given: Mapping[str, str], roles: tuple[str, ...], codec: Codec, source: str,
           field: str) -> Mapping[str, SignalRef]:
    unknown = sorted(set(given) - set(roles))
    if unknown:
        raise ConfigError(source, f"{field}.{unknown[0]}", f"unknown role (roles: {', '.join(roles)})")
    missing = [r for r in roles if r not in given]
    if missing:
        raise ConfigError(source, f"{field}.{missing[0]}", "missing")
    return MappingProxyType({r: _ref(given[r], codec, source, f"{field}.{r}") for r in roles})


def resolve_network(codec: Codec, path: str | Path = DEFAULT_NETWORK_PATH) -> Network:
    """The contract of ``path`` checked against ``codec`` (which must be the DBC it names or
    one with the same frames)."""
    source = str(path)
    raw = load_yaml(_NetworkFile, path)
    if not raw.corners:
        raise ConfigError(source, "corners", "no corner configured")
    corners = []
    for name, c in raw.corners.items():
        if name not in CORNER_NAMES:
            raise ConfigError(source, f"corners.{name}", f"unknown corner (corners: {', '.join(CORNER_NAMES)})")
        field = f"corners.{name}"
        corners.append(CornerWiring(name, c.axle, _roles(c.inputs, INPUT_ROLES, codec, source, f"{field}.inputs"),
                                    _roles(c.command, COMMAND_ROLES, codec, source, f"{field}.command"),
                                    _roles(c.drive_status, DRIVE_STATUS_ROLES, codec, source,
                                           f"{field}.drive_status")))
    st = raw.status
    if st.frame not in codec.frames:
        raise ConfigError(source, "status.frame", f"no frame {st.frame} in {codec.source}")
    inputs = tuple(dict.fromkeys(f for c in corners for f in c.input_frames))
    missing = [f for f in inputs if f not in st.input_suffix]
    if missing:
        raise ConfigError(source, f"status.input_suffix.{missing[0]}", "missing (every input frame needs its bits)")
    have = set(codec.frames[st.frame].signal_names)
    bits = {}
    for frame, suffix in st.input_suffix.items():
        names = tuple(f"{p}{suffix}" for p in FAULT_PREFIXES)
        lacking = [n for n in (*names, *STATUS_TIMING_SIGNALS) if n not in have]
        if lacking:
            raise ConfigError(source, f"status.input_suffix.{frame}", f"frame {st.frame} of {codec.source} has no "
                              f"signal {lacking[0]}")
        bits[frame] = names
    names = [c.name for c in corners]
    unknown = [c for c in st.corner_state if c not in names]
    if unknown:
        raise ConfigError(source, f"status.corner_state.{unknown[0]}", f"not a configured corner ({', '.join(names)})")
    if st.corner_state and len(st.corner_state) != len(names):
        lacking = next(c for c in names if c not in st.corner_state)
        raise ConfigError(source, f"status.corner_state.{lacking}", "missing (every corner or none)")
    corner_state = {c: _ref(st.corner_state[c], codec, source, f"status.corner_state.{c}") for c in names
                    if c in st.corner_state}
    if st.diag_frame is not None and st.diag_frame not in codec.frames:
        raise ConfigError(source, "status.diag_frame", f"no frame {st.diag_frame} in {codec.source}")
    status_frames = (st.frame,) if st.diag_frame is None else (st.frame, st.diag_frame)

    def status_bit(name: str, field: str) -> SignalRef:
        for f in status_frames:
            if name in codec.frames[f].signal_names:
                return SignalRef(f, name)
        raise ConfigError(source, field, f"no signal {name} in {' or '.join(status_frames)} of {codec.source}")

    cause_bits = {frame: tuple(status_bit(f"{p}{suffix}", f"status.input_suffix.{frame}") for p in CAUSE_PREFIXES)
                  for frame, suffix in st.input_suffix.items()}
    ecu_bits = {n: status_bit(n, "status.diag_frame" if st.diag_frame else "status.frame") for n in ECU_CAUSE_SIGNALS}
    auth_bits = {}
    key_path = None
    if raw.secoc is not None:
        command_frames = tuple(dict.fromkeys(ref.frame for c in corners for ref in c.command.values()))
        authenticated = [f for f in (*command_frames, *inputs) if codec.frames[f].secoc_reserved is not None]
        if not authenticated:
            raise ConfigError(source, "secoc", f"no command or input frame of {codec.source} reserves SecOC bytes")
        auth_bits = {f: status_bit(f"{AUTH_PREFIX}{st.input_suffix[f]}", f"status.input_suffix.{f}")
                     for f in inputs if codec.frames[f].secoc_reserved is not None}
        key_path = resolve_portable(raw.secoc.key_file)
    layout = StatusLayout(st.frame, _ref(st.state, codec, source, "status.state"),
                          _ref(st.cmd_clamped, codec, source, "status.cmd_clamped"), MappingProxyType(bits),
                          MappingProxyType(corner_state), MappingProxyType(cause_bits), MappingProxyType(ecu_bits),
                          st.diag_frame, MappingProxyType(auth_bits))
    bus_path = config_file(raw.bus)
    if not bus_path.is_file():
        raise ConfigError(source, "bus", f"no bus config {bus_path}")
    return Network(source, _dbc_path(raw.dbc), tuple(corners), layout, bus_path, raw.secoc, key_path)


RATE_RTOL = 1e-9


def control_rate_hz(codec: Codec, network: Network) -> float:
    """The control rate, set once: the GenMsgCycleTime of the ECU's command frames. Every
    input frame must be sent at the same cycle time (the ECU samples each input every cycle)."""
    frames = (*network.command_frames, *network.input_frames)
    cycle = codec.frames[frames[0]].cycle_time_s
    for f in frames:
        c = codec.frames[f].cycle_time_s
        if not c or not math.isclose(c, cycle or 0.0, rel_tol=RATE_RTOL):
            raise ConfigError(codec.source, f"{f}.GenMsgCycleTime", f"{c} s; every command and input frame of "
                              f"{network.source} must have the control period ({cycle} s of {frames[0]})")
    assert cycle is not None
    return 1.0 / cycle


def load_contract(path: str | Path = DEFAULT_NETWORK_PATH) -> tuple[Codec, Network]:
    """The codec of the DBC the network file names, and the resolved network."""
    from dbc.codec import load_codec

    codec = load_codec(network_dbc_path(path))
    return codec, resolve_network(codec, path)


CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"


def write_dbc_at_period(src: str | Path, dst: str | Path, period_s: float) -> Path:
    """A copy of the DBC ``src`` whose every-cycle frames (those at its fastest GenMsgCycleTime)
    carry ``period_s``: the same contract at another control rate (other frames, such as the
    status heartbeat, keep theirs). Through cantools' model, written atomically; the cycle-time
    attribute becomes FLOAT where the period is not a whole number of ms."""
    import cantools
    from cantools.database.can.formats.dbc import DbcAttributeDefinition

    from common.atomic import write_text

    db = cantools.database.load_file(str(src), database_format="dbc", strict=True)
    fastest_ms = min(m.cycle_time for m in db.messages if m.cycle_time)
    new_ms = period_s * 1000.0
    if not math.isclose(new_ms, round(new_ms), rel_tol=RATE_RTOL):
        old = db.dbc.attribute_definitions[CYCLE_TIME_ATTRIBUTE]
        db.dbc.attribute_definitions[CYCLE_TIME_ATTRIBUTE] = DbcAttributeDefinition(
            old.name, default_value=old.default_value, kind=old.kind, type_name="FLOAT",
            minimum=old.minimum, maximum=old.maximum)
    else:
        new_ms = round(new_ms)
    for m in db.messages:
        if m.cycle_time and math.isclose(m.cycle_time, fastest_ms, rel_tol=RATE_RTOL):
            m.cycle_time = new_ms
    write_text(dst, db.as_dbc_string())
    return Path(dst)
