"""SecOC-style authentication of the wire's frames (AUTOSAR SecOC profile 1: 24-bit truncated CMAC,
8-bit truncated freshness value), sender and checker.

One job: the authenticator of every frame whose DBC entry reserves bytes for it (``SecOCReservedByte``,
``SecOCReservedLength`` = 4: the FD network's command and corner frames, DESIGN.md §5), under one
AES-128 key per network (the ``secoc`` section of the network file, ``dbc.contract``).

- Authenticator: byte ``SecOCReservedByte`` holds the low 8 bits of the freshness value (FV), the
  next 3 bytes the 3 most significant bytes of AES-128-CMAC (``cryptography``, NIST SP 800-38B) over
  the data ID (2 bytes, big endian) ‖ the frame's bytes without its E2E CRC and without the
  authenticator ‖ the full 64-bit FV (big endian). The E2E CRC is computed last, over the
  authenticated frame: a receiver checks the cheap CRC first, then the MAC.
- Freshness: a monotonic counter of the network's time base, ``floor(t / freshness_tick_s)``
  (t: the sender's clock, the one that stamps its frames; 1 ms = the control period); a sender
  never repeats or lowers it (``max(tick, last + 1)``: frames sent in one tick count on). So no
  FV is ever used twice, across sender restarts too, without non-volatile storage.
- Check (``AuthCheck``, per received frame ID): the full FV is rebuilt from the 8 bits and the
  frame's bus timestamp (the candidate with those low bits nearest to the receiver's tick); the
  frame is authentic if the MAC matches for that FV, and fresh if the FV is newer than the last
  accepted one of the ID and within ``acceptance_window_s`` of the bus timestamp.
- Resync rule: the high bits come from the receiver's own time base on every frame, so losing any
  number of frames, or a restart of either side, needs no resync exchange; what it needs is the two
  clocks within ``acceptance_window_s`` (one host in SIL/HIL; a time-synchronised vehicle network
  otherwise). The last accepted FV is kept in RAM; after a receiver restart a frame recorded within
  the window before it could be replayed once — the window bounds that.

A replayed frame (an old frame sent again, even with a valid CRC and an alive counter that fits, as
256 frames later at 1 kHz) fails: its MAC was made for its own FV, the receiver rebuilds today's.
Key files: one hex string (32 digits, ``#`` comments), refused when group- or world-readable or of
another length; ``create_key`` writes a new random one with mode 0600 (``savgs keygen``).

Imports only the leaf packages (DESIGN.md §2).
"""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from common.atomic import write_text
from common.config import ConfigError, bounded
from common.keyfile import read_hex_key

if TYPE_CHECKING:
    from dbc.codec import Codec
    from dbc.contract import Network

KEY_BYTES = 16                 # AES-128
FV_BYTES = 1                   # SecOC profile 1: 8-bit truncated freshness value
MAC_BYTES = 3                  # ... and 24-bit truncated MAC
AUTHENTICATOR_BYTES = FV_BYTES + MAC_BYTES
FV_MODULO = 1 << (8 * FV_BYTES)
FULL_FV_BYTES = 8
DATA_ID_BYTES = 2
KEY_MODE = 0o600
LOOSE_MODE_BITS = stat.S_IRWXG | stat.S_IRWXO
KEYGEN_HINT = "create one with `savgs keygen {path}`"


@dataclass(frozen=True)
class SecOcConfig:
    """``secoc`` section of a network file: which key, the freshness time base and its window."""

    key_file: str
    freshness_tick_s: float = bounded(gt=0, unit="s")
    acceptance_window_s: float = bounded(gt=0, unit="s")

    def __post_init__(self) -> None:
        # the 8 FV bits must name one tick inside the window: half the wrap on either side
        if self.acceptance_window_s >= FV_MODULO / 2 * self.freshness_tick_s:
            raise ValueError(f"acceptance_window_s {self.acceptance_window_s} must be < {FV_MODULO // 2} "
                             f"freshness ticks ({FV_MODULO / 2 * self.freshness_tick_s:g} s): the 8-bit "
                             "freshness value wraps every 256 ticks")


