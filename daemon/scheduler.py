"""Fixed-rate cycle scheduling with absolute deadlines and wait strategies (DESIGN.md §6).

One job: call the cycle body once per period at absolute CLOCK_MONOTONIC deadlines, record
wake lateness and compute time into ``daemon.timing``, and after an overrun skip to the next
future deadline and count it — never run several steps to catch up (they would run on stale
data). The ECU core's ``now_s`` is wall-clock (``time.time()``), see daemon/ecu.py.

Wait strategies (``scheduler.wait``):
- ``sleep``: ``time.sleep`` to the deadline with the thread's timer slack at 1 ns.
- ``timerfd``: a CLOCK_MONOTONIC timerfd armed with TFD_TIMER_ABSTIME on each deadline and
  a blocking read (ctypes timerfd_create/timerfd_settime/read).
- ``spin``: sleep (1 ns slack) until ``spin_margin_us`` before the deadline, then spin on
  the clock. Only with RT priority (SCHED_FIFO/RR): without it a spinning thread is
  preempted at random and p99 goes to tens of ms; refused with ``SchedulerError``.

Phase alignment (``scheduler.phase_us``): deadlines on the CLOCK_REALTIME grid
``k * period + phase`` from the epoch (``common.clock``), where the simulator's sensors
sample at phase 0: the daemon wakes ``phase_us`` after the sensors sampled, as a
time-triggered ECU schedule does. ``null``: free-running, first deadline one period after start.
RT setup of the process (priority, affinity, memory lock, GC) is ``common.rt``.
"""

from __future__ import annotations

import ctypes
import errno
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from common.config import bounded
from common.rt import has_rt_priority, set_timer_slack_ns
from common.signals import StopFlag
from common.units import NS_PER_S, NS_PER_US, US_PER_S
from daemon.timing import CycleTiming

TIMER_SLACK_NS = 1
# <linux/time.h>, <sys/timerfd.h>
CLOCK_MONOTONIC = 1
TFD_CLOEXEC = os.O_CLOEXEC
TFD_TIMER_ABSTIME = 1
TIMERFD_READ_BYTES = 8      # a timerfd read returns one uint64 expiration count
NO_HEARTBEAT_NS = 2**63 - 1  # a heartbeat due time the monotonic clock never reaches

WaitStrategy = Literal["sleep", "timerfd", "spin"]


class SchedulerError(RuntimeError):
    """The loop cannot run as configured (e.g. spin without RT priority); one line."""


@dataclass(frozen=True)
class SchedulerConfig:
    """``scheduler`` section of config/daemon.yaml."""

    wait: WaitStrategy = "timerfd"
    spin_margin_us: float = bounded(gt=0, unit="us", default=200.0)
    # Deadlines at k * period + phase_us on the CLOCK_REALTIME grid (module docstring); None: free-running.
    phase_us: float | None = bounded(ge=0, unit="us", default=None)
    # After the wake-up drain, block on the bus up to this many periods for a frame of every input
    # not yet heard from this cycle (daemon/main.py); 0: never wait, the cycle runs on what has arrived.
    input_wait_periods: float = bounded(ge=0, lt=1, default=0.0)
    # The first this-many µs of that wait poll the bus (non-blocking receives) instead of sleeping in it:
    # no wake-up latency when the frames arrive. Only with RT priority (without it: a warning, and 0).
    input_poll_us: float = bounded(ge=0, unit="us", default=0.0)


class _Timespec(ctypes.Structure):
    _fields_ = (("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long))


class _Itimerspec(ctypes.Structure):
    _fields_ = (("it_interval", _Timespec), ("it_value", _Timespec))


_LIBC: ctypes.CDLL | None = None


def _libc() -> ctypes.CDLL:
    """The C library with the prototypes used here (loaded once)."""
    global _LIBC
    if _LIBC is None:
        lib = ctypes.CDLL(None, use_errno=True)
        lib.timerfd_create.argtypes = (ctypes.c_int, ctypes.c_int)
        lib.timerfd_create.restype = ctypes.c_int
        lib.timerfd_settime.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Itimerspec), ctypes.c_void_p)
        lib.timerfd_settime.restype = ctypes.c_int
        lib.read.argtypes = (ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t)
        lib.read.restype = ctypes.c_ssize_t
        _LIBC = lib
    return _LIBC


def _errno_error(what: str) -> OSError:
    err = ctypes.get_errno()
    return OSError(err, f"{what}: {os.strerror(err)}")


