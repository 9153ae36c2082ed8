"""Hardware in the loop (DESIGN.md §1, §7): the daemon and the simulator as two OS processes
on a real bus, wall-clock paced.

Buses: ``vcan0`` (SocketCAN; must exist and be up), ``isolated`` (python-can udp_multicast
inside a network namespace that holds only ``lo``, with 224.0.0.0/4 routed to it), or
``auto`` (vcan0 when it is up, else isolated). The isolated namespace is made with
``unshare --net`` (plus ``--user --map-root-user`` without root) around an inner
orchestrator (``python -m savgs.hil PLAN``) that starts both processes inside it; the
namespace ends with the last process in it, so a run never leaves one behind and multicast
never reaches the machine's network.

The inner orchestrator starts the daemon, then the simulator; optionally records every frame
on the bus (python-can's candump ``.log`` writer; with it the daemon records what it consumed,
``daemon --record``, into ``daemon_frames.log``) and injects faults (kill the simulator at
t, restart it at t'; stop the daemon with SIGSTOP for a while, timed from its first command);
when the simulator is done it stops the daemon with SIGTERM and waits for its summary.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from common.atomic import write_text
from common.config import read_yaml
from common.procs import reap
from dbc.contract import load_contract
from savgs import progress
from sim_bridge.node import load_sim_config

MULTICAST_ROUTE = "224.0.0.0/4"
SYS_CLASS_NET = Path("/sys/class/net")
STARTUP_GRACE_S = 60.0       # JIT compile, alpha map, imports: generous on a loaded 2-core VM
STOP_GRACE_S = 15.0          # SIGTERM -> summary written
RECORDER_START_S = 0.3       # let the recorder join before the first frame
POLL_S = 0.05
PROBE_TIMEOUT_S = 10.0       # unshare ... true: milliseconds when permitted
# (sysctl, the value that permits it): Debian/Ubuntu's switch, the namespace count limit (0 = none),
# Ubuntu 24.04's AppArmor restriction.
USERNS_SYSCTLS = (("kernel.unprivileged_userns_clone", "=1"), ("user.max_user_namespaces", " > 0"),
                  ("kernel.apparmor_restrict_unprivileged_userns", "=0"))
DAEMON_RECORD_NAME = "daemon_frames.log"   # the daemon's own consumption-order log (daemon.log is its stderr)


class HilError(RuntimeError):
    """The HIL run could not be set up or did not complete (one clear line)."""


@dataclass
class HilPlan:
    """What the inner orchestrator does; written as JSON, run inside the namespace."""

    daemon_cmd: list[str]
    sim_cmd: list[str]
    workdir: str
    setup_lo: bool
    record_path: str | None = None
    bus_kwargs: dict[str, Any] = field(default_factory=dict)
    # Fault times, s: from the simulator's first frame on the bus (one of ``sim_frame_ids``) when the
    # run is recorded, else from the launch. The simulator's start-up (imports, plant JIT) takes
    # 2 s on a quiet machine and over 10 s on a loaded one: a wall-clock time from the launch
    # could kill it before it ever sent a frame.
    kill_sim_at_s: float | None = None
    restart_sim_cmd: list[str] | None = None
    restart_sim_at_s: float | None = None
    timeout_s: float = 300.0
    sim_frame_ids: list[int] = field(default_factory=list)
    # SIGSTOP the daemon at this time (s) after its first command on the bus (one of
    # ``daemon_frame_ids``; needs the recording) for ``stop_daemon_for_s``, then SIGCONT.
    stop_daemon_at_s: float | None = None
    stop_daemon_for_s: float = 0.0
    daemon_frame_ids: list[int] = field(default_factory=list)
    record_ids: list[int] | None = None     # record only these frame IDs (None: every frame)
    sample_every_s: float | None = None     # sample the daemon's RSS and open descriptors (soak)
    # More programs on the bus (a diagnostic tester): started after the daemon, ended with SIGTERM before it.
    extra_cmds: list[list[str]] = field(default_factory=list)


def vcan_up(channel: str = "vcan0") -> bool:
    dev = SYS_CLASS_NET / channel
    if not dev.exists():
        return False
    try:
        flags = int((dev / "flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)  # IFF_UP


def choose_bus(requested: str) -> str:
    if requested == "auto":
        return "vcan0" if vcan_up() else "isolated"
    if requested == "vcan0" and not vcan_up():
        raise HilError("--bus vcan0: there is no vcan0 that is up on this machine (create it with "
                       "'ip link add dev vcan0 type vcan && ip link set vcan0 up', or use --bus isolated)")
    if requested not in ("vcan0", "isolated"):
        raise HilError(f"unknown --bus {requested!r} (vcan0, isolated, auto)")
    return requested


def write_bus_config(src: str | Path, dst: Path, interface: str) -> dict[str, Any]:
    """A copy of bus.yaml with ``interface`` set; returns the python-can kwargs of that interface."""
    data = yaml.safe_load(Path(src).read_text())
    data["interface"] = interface
    write_text(dst, yaml.safe_dump(data, sort_keys=False))
    return {"interface": interface, "fd": data.get("fd", False), **data[interface]}


def namespace_prefix() -> list[str]:
    unshare = shutil.which("unshare")
    if unshare is None or shutil.which("ip") is None:
        raise HilError("--bus isolated needs util-linux 'unshare' and iproute2 'ip' (apt-get install util-linux "
                       "iproute2)")
    if os.geteuid() == 0:
        return [unshare, "--net", "--"]
    return [unshare, "--user", "--map-root-user", "--net", "--"]


def userns_settings() -> str:
    """The kernel settings that allow unprivileged user namespaces, with their values here."""
    parts = []
    for name, want in USERNS_SYSCTLS:
        path = Path("/proc/sys") / name.replace(".", "/")
        try:
            now = path.read_text().strip()
        except OSError:
            now = "absent here"
        parts.append(f"sysctl {name}{want} (now {now})")
    return ", ".join(parts)


def probe_namespace(prefix: list[str]) -> None:
    """Enter and leave a namespace as the launcher will (``prefix`` + ``true``); HilError saying what
    is needed when the kernel refuses (no root/CAP_SYS_ADMIN, unprivileged user namespaces off)."""
    try:
        res = subprocess.run([*prefix, "true"], capture_output=True, text=True, timeout=PROBE_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        res = subprocess.CompletedProcess(prefix, 1, "", str(exc))
    if res.returncode == 0:
        return
    lines = res.stderr.strip().splitlines()
    why = lines[-1] if lines else f"exit status {res.returncode}"
    command = " ".join(["unshare", *prefix[1:-1]])
    raise HilError(f"--bus isolated: cannot create the run's private network namespace ({command}: {why}). "
                   f"It needs root with CAP_SYS_ADMIN (sudo; not in a container without it), or, as a normal "
                   f"user, unprivileged user namespaces enabled: {userns_settings()}. "
                   f"Or run on vcan0 (--bus vcan0) where it exists and is up.")


def launch(plan: HilPlan, *, isolated: bool, status_hint: str = "") -> int:
    """Run the plan (inside a fresh namespace when ``isolated``); returns its exit status. A status
    line on stderr (``savgs.progress``) shows the wall time so far and ``status_hint``."""
    plan_path = Path(plan.workdir) / "plan.json"
    write_text(plan_path, json.dumps(asdict(plan), indent=1))
    cmd = [sys.executable, "-m", "savgs.hil", str(plan_path)]
    if isolated:
        cmd = namespace_prefix() + cmd
    proc = subprocess.Popen(cmd)
    deadline = time.monotonic() + plan.timeout_s + STARTUP_GRACE_S + STOP_GRACE_S
    try:
        with progress.bar(f"HIL run: daemon and simulator processes ({status_hint})",
                          bar_format="{desc}: {elapsed} wall") as shown:
            while (status := proc.poll()) is None:
                if time.monotonic() > deadline:
                    raise HilError(f"HIL run did not finish within {plan.timeout_s:.0f} s (+ grace)")
                time.sleep(POLL_S)
                shown.update(0)
            return status
    finally:  # also on Ctrl-C/SIGTERM: SIGTERM lets the inner orchestrator stop and reap both processes
        reap(proc, grace_s=STOP_GRACE_S)


# ----------------------------------------------------------------------------- inner side

def _setup_lo() -> None:
    for args in (["ip", "link", "set", "lo", "up"], ["ip", "route", "add", MULTICAST_ROUTE, "dev", "lo"]):
        subprocess.run(args, check=True, capture_output=True)
    routes = subprocess.run(["ip", "-o", "link"], check=True, capture_output=True, text=True).stdout
    names = [line.split(":")[1].strip() for line in routes.splitlines()]
    if names != ["lo"]:
        raise HilError(f"isolated namespace is not lo-only: {names}")


class _FirstFrame(can.Listener):
    """The monotonic time the first of ``ids`` is seen on the bus."""

    def __init__(self, ids: list[int]) -> None:
        self.ids = frozenset(ids)
        self.at_s: float | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if self.at_s is None and msg.arbitration_id in self.ids:
            self.at_s = time.monotonic()


def run_plan(plan: HilPlan) -> int:
    """The inner orchestrator: daemon, (recorder), simulator, faults, orderly stop."""
    if plan.setup_lo:
        _setup_lo()
    workdir = Path(plan.workdir)
    logs = {name: open(workdir / f"{name}.log", "w") for name in ("daemon", "sim", "sim_restart", "extra")}  # noqa: SIM115
    daemon = sim = None
    extras: list[subprocess.Popen] = []
    recorder = notifier = bus = None
    first_frame: _FirstFrame | None = None
    first_command: _FirstFrame | None = None
    status: dict[str, Any] = {"sim_exit": None, "daemon_exit": None, "sim_restart_exit": None}
    try:
        if plan.record_path:
            filters = None if plan.record_ids is None else [{"can_id": i, "can_mask": 0x7FF, "extended": False}
                                                             for i in plan.record_ids]
            bus = can.Bus(**plan.bus_kwargs, can_filters=filters)
            recorder = can.Logger(plan.record_path)
            first_frame = _FirstFrame(plan.sim_frame_ids)
            first_command = _FirstFrame(plan.daemon_frame_ids)
            notifier = can.Notifier(bus, [recorder, first_frame, first_command])
            time.sleep(RECORDER_START_S)
        daemon = subprocess.Popen(plan.daemon_cmd, stdout=subprocess.DEVNULL, stderr=logs["daemon"])
        extras.extend(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=logs["extra"]) for cmd in plan.extra_cmds)
        sim = subprocess.Popen(plan.sim_cmd, stdout=subprocess.DEVNULL, stderr=logs["sim"])
        t_start = time.monotonic()
        killed = restarted = stopped = False
        deadline = t_start + plan.timeout_s + STARTUP_GRACE_S
        samples: list[list[float]] = []
        next_sample = t_start
        while time.monotonic() < deadline and daemon.poll() is None:
            if plan.sample_every_s is not None and time.monotonic() >= next_sample:
                sample = process_sample(daemon.pid)
                if sample is not None:
                    samples.append([time.monotonic() - t_start, *sample])
                next_sample += plan.sample_every_s
            t_cmd = None if first_command is None else first_command.at_s
            if (plan.stop_daemon_at_s is not None and not stopped and t_cmd is not None
                    and time.monotonic() - t_cmd >= plan.stop_daemon_at_s):
                status["daemon_stopped_s"] = time.time()
                os.kill(daemon.pid, signal.SIGSTOP)
                time.sleep(plan.stop_daemon_for_s)
                os.kill(daemon.pid, signal.SIGCONT)
                status["daemon_continued_s"] = time.time()
                stopped = True
            t_faults = t_start if first_frame is None else first_frame.at_s
            elapsed = -math.inf if t_faults is None else time.monotonic() - t_faults
            if plan.kill_sim_at_s is not None and not killed and elapsed >= plan.kill_sim_at_s:
                sim.kill()
                sim.wait()
                killed = True
            restart_pending = plan.restart_sim_cmd is not None and not restarted
            if killed and restart_pending and plan.restart_sim_at_s is not None and elapsed >= plan.restart_sim_at_s:
                sim = subprocess.Popen(plan.restart_sim_cmd, stdout=subprocess.DEVNULL, stderr=logs["sim_restart"])
                restarted = True
            elif sim.poll() is not None and not (killed and restart_pending):
                break
            time.sleep(POLL_S)
        if plan.sample_every_s is not None:
            status["daemon_samples"] = samples
        status["extra_exits"] = [reap(p, grace_s=STOP_GRACE_S) if p.poll() is None else p.returncode for p in extras]
        key = "sim_restart_exit" if restarted else "sim_exit"
        status[key] = sim.wait(timeout=STOP_GRACE_S) if sim.poll() is not None else reap(sim, grace_s=STOP_GRACE_S)
        status["daemon_exit"] = daemon.returncode if daemon.poll() is not None else reap(daemon, grace_s=STOP_GRACE_S)
    finally:
        for p in extras:
            reap(p, signal.SIGKILL, grace_s=STOP_GRACE_S)
        reap(sim, signal.SIGKILL, grace_s=STOP_GRACE_S)
        reap(daemon, signal.SIGKILL, grace_s=STOP_GRACE_S)
        if notifier is not None:
            notifier.stop()
        if recorder is not None:
            recorder.stop()
        if bus is not None:
            bus.shutdown()
        for fh in logs.values():
            fh.close()
    write_text(workdir / "inner.json", json.dumps(status))
    return 0 if status["daemon_exit"] == 0 and status["sim_exit"] in (0, None) else 1


PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def process_sample(pid: int) -> tuple[int, int] | None:
    """(resident set size [bytes], open file descriptors) of process ``pid`` (None once it is gone)."""
    try:
        rss_pages = int(Path(f"/proc/{pid}/statm").read_text().split()[1])
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except (OSError, ValueError, IndexError):
        return None
    return rss_pages * PAGE_BYTES, fds


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    signal.signal(signal.SIGTERM, _interrupt)   # the launcher's SIGTERM runs run_plan's finally (reaps both)
    plan = HilPlan(**json.loads(Path(args[0]).read_text()))
    try:
        return run_plan(plan)
    except (HilError, subprocess.CalledProcessError, OSError) as exc:
        print(f"savgs hil: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("savgs hil: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())


# ----------------------------------------------------------------------------- launcher side

@dataclass(frozen=True)
class HilRun:
    sim_metrics: dict[str, Any]
    daemon_summary: dict[str, Any]
    ground_truth_path: Path
    record_path: Path | None
    bus: str
    workdir: Path
    daemon_record_path: Path | None = None   # the daemon's consumption-order log (record=True)


@dataclass(frozen=True)
class HilRequest:
    scenario: str
    duration_s: float
    bus: str                      # vcan0 | isolated | auto
    exo_angle_deg: float
    artifact_path: str
    controller_config: str
    vehicle_path: str
    corner: str
    sim_config: str
    daemon_config: str
    bus_config: str
    workdir: Path
    seed: int | None = None
    limits: str | None = None
    record: bool = False
    kill_sim_at_s: float | None = None
    restart_sim_at_s: float | None = None
    # Another program in the simulator's place (fault injection, replay): "{bus_yaml}" in it is
    # replaced by the run's bus config, "{workdir}" by the run's directory.
    sim_cmd_template: tuple[str, ...] | None = None
    # The daemon's control_law.args instead of artifact/vehicle/controller_config (the full car:
    # one artifact per axle); and an override of ecu.supervisor.fault_domain.
    law_args: dict[str, Any] | None = None
    fault_domain: str | None = None
    # Extra start-up allowance on top of STARTUP_GRACE_S, s (the full car's plant compiles longer,
    # and a restarted simulator compiles again).
    extra_startup_s: float = 0.0
    firmware: str | None = None   # python | c: the daemon's firmware build (None: the daemon YAML's)
    stop_daemon_at_s: float | None = None     # SIGSTOP the daemon this long after its first command (needs record)
    stop_daemon_for_s: float = 0.0
    record_daemon: bool = True                # with record: the daemon's own consumption log too
    record_frames: tuple[str, ...] | None = None   # with record: only these frames on the bus log (None: all)
    sample_every_s: float | None = None       # sample the daemon's RSS and descriptors into inner.json
    # More programs on the bus ("{bus_yaml}" and "{daemon_yaml}" replaced by the run's configs).
    extra_cmd_templates: tuple[tuple[str, ...], ...] = ()


def _sensor_frame_ids(sim_config: str | Path) -> list[int]:
    """IDs of the frames the simulator sends (its network's input frames)."""
    codec, network = load_contract(load_sim_config(sim_config).files.network)
    return [codec.frames[f].frame_id for f in network.input_frames]


def _frame_ids(sim_config: str | Path, names: tuple[str, ...] | None) -> list[int] | None:
    if names is None:
        return None
    codec, _ = load_contract(load_sim_config(sim_config).files.network)
    return [codec.frames[n].frame_id for n in names]


def _command_frame_ids(sim_config: str | Path) -> list[int]:
    """IDs of the daemon's command frames."""
    codec, network = load_contract(load_sim_config(sim_config).files.network)
    return [codec.frames[f].frame_id for f in network.command_frames]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "savgs", *args]