def load_key(path: str | Path) -> bytes:
    """The AES-128 key of a key file (module docstring); ``ConfigError`` naming the file otherwise."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise ConfigError(str(p), "", f"no SecOC key file: {KEYGEN_HINT.format(path=p)}") from None
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read the SecOC key file: {exc.strerror}") from None
    if mode & LOOSE_MODE_BITS:
        raise ConfigError(str(p), "", f"SecOC key file is group- or world-accessible (mode "
                          f"{stat.S_IMODE(mode):04o}): refused; chmod 600 {p}")
    key = read_hex_key(p, "SecOC key")
    if len(key) != KEY_BYTES:
        raise ConfigError(str(p), "", f"SecOC key is {len(key)} bytes, AES-128 needs {KEY_BYTES} "
                          f"({2 * KEY_BYTES} hex digits)")
    return key


def create_key(path: str | Path) -> Path:
    """A new random key file at ``path`` (mode 0600, written atomically); refuses to overwrite one."""
    p = Path(path)
    if p.exists():
        raise ConfigError(str(p), "", "a key file exists already: remove it first to replace the key")
    write_text(p, f"# SecOC AES-128 key (dbc/secoc.py); keep it private\n{os.urandom(KEY_BYTES).hex()}\n",
               permissions=KEY_MODE)
    return p


class AuthVerdict(IntEnum):
    """What the check says about one received frame."""

    OK = 0
    MAC_FAIL = 1     # not made with the key for the FV rebuilt from the bus time (forged, replayed, too late)
    NOT_FRESH = 2    # authentic, but its FV is not newer than the last accepted one (a replay in the window)


@dataclass(frozen=True, slots=True)
class _Layout:
    crc_bytes: int
    first: int
    end: int
    data_id: int
    data_id_bytes: bytes   # big endian, the MAC's first input


class SecOc:
    """The key and the authenticated frames of one network (module docstring)."""

    def __init__(self, codec: Codec, config: SecOcConfig, key: bytes) -> None:
        self._cmac = CMAC(algorithms.AES(key))
        self.tick_s = config.freshness_tick_s
        self.window_ticks = config.acceptance_window_s / config.freshness_tick_s
        layouts: dict[int, _Layout] = {}
        for spec in codec.frames.values():
            if spec.secoc_reserved is None:
                continue
            first, length = spec.secoc_reserved
            if length != AUTHENTICATOR_BYTES:
                raise ConfigError(codec.source, f"{spec.name}.SecOCReservedLength",
                                  f"{length} bytes; SecOC profile 1 needs {AUTHENTICATOR_BYTES}")
            data_id = spec.data_ids[0]
            layouts[spec.frame_id] = _Layout(spec.e2e.crc_bytes, first, first + length, data_id,
                                             data_id.to_bytes(DATA_ID_BYTES, "big"))
        self._layouts = layouts
        self.frame_ids = frozenset(layouts)   # the frames this network authenticates
        self._e2e = {spec.frame_id: spec.e2e for spec in codec.frames.values() if spec.frame_id in layouts}

    def tick(self, timestamp_s: float) -> int:
        return math.floor(timestamp_s / self.tick_s)

    def mac(self, frame_id: int, data: bytes | bytearray, fv: int) -> bytes:
        """The truncated MAC of frame ``frame_id``'s ``data`` under the full freshness value ``fv``."""
        lay = self._layouts[frame_id]
        c = self._cmac.copy()   # the keyed context: no key schedule per frame
        c.update(b"".join((lay.data_id_bytes, data[lay.crc_bytes:lay.first], data[lay.end:],
                           fv.to_bytes(FULL_FV_BYTES, "big"))))
        return c.finalize()[:MAC_BYTES]

    def protect(self, frame_id: int, data: bytes, fv: int) -> bytes:
        """``data`` (E2E-protected, authenticator bytes 0) with its authenticator for ``fv`` and the
        E2E CRC computed again over the result."""
        lay = self._layouts[frame_id]
        out = bytearray(data)
        out[lay.first] = fv % FV_MODULO
        out[lay.first + FV_BYTES:lay.end] = self.mac(frame_id, out, fv)
        e2e = self._e2e[frame_id]
        return e2e.protect(bytes(out), lay.data_id)

    def rebuild_fv(self, frame_id: int, data: bytes | bytearray, timestamp_s: float) -> int:
        """The full FV a received frame names: its 8 bits, the high bits nearest the bus time's tick."""
        expected = self.tick(timestamp_s)
        low = data[self._layouts[frame_id].first]
        return expected + (low - expected + FV_MODULO // 2) % FV_MODULO - FV_MODULO // 2

    def verify(self, frame_id: int, data: bytes | bytearray, fv: int) -> bool:
        lay = self._layouts[frame_id]
        return data[lay.first + FV_BYTES:lay.end] == self.mac(frame_id, data, fv)

    def sender(self) -> AuthSender:
        return AuthSender(self)

    def check(self, frame_id: int) -> AuthCheck:
        return AuthCheck(self, frame_id)


class AuthSender:
    """The freshness values of the frames one node sends: never repeated, never lowered.
    ``offset_s``: added to a frame's timestamp to give the network's time base (a node that runs in
    virtual time: the wall-clock time of its virtual 0). ``timestamp_s`` is the frame's slot (its
    sample instant), not the moment of sending: a node that sends late periods in a burst at one
    send time would count each on from the last and keep that lead for good."""

    __slots__ = ("_last", "_secoc", "offset_s")

    def __init__(self, secoc: SecOc) -> None:
        self._secoc = secoc
        self._last: dict[int, int] = {}
        self.offset_s = 0.0

    def covers(self, frame_id: int) -> bool:
        return frame_id in self._secoc.frame_ids

    def protect(self, frame_id: int, data: bytes, timestamp_s: float) -> bytes:
        fv = max(self._secoc.tick(timestamp_s + self.offset_s), self._last.get(frame_id, -1) + 1)
        self._last[frame_id] = fv
        return self._secoc.protect(frame_id, data, fv)


class AuthCheck:
    """Receiver-side freshness state of one frame ID (module docstring); ``offset_s`` as
    ``AuthSender``'s, for a receiver whose frame timestamps are in virtual time."""

    __slots__ = ("_frame_id", "_secoc", "last_fv", "offset_s")

    def __init__(self, secoc: SecOc, frame_id: int) -> None:
        self._secoc = secoc
        self._frame_id = frame_id
        self.last_fv = -1
        self.offset_s = 0.0

    def check(self, data: bytes | bytearray, timestamp_s: float) -> AuthVerdict:
        s = self._secoc
        timestamp_s += self.offset_s
        fv = s.rebuild_fv(self._frame_id, data, timestamp_s)
        if abs(fv - timestamp_s / s.tick_s) > s.window_ticks or not s.verify(self._frame_id, data, fv):
            return AuthVerdict.MAC_FAIL
        if fv <= self.last_fv:
            return AuthVerdict.NOT_FRESH
        self.last_fv = fv
        return AuthVerdict.OK


def load_secoc(codec: Codec, network: Network) -> SecOc | None:
    """The network's ``SecOc`` with its key loaded (None when the network authenticates nothing);
    ``ConfigError`` naming the key file when it is missing, loose or malformed."""
    if network.secoc is None or network.secoc_key_path is None:
        return None
    return SecOc(codec, network.secoc, load_key(network.secoc_key_path))


def auth_check(secoc: SecOc | None, frame_id: int) -> AuthCheck | None:
    """A receiver's check of frame ``frame_id`` (None where ``secoc`` does not authenticate it)."""
    return secoc.check(frame_id) if secoc is not None and frame_id in secoc.frame_ids else None