def next_deadline(deadline_ns: int, period_ns: int, now_ns: int) -> tuple[int, int]:
    """The first deadline on the grid ``deadline_ns + k * period_ns`` (k >= 1) not before
    ``now_ns``, and how many grid deadlines were skipped (``k - 1``): a cycle that ends
    after the next deadline skips it (and any later passed one) instead of catching up."""
    k = 1
    if now_ns > deadline_ns + period_ns:
        k = -(-(now_ns - deadline_ns) // period_ns)   # ceil
    return deadline_ns + k * period_ns, k - 1


def sensor_period_start_s(wall_s: float, period_s: float, phase_s: float | None) -> float:
    """Start of the sensors' current period at realtime ``wall_s``: the last multiple of
    ``period_s`` from the epoch at or before the deadline being served (deadlines sit
    ``phase_s`` after it), so a late wake-up still names its own period. Free-running
    (``phase_s`` None) there is no grid: one period before ``wall_s``."""
    if phase_s is None:
        return wall_s - period_s
    return math.floor((wall_s - phase_s) / period_s) * period_s


class Waiter(Protocol):
    def wait_until(self, deadline_ns: int) -> None: ...

    def close(self) -> None: ...


class SleepWaiter:
    """``time.sleep`` to an absolute monotonic deadline, timer slack 1 ns."""

    name = "sleep"

    def __init__(self, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        set_timer_slack_ns(TIMER_SLACK_NS)
        self._clock_ns = clock_ns

    def wait_until(self, deadline_ns: int) -> None:
        remaining_ns = deadline_ns - self._clock_ns()
        if remaining_ns > 0:
            time.sleep(remaining_ns / NS_PER_S)

    def close(self) -> None:
        pass


class SpinWaiter:
    """Sleep (1 ns slack) until ``margin`` before the deadline, then spin on the clock."""

    name = "spin"

    def __init__(self, spin_margin_ns: int, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        set_timer_slack_ns(TIMER_SLACK_NS)
        self._margin_ns = spin_margin_ns
        self._clock_ns = clock_ns

    def wait_until(self, deadline_ns: int) -> None:
        clock = self._clock_ns
        coarse_ns = deadline_ns - self._margin_ns - clock()
        if coarse_ns > 0:
            time.sleep(coarse_ns / NS_PER_S)
        while clock() < deadline_ns:
            pass

    def close(self) -> None:
        pass


class TimerfdWaiter:
    """A CLOCK_MONOTONIC timerfd armed at each absolute deadline (TFD_TIMER_ABSTIME)."""

    name = "timerfd"

    def __init__(self) -> None:
        lib = _libc()
        fd = lib.timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC)
        if fd < 0:
            raise SchedulerError(f"timerfd_create failed: {os.strerror(ctypes.get_errno())}")
        self._fd = fd
        self._spec = _Itimerspec()          # it_interval stays 0: one-shot, re-armed each cycle
        self._spec_ptr = ctypes.pointer(self._spec)
        self._value = self._spec.it_value
        self._buf = ctypes.create_string_buffer(TIMERFD_READ_BYTES)
        self._settime = lib.timerfd_settime
        self._read = lib.read

    def wait_until(self, deadline_ns: int) -> None:
        value = self._value
        value.tv_sec, value.tv_nsec = divmod(deadline_ns, NS_PER_S)
        if self._settime(self._fd, TFD_TIMER_ABSTIME, self._spec_ptr, None) != 0:
            raise _errno_error("timerfd_settime")
        while self._read(self._fd, self._buf, TIMERFD_READ_BYTES) != TIMERFD_READ_BYTES:
            if ctypes.get_errno() != errno.EINTR:
                raise _errno_error("read(timerfd)")

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def input_poll_s(config: SchedulerConfig, rt_priority: bool, warnings: list[str]) -> float:
    """The input poll time to use: ``input_poll_us`` with RT priority; 0 and a warning without
    (a poll loop at normal priority starves the simulator and everything else on the CPU)."""
    if config.input_poll_us > 0 and not rt_priority:
        warnings.append(f"input_poll_us {config.input_poll_us:g} not used (no RT priority): the input wait blocks")
        return 0.0
    return config.input_poll_us / US_PER_S


def make_waiter(config: SchedulerConfig, rt_priority: bool | None = None) -> Waiter:
    """The configured wait strategy; ``spin`` is refused without RT priority."""
    if config.wait == "timerfd":
        return TimerfdWaiter()
    if config.wait == "sleep":
        return SleepWaiter()
    if not (has_rt_priority() if rt_priority is None else rt_priority):
        raise SchedulerError("wait strategy 'spin' needs RT priority (SCHED_FIFO/RR) and this process has none: "
                             "set realtime.sched_fifo_priority (root or CAP_SYS_NICE) or use wait: timerfd")
    return SpinWaiter(round(config.spin_margin_us * NS_PER_US))


class Scheduler:
    """Absolute-deadline loop: wait, measure lateness, run the body once, skip-and-count."""

    def __init__(self, period_ns: int, waiter: Waiter, timing: CycleTiming,
                 clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        if period_ns <= 0:
            raise SchedulerError(f"period must be > 0 ns, got {period_ns}")
        self.period_ns = period_ns
        self._waiter = waiter
        self._timing = timing
        self._clock_ns = clock_ns

    def run(self, body: Callable[[], None], stop: StopFlag, end_ns: int | None = None,
            first_deadline_ns: int | None = None, heartbeat: Callable[[int], int] | None = None) -> int:
        """Run ``body`` once per period until ``stop`` is requested or the next deadline
        would be after ``end_ns``; returns the number of cycles run. ``heartbeat(done_ns)``
        (the supervisor's watchdog, daemon/service.py) is called after a completed cycle once
        the time it last returned has come, first after the first cycle; it returns the next."""
        period, clock, timing, wait = self.period_ns, self._clock_ns, self._timing, self._waiter.wait_until
        deadline = clock() + period if first_deadline_ns is None else first_deadline_ns
        timing.start(deadline, period)
        beat_due = NO_HEARTBEAT_NS if heartbeat is None else 0
        cycles = 0
        while not stop.requested and (end_ns is None or deadline <= end_ns):
            wait(deadline)
            wake = clock()
            timing.record_wake(wake - deadline)
            body()
            done = clock()
            timing.record_compute(done - wake)
            deadline, skipped = next_deadline(deadline, period, done)
            if skipped:
                timing.record_overrun(skipped)
            timing.end_cycle()
            cycles += 1
            if done >= beat_due:
                beat_due = heartbeat(done)
        return cycles