def run_hil(req: HilRequest) -> HilRun:
    """Start daemon and simulator as two processes on the chosen bus; collect both sides."""
    bus = choose_bus(req.bus)
    if bus == "isolated":
        probe_namespace(namespace_prefix())
    work = req.workdir
    work.mkdir(parents=True, exist_ok=True)
    interface = "socketcan" if bus == "vcan0" else "udp_multicast"
    bus_yaml = work / "bus.yaml"
    kwargs = write_bus_config(req.bus_config, bus_yaml, interface)
    daemon_data = read_yaml(req.daemon_config)   # a merge patch resolved against its base
    if daemon_data.get("network") is not None:    # relative to the original file, not to the copy
        daemon_data["network"] = str((Path(req.daemon_config).resolve().parent / daemon_data["network"]).resolve())
    daemon_data["control_law"]["args"] = req.law_args if req.law_args is not None else {
        "artifact": str(Path(req.artifact_path).resolve()), "vehicle": str(Path(req.vehicle_path).resolve()),
        "controller_config": str(Path(req.controller_config).resolve())}
    if req.fault_domain is not None:
        daemon_data["ecu"]["supervisor"]["fault_domain"] = req.fault_domain
    if req.firmware is not None:
        daemon_data["firmware"] = req.firmware
    daemon_data["paths"] = {"timing_histogram": str(work / "daemon_timing.json"),
                            "summary": str(work / "daemon_summary.json")}
    if isinstance(daemon_data.get("diagnostics"), dict):   # the run's own ECU memory, not the user's
        daemon_data["diagnostics"]["store"] = {"dtc_memory": str(work / "nvm" / "dtc_memory.json"),
                                               "calibration": str(work / "nvm" / "calibration.json")}
    daemon_yaml = work / "daemon.yaml"
    write_text(daemon_yaml, yaml.safe_dump(daemon_data, sort_keys=False))
    daemon_cmd = _cli("daemon", "--daemon-config", str(daemon_yaml), "--bus-config", str(bus_yaml),
                      "--exo-angle-deg", repr(req.exo_angle_deg))

    def sim_cmd(out_dir: str) -> list[str]:
        if req.sim_cmd_template is not None:
            return [a.replace("{bus_yaml}", str(bus_yaml)).replace("{workdir}", str(work))
                    for a in req.sim_cmd_template]
        cmd = _cli("sim", "--sim-config", req.sim_config, "--scenario", req.scenario, "--bus-config", str(bus_yaml),
                   "--duration", repr(req.duration_s), "--out", str(work / out_dir))
        if req.seed is not None:
            cmd += ["--seed", str(req.seed)]
        if req.limits is not None:
            cmd += ["--limits", req.limits]
        return cmd

    record_path = work / "bus.log" if req.record else None
    daemon_record_path = work / DAEMON_RECORD_NAME if req.record and req.record_daemon else None
    if daemon_record_path is not None:
        daemon_cmd += ["--record", str(daemon_record_path)]
    plan = HilPlan(daemon_cmd=daemon_cmd, sim_cmd=sim_cmd("sim"), workdir=str(work), setup_lo=bus == "isolated",
                   record_path=str(record_path) if record_path else None, bus_kwargs=kwargs,
                   kill_sim_at_s=req.kill_sim_at_s,
                   restart_sim_cmd=sim_cmd("sim_restart") if req.restart_sim_at_s is not None else None,
                   restart_sim_at_s=req.restart_sim_at_s,
                   timeout_s=req.duration_s * 3 + STARTUP_GRACE_S + req.extra_startup_s,
                   sim_frame_ids=_sensor_frame_ids(req.sim_config), stop_daemon_at_s=req.stop_daemon_at_s,
                   stop_daemon_for_s=req.stop_daemon_for_s, daemon_frame_ids=_command_frame_ids(req.sim_config),
                   record_ids=_frame_ids(req.sim_config, req.record_frames), sample_every_s=req.sample_every_s,
                   extra_cmds=[[a.replace("{bus_yaml}", str(bus_yaml)).replace("{daemon_yaml}", str(daemon_yaml))
                                for a in t] for t in req.extra_cmd_templates])
    status = launch(plan, isolated=bus == "isolated",
                    status_hint=f"{req.scenario}, {req.duration_s:g} s after a start-up of a few s, {bus}")
    if not (work / "inner.json").exists():
        who = "the namespace launcher (unshare) or the orchestrator" if bus == "isolated" else "the orchestrator"
        raise HilError(f"the HIL run did not start: {who} exited with status {status} before writing its status "
                       f"(its error is printed above); logs in {work}")
    inner = _read_json(work / "inner.json", "the inner orchestrator's status")
    summary = _read_json(work / "daemon_summary.json", "the daemon summary")
    sim_dir = work / ("sim_restart" if req.restart_sim_at_s is not None else "sim")
    plays_sim = req.sim_cmd_template is None and (req.kill_sim_at_s is None or req.restart_sim_at_s is not None)
    metrics = _read_json(sim_dir / "metrics.json", "the simulator metrics") if plays_sim else {}
    if status != 0 and req.kill_sim_at_s is None:
        raise HilError(f"HIL run failed (exits {inner}); logs in {work}")
    return HilRun(metrics, summary, sim_dir / "groundtruth.npz", record_path, bus, work, daemon_record_path)


@contextlib.contextmanager
def work_directory(keep_in: Path | None, prefix: str = "savgs-hil-") -> Iterator[Path]:
    """The directory of a run's files: ``keep_in`` when given (always kept), else a temporary one,
    removed when the block ends or is interrupted and kept when it raises ``HilError`` (whose
    message names it: the daemon's and the simulator's logs are there), unless still empty."""
    if keep_in is not None:
        yield Path(keep_in)
        return
    work = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield work
    except HilError:
        if not any(work.iterdir()):   # refused before anything was written: nothing to keep
            work.rmdir()
        raise
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    shutil.rmtree(work, ignore_errors=True)


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise HilError(f"{what} is missing or unreadable ({path}: {exc}); logs in {path.parent}") from None
