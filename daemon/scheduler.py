"""Fixed-rate cycle scheduling with absolute deadlines, wait strategies and RT setup.

One job: call the cycle body once per period at absolute CLOCK_MONOTONIC deadlines
(default 1 kHz), measure wake lateness and compute time into ``daemon.timing``, and after
an overrun skip to the next future deadline and count it — never run several steps to
catch up (they would run on stale data; DESIGN.md §6, issue 5 item 2). Deadlines are
monotonic; the ECU core's ``now_s`` is wall-clock (``time.time()``), see daemon/ecu.py.

Wait strategies (``scheduler.wait``):
- ``sleep``: ``time.sleep`` to the deadline with the thread's timer slack set to 1 ns
  (prctl PR_SET_TIMERSLACK via ctypes; default slack is 50 µs).
- ``timerfd``: a CLOCK_MONOTONIC timerfd armed with TFD_TIMER_ABSTIME on each deadline and
  a blocking read (ctypes timerfd_create/timerfd_settime/read).
- ``spin``: sleep (1 ns slack) until ``spin_margin_us`` before the deadline, then spin on
  the clock. Only allowed with RT priority (SCHED_FIFO/RR): without it a spinning thread is
  preempted at random and p99 goes to tens of ms; refused with ``SchedulerError``.

Optional phase alignment (``scheduler.phase_us``; issue 5 item 4): the deadlines are put
on the CLOCK_REALTIME grid ``k * period + phase`` counted from the Unix epoch (converted once
to CLOCK_MONOTONIC with the offset of the two clocks, read where two reads are closest). The
simulator aligns its sensor sample instants to the same grid at phase 0
(config/sim.yaml ``realtime.align_grid_s``), so the daemon wakes ``phase_us`` after the
sensors sampled, as a time-triggered ECU schedule does, instead of at an arbitrary phase
(up to one period old inputs). ``null``: free-running, first deadline one period after start.

Optional RT setup (``realtime``): SCHED_FIFO priority, CPU affinity, mlockall
(MCL_CURRENT|MCL_FUTURE via ctypes), gc.freeze()/gc.disable(). Each step that is not
permitted becomes a warning in the report, never an error. The report says what is in
force: scheduler, priority, affinity, memory lock, timer slack, and whether the kernel
is PREEMPT_RT (/sys/kernel/realtime, else the uname version string).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import gc
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

from daemon.timing import CycleTiming
from firmware_model.config import bounded

NS_PER_S = 1_000_000_000
NS_PER_US = 1000
US_PER_S = 1e6
# <linux/prctl.h>
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30
TIMER_SLACK_NS = 1
# <linux/time.h>, <sys/timerfd.h>, <sys/mman.h>
CLOCK_MONOTONIC = 1
TFD_CLOEXEC = os.O_CLOEXEC
TFD_TIMER_ABSTIME = 1
MCL_CURRENT = 1
MCL_FUTURE = 2
TIMERFD_READ_BYTES = 8      # a timerfd read returns one uint64 expiration count
SCHED_FIFO_PRIORITY_MAX = 99   # Linux SCHED_FIFO priorities are 1..99
REALTIME_FLAG = Path("/sys/kernel/realtime")
CLOCK_OFFSET_SAMPLES = 5       # (monotonic, realtime, monotonic) reads when pinning the clock offset
PREEMPT_RT_MARK = "PREEMPT_RT"

WaitStrategy = Literal["sleep", "timerfd", "spin"]
RT_POLICIES = frozenset({os.SCHED_FIFO, os.SCHED_RR})
POLICY_NAMES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR",
                os.SCHED_BATCH: "SCHED_BATCH", os.SCHED_IDLE: "SCHED_IDLE"}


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


@dataclass(frozen=True)
class RealtimeConfig:
    """``realtime`` section of config/daemon.yaml; every item degrades to a warning."""

    sched_fifo_priority: int = bounded(ge=0, le=SCHED_FIFO_PRIORITY_MAX, default=0)   # 0: leave the policy
    cpu_affinity: tuple[int, ...] = ()      # CPUs to pin to; empty: leave
    mlockall: bool = False
    gc_freeze: bool = True
    gc_disable: bool = True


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
        lib.prctl.argtypes = (ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong)
        lib.prctl.restype = ctypes.c_int
        lib.timerfd_create.argtypes = (ctypes.c_int, ctypes.c_int)
        lib.timerfd_create.restype = ctypes.c_int
        lib.timerfd_settime.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Itimerspec), ctypes.c_void_p)
        lib.timerfd_settime.restype = ctypes.c_int
        lib.read.argtypes = (ctypes.c_int, ctypes.c_void_p, ctypes.c_size_t)
        lib.read.restype = ctypes.c_ssize_t
        lib.mlockall.argtypes = (ctypes.c_int,)
        lib.munlockall.argtypes = ()
        _LIBC = lib
    return _LIBC


def _errno_error(what: str) -> OSError:
    err = ctypes.get_errno()
    return OSError(err, f"{what}: {os.strerror(err)}")


def set_timer_slack_ns(slack_ns: int) -> None:
    """prctl(PR_SET_TIMERSLACK) for the calling thread."""
    if _libc().prctl(PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) != 0:
        raise _errno_error("prctl(PR_SET_TIMERSLACK)")


def timer_slack_ns() -> int:
    """The calling thread's timer slack (prctl PR_GET_TIMERSLACK)."""
    return int(_libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))


