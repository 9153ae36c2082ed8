"""The daemon under a systemd-style supervisor: READY, a watchdog fed only by completed cycles, STOPPING.

The supervisor is played by the test: a real unix datagram socket bound in tmp_path and passed as
$NOTIFY_SOCKET (with $WATCHDOG_USEC) to the real ``savgs daemon`` process on a python-can virtual
bus; SO_PASSCRED gives each datagram's sender PID, as systemd takes it. Stopping the process with
SIGSTOP must stop the pings (the loop is stalled; nothing else may ping for it) and SIGCONT must
bring them back. Timeouts below are generous liveness bounds, never timing assertions.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from common.procs import reap
from common.sdnotify import Notifier, NotifyError, watchdog_interval_s
from common.signals import StopFlag
from daemon.scheduler import Scheduler, SleepWaiter
from daemon.service import DaemonService, ServiceConfig
from daemon.timing import CycleTiming, TimingConfig
from tests.conftest import REPO
from tests.daemon_process import daemon_process_files

UCRED = struct.Struct("3i")          # struct ucred: pid, uid, gid
WATCHDOG_USEC = 400_000              # pings due every 0.25 x 0.4 s = 0.1 s
STARTUP_TIMEOUT_S = 120.0            # imports, artifact load, alpha map on a loaded 2-core VM
STALL_S = 1.0                        # ten ping periods with the daemon stopped
RESUME_TIMEOUT_S = 30.0
PINGS_BEFORE_STALL = 3


def _supervisor_socket(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
    return sock


def _receive(sock: socket.socket, timeout_s: float) -> tuple[int, list[str]] | None:
    """One notification: (sender PID, its KEY=VALUE fields), or None after ``timeout_s``."""
    ready, _, _ = select.select([sock], [], [], timeout_s)
    if not ready:
        return None
    data, anc, _, _ = sock.recvmsg(4096, socket.CMSG_SPACE(UCRED.size))
    pid = next(UCRED.unpack(d[:UCRED.size])[0] for level, kind, d in anc
               if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS)
    return pid, data.decode().split("\n")


def _wait_for(sock: socket.socket, field: str, timeout_s: float, pid: int) -> list[str]:
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        got = _receive(sock, left)
        if got is None:
            break
        sender, fields = got
        assert sender == pid, f"notification from PID {sender}, not the daemon's {pid}: {fields}"
        if field in fields:
            return fields
    raise AssertionError(f"no {field} from the daemon within {timeout_s} s")


def _stopped(pid: int) -> bool:
    state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    return state in ("T", "t")


def test_daemon_watchdog_follows_the_loop(tmp_path, artifact_path):
    notify_path = tmp_path / "notify.sock"
    sock = _supervisor_socket(notify_path)
    daemon_yaml, bus_yaml = daemon_process_files(tmp_path, artifact_path)
    env = {**os.environ, "NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": str(WATCHDOG_USEC)}
    env.pop("WATCHDOG_PID", None)
    cmd = [sys.executable, "-m", "savgs", "daemon", "--daemon-config", str(daemon_yaml), "--bus-config",
           str(bus_yaml), "--summary", str(tmp_path / "summary.json")]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
    try:
        ready = _wait_for(sock, "READY=1", STARTUP_TIMEOUT_S, proc.pid)
        assert any(f.startswith("STATUS=ECU cycling at 1000 Hz on virtual") for f in ready), ready
        for _ in range(PINGS_BEFORE_STALL):
            _wait_for(sock, "WATCHDOG=1", RESUME_TIMEOUT_S, proc.pid)

        os.kill(proc.pid, signal.SIGSTOP)
        deadline = time.monotonic() + RESUME_TIMEOUT_S
        while not _stopped(proc.pid):
            assert time.monotonic() < deadline, "the daemon did not stop on SIGSTOP"
            time.sleep(0.01)
        while _receive(sock, 0.0) is not None:   # what was queued before it stopped
            pass
        assert _receive(sock, STALL_S) is None, "a notification arrived while the daemon's loop was stopped"

        os.kill(proc.pid, signal.SIGCONT)
        _wait_for(sock, "WATCHDOG=1", RESUME_TIMEOUT_S, proc.pid)
        _wait_for(sock, "WATCHDOG=1", RESUME_TIMEOUT_S, proc.pid)

        proc.send_signal(signal.SIGTERM)
        stopping = _wait_for(sock, "STOPPING=1", RESUME_TIMEOUT_S, proc.pid)
        assert any(f.startswith("STATUS=stopping (SIGTERM)") for f in stopping), stopping
        _, err = proc.communicate(timeout=RESUME_TIMEOUT_S)
        assert proc.returncode == 0, err
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
        reap(proc)
        sock.close()
    summary = yaml.safe_load((tmp_path / "summary.json").read_text())
    service = summary["service"]
    assert service["ready_sent"] and service["watchdog_s"] == WATCHDOG_USEC / 1e6
    assert service["watchdog_pings"] >= PINGS_BEFORE_STALL + 2
    assert service["notify_dropped"] == 0


def test_without_a_supervisor_the_loop_gets_no_heartbeat():
    service = DaemonService.from_env(ServiceConfig(), "x", environ={})
    assert not service.notifier.enabled and service.heartbeat is None
    service.stopping("SIGTERM")   # a no-op, not an error
    assert service.summary()["notify_sent"] == 0


def test_scheduler_beats_after_completed_cycles_only(tmp_path):
    """The heartbeat runs in the loop, after a cycle, when due: first after cycle 1, then at the times it names."""
    period_ns = 1_000_000
    CYCLES = 40
    timing = CycleTiming(TimingConfig(histogram_max_us=1000, bin_us=1, miss_threshold_us=500.0,
                                      status_window_cycles=10, status_bin_us=10, status_max_us=2550),
                         ("A",))
    cycles: list[int] = []
    beats: list[tuple[int, int]] = []
    stall: list[int] = []

    def body() -> None:
        cycles.append(len(cycles) + 1)
        if len(cycles) == 12:             # one cycle hangs for 20 periods: no beat may fall inside it
            stall.append(time.monotonic_ns())
            time.sleep(20 * period_ns / 1e9)
            stall.append(time.monotonic_ns())
        if len(cycles) == CYCLES:
            stop.request("enough cycles")

    def beat(now_ns: int) -> int:
        beats.append((len(cycles), now_ns))
        return now_ns + 5 * period_ns

    stop = StopFlag()
    n = Scheduler(period_ns, SleepWaiter(), timing).run(body, stop, heartbeat=beat)
    assert n == len(cycles) == CYCLES
    assert not any(stall[0] < t < stall[1] for _, t in beats)
    assert beats[0][0] == 1                       # READY/first ping after the first completed cycle
    assert any(k > 12 for k, _ in beats)          # and on after the stalled cycle
    gaps = [b[1] - a[1] for a, b in itertools.pairwise(beats)]
    assert gaps and all(g >= 5 * period_ns for g in gaps)   # never before the time it asked for
    assert all(a[0] < b[0] for a, b in itertools.pairwise(beats))   # at most one beat per completed cycle


def test_notify_never_blocks_on_a_full_supervisor_queue(tmp_path):
    """A supervisor that stops reading: sends are dropped and counted, the caller never waits."""
    path = tmp_path / "full.sock"
    receiver = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    receiver.bind(str(path))
    try:
        notifier = Notifier(str(path))
        results = [notifier.send("WATCHDOG=1") for _ in range(5000)]   # the queue holds a few hundred
        assert results[0] and not all(results)
        assert notifier.dropped == results.count(False) and notifier.sent == results.count(True)
        notifier.close()
    finally:
        receiver.close()


def test_abstract_namespace_socket_and_watchdog_environment(tmp_path):
    name = f"savgs-test-{os.getpid()}"
    receiver = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    receiver.bind("\0" + name)
    try:
        notifier = Notifier.from_env({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "2000000"})
        assert notifier.watchdog_s == 2.0
        assert notifier.send("READY=1", "STATUS=up")
        assert receiver.recv(100) == b"READY=1\nSTATUS=up"
        notifier.close()
    finally:
        receiver.close()
    assert watchdog_interval_s({"WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"}, pid=2) is None   # another PID's
    assert watchdog_interval_s({"WATCHDOG_USEC": "1000", "WATCHDOG_PID": "2"}, pid=2) == 0.001
    for bad in ({"WATCHDOG_USEC": "soon"}, {"WATCHDOG_USEC": "0"}, {"WATCHDOG_USEC": "5", "WATCHDOG_PID": "x"}):
        with pytest.raises(NotifyError, match="WATCHDOG"):
            watchdog_interval_s(bad, pid=2)
    with pytest.raises(NotifyError, match="NOTIFY_SOCKET"):
        Notifier(str(tmp_path / "nobody-listens.sock"))
