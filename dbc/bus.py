"""Build the python-can bus every process talks on, from config/bus.yaml.

One job: read config/bus.yaml (classic CAN) or config/bus_full.yaml (CAN FD, with the data
phase's bit rate) into frozen dataclasses (common.config: a mistake names file and field) and
open ``can.Bus(interface=..., fd=..., **options)`` for one of the three supported interfaces —
``socketcan`` (vcan0, the real target; FD needs ``ip link set vcan0 mtu 72``),
``udp_multicast`` (only inside a lo-only network namespace) or ``virtual`` (in-process SIL) —
DESIGN.md §5, §7. Anything that stops the bus from opening (unknown interface, vcan0 absent or
down, a kernel without AF_CAN, a missing serialiser package) becomes one ``BusSetupError``
line, never a traceback.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import can

from common.config import bounded, load_yaml
from common.paths import config_file

DEFAULT_BUS_PATH = config_file("bus.yaml")
SYS_CLASS_NET = Path("/sys/class/net")
IFF_UP = 0x1          # <linux/if.h>: interface administratively up
PORT_MAX = 65535
HOP_LIMIT_MAX = 255

Interface = Literal["socketcan", "udp_multicast", "virtual"]
INTERFACES: tuple[str, ...] = ("socketcan", "udp_multicast", "virtual")


class BusSetupError(RuntimeError):
    """The bus cannot be opened; the message is one line saying why and what to do."""


@dataclass(frozen=True)
class SocketcanOptions:
    channel: str
    receive_own_messages: bool = False
    local_loopback: bool = True


@dataclass(frozen=True)
class UdpMulticastOptions:
    channel: str
    port: int = bounded(gt=0, le=PORT_MAX)
    hop_limit: int = bounded(ge=1, le=HOP_LIMIT_MAX, default=1)
    receive_own_messages: bool = False


@dataclass(frozen=True)
class VirtualOptions:
    channel: str
    receive_own_messages: bool = False
    preserve_timestamps: bool = False


@dataclass(frozen=True)
class BusConfig:
    """config/bus.yaml."""

    bitrate: int = bounded(gt=0, unit="bit/s")
    interface: Interface = "socketcan"
    fd: bool = False
    data_bitrate: int | None = None   # bit/s of the CAN FD data phase; only with fd, >= bitrate
    vcan_txqueuelen: int = bounded(gt=0, default=1000)   # applied by the launcher, not by python-can
    socketcan: SocketcanOptions | None = None
    udp_multicast: UdpMulticastOptions | None = None
    virtual: VirtualOptions | None = None

    def __post_init__(self) -> None:
        if self.fd and (self.data_bitrate is None or self.data_bitrate < self.bitrate):
            raise ValueError(f"fd: true needs data_bitrate >= bitrate ({self.bitrate} bit/s), got {self.data_bitrate}")
        if not self.fd and self.data_bitrate is not None:
            raise ValueError("data_bitrate is only meaningful with fd: true")
        if getattr(self, self.interface) is None:
            raise ValueError(f"interface {self.interface} selected but the file has no '{self.interface}:' "
                             "option block")


def load_bus_config(path: str | Path = DEFAULT_BUS_PATH) -> BusConfig:
    """Read config/bus.yaml; ``ConfigError`` names the file and the field."""
    return load_yaml(BusConfig, path)


def bus_kwargs(config: BusConfig, interface: str | None = None) -> dict[str, Any]:
    """The keyword arguments of ``can.Bus`` for ``interface`` (default: the configured one)."""
    name = config.interface if interface is None else interface
    if name not in INTERFACES:
        raise BusSetupError(f"unknown bus interface {name!r} (supported: {', '.join(INTERFACES)})")
    options = getattr(config, name)
    if options is None:
        raise BusSetupError(f"bus interface {name} has no '{name}:' option block in the bus config")
    return {"interface": name, "fd": config.fd, **vars(options)}


ECHOING_INTERFACES = frozenset({"udp_multicast"})   # multicast loopback: every sent frame comes back


def echoes_own_frames(config: BusConfig, interface: str | None = None) -> bool:
    """Whether a bus of ``config`` hands a sender its own frames back (DESIGN.md §7): always on
    udp_multicast, with ``receive_own_messages`` on socketcan and virtual."""
    kwargs = bus_kwargs(config, interface)
    return kwargs["interface"] in ECHOING_INTERFACES or bool(kwargs.get("receive_own_messages"))


def check_netdev(channel: str, sys_class_net: Path = SYS_CLASS_NET) -> None:
    """A SocketCAN channel must exist and be up; ``BusSetupError`` otherwise."""
    dev = sys_class_net / channel
    if not dev.exists():
        raise BusSetupError(
            f"CAN interface {channel} does not exist: create it with 'ip link add dev {channel} type vcan && "
            f"ip link set {channel} up' (needs the vcan kernel module), or use the isolated udp_multicast bus "
            "(DESIGN.md §7)")
    try:
        flags = int((dev / "flags").read_text().strip(), 0)
    except (OSError, ValueError):
        return  # cannot tell: let the socket say
    if not flags & IFF_UP:
        raise BusSetupError(f"CAN interface {channel} is down: run 'ip link set {channel} up'")


def open_bus(config: BusConfig, interface: str | None = None) -> can.BusABC:
    """Open the bus; every failure is a one-line ``BusSetupError``."""
    kwargs = bus_kwargs(config, interface)
    name = kwargs["interface"]
    if name == "socketcan":
        check_netdev(kwargs["channel"])
    if name == "virtual" and config.fd:
        # python-can's virtual bus ignores ``fd`` and reports its protocol from this argument
        # (it carries FD frames either way).
        kwargs["protocol"] = can.CanProtocol.CAN_FD
    try:
        return can.Bus(**kwargs)
    except can.CanInterfaceNotImplementedError as exc:
        raise BusSetupError(f"bus interface {name} is not available here: {exc}") from None
    except ImportError as exc:
        raise BusSetupError(f"bus interface {name} needs a missing package: {exc}") from None
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT:
            raise BusSetupError(f"this kernel has no SocketCAN (AF_CAN: {exc.strerror}); run inside ../shared/"
                                "tools/uml-vcan or use the isolated udp_multicast bus (DESIGN.md §7)") from None
        raise BusSetupError(f"cannot open {name} bus on {kwargs.get('channel')}: {exc}") from None
    except (can.CanError, ValueError, TypeError) as exc:
        raise BusSetupError(f"cannot open {name} bus on {kwargs.get('channel')}: {exc}") from None
