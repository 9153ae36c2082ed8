"""systemd's service notification protocol (sd_notify(3)), never blocking the caller.

One job: send ``KEY=VALUE`` notification datagrams (READY=1, WATCHDOG=1, STOPPING=1, STATUS=...)
to the supervisor's ``$NOTIFY_SOCKET`` (a path, or ``@name`` in the abstract namespace), and say
whether and how often the supervisor wants watchdog pings (``$WATCHDOG_USEC`` [µs], honoured
only when ``$WATCHDOG_PID`` is unset or names this process, as sd_watchdog_enabled(3) does).

A few lines of socket code rather than the ``sdnotify`` package (0.3.2, 2017): its socket
blocks (a full supervisor queue would stall the caller, here a real-time loop) and it does not
read ``$WATCHDOG_USEC``. Here the datagram socket is non-blocking and connected once: a send
costs one syscall, and one the supervisor cannot take now is dropped and counted, not waited for.
Outside a supervisor (no ``$NOTIFY_SOCKET``) the notifier is disabled and ``send`` does nothing.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping

from common.units import US_PER_S

NOTIFY_SOCKET_ENV = "NOTIFY_SOCKET"
WATCHDOG_USEC_ENV = "WATCHDOG_USEC"
WATCHDOG_PID_ENV = "WATCHDOG_PID"
ABSTRACT_PREFIX = "@"          # sd_notify(3): "@name" is the abstract socket "\0name"


class NotifyError(RuntimeError):
    """The supervisor's notification environment is malformed (one line naming the variable)."""


def watchdog_interval_s(environ: Mapping[str, str], pid: int) -> float | None:
    """The supervisor's watchdog timeout [s] for process ``pid``, or None when it wants no pings."""
    raw = environ.get(WATCHDOG_USEC_ENV)
    if not raw:
        return None
    owner = environ.get(WATCHDOG_PID_ENV)
    if owner:
        try:
            if int(owner) != pid:
                return None          # the pings are wanted from another process (a forking parent)
        except ValueError:
            raise NotifyError(f"${WATCHDOG_PID_ENV}={owner!r} is not a process id") from None
    try:
        usec = int(raw)
    except ValueError:
        raise NotifyError(f"${WATCHDOG_USEC_ENV}={raw!r} is not a whole number of microseconds") from None
    if usec <= 0:
        raise NotifyError(f"${WATCHDOG_USEC_ENV}={raw!r} must be > 0 us")
    return usec / US_PER_S


class Notifier:
    """A non-blocking datagram sender to ``$NOTIFY_SOCKET``; ``dropped`` counts sends not taken."""

    def __init__(self, address: str | None, watchdog_s: float | None = None) -> None:
        self.address = address
        self.watchdog_s = watchdog_s if address else None
        self.sent = self.dropped = 0
        self._sock: socket.socket | None = None
        if address:
            target = "\0" + address[1:] if address.startswith(ABSTRACT_PREFIX) else address
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            try:
                sock.connect(target)
            except OSError as exc:
                sock.close()
                raise NotifyError(f"${NOTIFY_SOCKET_ENV}={address!r}: cannot connect ({exc.strerror})") from None
            sock.setblocking(False)
            self._sock = sock

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None, pid: int | None = None) -> Notifier:
        """The notifier the supervisor's environment asks for (disabled without ``$NOTIFY_SOCKET``)."""
        env = os.environ if environ is None else environ
        address = env.get(NOTIFY_SOCKET_ENV) or None
        watchdog = watchdog_interval_s(env, os.getpid() if pid is None else pid) if address else None
        return cls(address, watchdog)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def send(self, *fields: str) -> bool:
        """One datagram of ``fields`` (``"READY=1"``, ...), newline-separated; True if the
        supervisor's socket took it. Never blocks and never raises."""
        sock = self._sock
        if sock is None:
            return False
        try:
            sock.send("\n".join(fields).encode())
        except OSError:               # EAGAIN (queue full), ECONNREFUSED (supervisor gone), ...
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