def next_deadline(deadline_ns: int, period_ns: int, now_ns: int) -> tuple[int, int]:
    """The first deadline on the grid ``deadline_ns + k * period_ns`` (k >= 1) not before
    ``now_ns``, and how many grid deadlines were skipped (``k - 1``): a cycle that ends
    after the next deadline skips it (and any later passed one) instead of catching up."""
    k = 1
    if now_ns > deadline_ns + period_ns:
        k = -(-(now_ns - deadline_ns) // period_ns)   # ceil
    return deadline_ns + k * period_ns, k - 1


def realtime_offset_ns(samples: int = CLOCK_OFFSET_SAMPLES) -> int:
    """CLOCK_REALTIME minus CLOCK_MONOTONIC (ns), read where two monotonic reads are closest
    around the realtime one. Both clocks are slewed alike by NTP; only a clock step moves it."""
    best_gap, offset = None, 0
    for _ in range(samples):
        m0 = time.monotonic_ns()
        wall = time.time_ns()
        m1 = time.monotonic_ns()
        if best_gap is None or m1 - m0 < best_gap:
            best_gap, offset = m1 - m0, wall - (m0 + m1) // 2
    return offset


def grid_deadline_ns(now_ns: int, offset_ns: int, period_ns: int, phase_ns: int) -> int:
    """The first monotonic deadline not before ``now_ns`` whose realtime (``+ offset_ns``) is
    ``k * period_ns + phase_ns`` from the epoch (``0 <= phase_ns < period_ns``)."""
    if not 0 <= phase_ns < period_ns:
        raise SchedulerError(f"phase {phase_ns} ns must be in [0, period {period_ns} ns)")
    k = -(-(now_ns + offset_ns - phase_ns) // period_ns)   # ceil
    return k * period_ns + phase_ns - offset_ns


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


def has_rt_priority() -> bool:
    """True if the calling thread runs under SCHED_FIFO or SCHED_RR."""
    return os.sched_getscheduler(0) in RT_POLICIES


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


class StopFlag:
    """Set from a signal handler; the loop checks it once per cycle."""

    __slots__ = ("reason", "requested")

    def __init__(self) -> None:
        self.requested = False
        self.reason = ""

    def request(self, reason: str = "stop") -> None:
        self.requested = True
        self.reason = reason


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
            first_deadline_ns: int | None = None) -> int:
        """Run ``body`` once per period until ``stop`` is requested or the next deadline
        would be after ``end_ns``; returns the number of cycles run."""
        period, clock, timing, wait = self.period_ns, self._clock_ns, self._timing, self._waiter.wait_until
        deadline = clock() + period if first_deadline_ns is None else first_deadline_ns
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
        return cycles


def kernel_is_preempt_rt(realtime_flag: Path = REALTIME_FLAG, uname_version: str | None = None) -> bool:
    """PREEMPT_RT kernel: /sys/kernel/realtime reads 1, or the uname version says PREEMPT_RT."""
    try:
        if realtime_flag.read_text().strip() == "1":
            return True
    except OSError:
        pass
    version = os.uname().version if uname_version is None else uname_version
    return PREEMPT_RT_MARK in version


def _memory_locked_kb() -> int | None:
    """VmLck of this process from /proc/self/status (kB), None if unreadable."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


@dataclass
class RtReport:
    """What RT setup is in force (printed at start, stored in the run summary)."""

    scheduler: str
    priority: int
    affinity: list[int]
    memory_locked: bool
    memory_locked_kb: int | None
    timer_slack_ns: int
    preempt_rt: bool
    gc_frozen: int
    gc_enabled: bool
    warnings: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        lock = f"yes ({self.memory_locked_kb} kB)" if self.memory_locked else "no"
        head = (f"RT setup: scheduler {self.scheduler} priority {self.priority}, affinity {self.affinity}, "
                f"memory lock {lock}, timer slack {self.timer_slack_ns} ns, "
                f"PREEMPT_RT kernel {'yes' if self.preempt_rt else 'no'}, "
                f"gc {'enabled' if self.gc_enabled else 'disabled'} ({self.gc_frozen} objects frozen)")
        return [head, *(f"warning: {w}" for w in self.warnings)]


class RealtimeSetup:
    """Apply ``RealtimeConfig`` to the calling process/thread and undo it afterwards."""

    def __init__(self, config: RealtimeConfig) -> None:
        self.config = config
        self._prev_policy = os.sched_getscheduler(0)
        self._prev_param = os.sched_getparam(0)
        self._prev_affinity = os.sched_getaffinity(0)
        self._prev_gc_enabled = gc.isenabled()
        self._locked = False
        self._frozen = False

    def apply(self) -> RtReport:
        cfg = self.config
        warnings: list[str] = []
        if cfg.sched_fifo_priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.sched_fifo_priority))
            except OSError as exc:
                warnings.append(f"SCHED_FIFO priority {cfg.sched_fifo_priority} not set ({exc.strerror}); "
                                "running under the default scheduler")
        if cfg.cpu_affinity:
            try:
                os.sched_setaffinity(0, cfg.cpu_affinity)
            except OSError as exc:
                warnings.append(f"CPU affinity {list(cfg.cpu_affinity)} not set ({exc.strerror})")
        if cfg.mlockall:
            if _libc().mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
                self._locked = True
            else:
                warnings.append(f"mlockall failed ({os.strerror(ctypes.get_errno())}); memory not locked")
        if cfg.gc_freeze:
            gc.collect()
            gc.freeze()
            self._frozen = True
        if cfg.gc_disable:
            gc.disable()
        return self.report(warnings)

    def report(self, warnings: list[str] | None = None) -> RtReport:
        policy = os.sched_getscheduler(0)
        locked_kb = _memory_locked_kb()
        return RtReport(scheduler=POLICY_NAMES.get(policy, str(policy)), priority=os.sched_getparam(0).sched_priority,
                        affinity=sorted(os.sched_getaffinity(0)),
                        memory_locked=self._locked or bool(locked_kb), memory_locked_kb=locked_kb,
                        timer_slack_ns=timer_slack_ns(), preempt_rt=kernel_is_preempt_rt(),
                        gc_frozen=gc.get_freeze_count(), gc_enabled=gc.isenabled(), warnings=warnings or [])

    def restore(self) -> None:
        """Undo what ``apply`` did (best effort: tests and in-process runs continue)."""
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, self._prev_policy, self._prev_param)
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, self._prev_affinity)
        if self._locked:
            _libc().munlockall()
            self._locked = False
        if self._frozen:
            gc.unfreeze()
            self._frozen = False
        if self._prev_gc_enabled:
            gc.enable()
