"""The daemon under a service supervisor (systemd ``Type=notify``): READY, a watchdog fed by the loop, STOPPING.

One job: tell the supervisor (``common.sdnotify``) that the ECU is up, prove that its cycles keep
completing, and say when it stops (DESIGN.md §6: "watchdog, hold-safe command").

- READY=1 (with a STATUS line) once start-up is done — configuration, DBC, controller artifact,
  RT setup, bus open — and the loop has completed its first cycle.
- WATCHDOG=1 from the loop itself: ``Scheduler.run`` calls the heartbeat after a completed cycle
  once it is due, every ``watchdog_ping_fraction`` of the supervisor's timeout ($WATCHDOG_USEC).
  No side thread pings: a loop stalled in a cycle, in a blocking call or by SIGSTOP sends nothing,
  and the supervisor kills and restarts the process after ``WatchdogSec``. Between pings the loop
  pays one integer compare per cycle; a ping is one non-blocking datagram send.
- STOPPING=1 when the daemon leaves its loop (signal, duration, error), before the final SAFE
  command and the summary are written.

Without ``$NOTIFY_SOCKET`` (not started by a supervisor) every part is off and the loop gets no
heartbeat at all.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from common.config import bounded
from common.sdnotify import Notifier
from common.units import NS_PER_S

NEVER_NS = 2**63 - 1          # a due time no monotonic clock reaches: no further heartbeat


@dataclass(frozen=True)
class ServiceConfig:
    """``service`` section of config/daemon.yaml."""

    # Watchdog ping period as a fraction of the supervisor's WatchdogSec: sd_watchdog_enabled(3) asks
    # for less than half; a quarter still holds after one dropped ping plus one long cycle.
    watchdog_ping_fraction: float = bounded(gt=0, lt=0.5, default=0.25)


class DaemonService:
    """READY / WATCHDOG / STOPPING of one daemon run (module docstring)."""

    def __init__(self, config: ServiceConfig, notifier: Notifier, status: str) -> None:
        self.notifier = notifier
        self.status = status
        self.ready = False
        self.pings = 0
        wd = notifier.watchdog_s
        self.ping_interval_ns = None if wd is None else max(1, round(wd * config.watchdog_ping_fraction * NS_PER_S))

    @classmethod
    def from_env(cls, config: ServiceConfig, status: str, environ: Mapping[str, str] | None = None) -> DaemonService:
        """The service of the supervisor's environment (``NotifyError`` if it is malformed)."""
        return cls(config, Notifier.from_env(environ), status)

    @property
    def heartbeat(self) -> Callable[[int], int] | None:
        """What ``Scheduler.run`` calls after a cycle once due: ``beat(now_ns) -> next due [ns]``;
        None outside a supervisor."""
        return self.beat if self.notifier.enabled else None

    def beat(self, now_ns: int) -> int:
        """A cycle completed at ``now_ns`` (CLOCK_MONOTONIC): READY the first time, WATCHDOG=1 when
        the supervisor wants pings; returns when the next beat is due."""
        if not self.ready:
            self.ready = True
            self.notifier.send("READY=1", f"STATUS={self.status}")
        if self.ping_interval_ns is None:
            return NEVER_NS
        if self.notifier.send("WATCHDOG=1"):
            self.pings += 1
        return now_ns + self.ping_interval_ns

    def stopping(self, reason: str) -> None:
        """The loop is left (``reason``: the stop request's)."""
        self.notifier.send("STOPPING=1", f"STATUS=stopping ({reason or 'loop ended'})")

    def summary(self) -> dict[str, object]:
        """For the run summary: whether a supervisor was told anything, and how it went."""
        n = self.notifier
        return {"notify_socket": n.address, "watchdog_s": n.watchdog_s, "ready_sent": self.ready,
                "watchdog_pings": self.pings, "notify_sent": n.sent, "notify_dropped": n.dropped}

    def close(self) -> None:
        self.notifier.close()
