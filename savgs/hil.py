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
t, restart it at t'); when the simulator is done it stops the daemon with SIGTERM and waits
for its summary.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml

from common.atomic import write_text
from common.procs import reap
from dbc.contract import load_contract
from sim_bridge.node import load_sim_config

MULTICAST_ROUTE = "224.0.0.0/4"
SYS_CLASS_NET = Path("/sys/class/net")
STARTUP_GRACE_S = 60.0       # JIT compile, alpha map, imports: generous on a loaded 2-core VM
STOP_GRACE_S = 15.0          # SIGTERM -> summary written
RECORDER_START_S = 0.3       # let the recorder join before the first frame
POLL_S = 0.05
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


def launch(plan: HilPlan, *, isolated: bool) -> int:
    """Run the plan (inside a fresh namespace when ``isolated``); returns its exit status."""
    plan_path = Path(plan.workdir) / "plan.json"
    write_text(plan_path, json.dumps(asdict(plan), indent=1))
    cmd = [sys.executable, "-m", "savgs.hil", str(plan_path)]
    if isolated:
        cmd = namespace_prefix() + cmd
    proc = subprocess.Popen(cmd)
    try:
        return proc.wait(timeout=plan.timeout_s + STARTUP_GRACE_S + STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        raise HilError(f"HIL run did not finish within {plan.timeout_s:.0f} s (+ grace)") from None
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
    status: dict[str, Any] = {"sim_exit": None, "daemon_exit": None, "sim_restart_exit": None}
    try:
        if plan.record_path:
            bus = can.Bus(**plan.bus_kwargs)
            recorder = can.Logger(plan.record_path)
            first_frame = _FirstFrame(plan.sim_frame_ids)
            notifier = can.Notifier(bus, [recorder, first_frame])
            time.sleep(RECORDER_START_S)
        daemon = subprocess.Popen(plan.daemon_cmd, stdout=subprocess.DEVNULL, stderr=logs["daemon"])
        extras.extend(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=logs["extra"]) for cmd in plan.extra_cmds)
        sim = subprocess.Popen(plan.sim_cmd, stdout=subprocess.DEVNULL, stderr=logs["sim"])
        t_start = time.monotonic()
        killed = restarted = False
        deadline = t_start + plan.timeout_s + STARTUP_GRACE_S
        while time.monotonic() < deadline and daemon.poll() is None:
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
    # replaced by the run's bus config.
    sim_cmd_template: tuple[str, ...] | None = None
    # More programs on the bus ("{bus_yaml}" and "{daemon_yaml}" replaced by the run's configs).
    extra_cmd_templates: tuple[tuple[str, ...], ...] = ()


def _sensor_frame_ids(sim_config: str | Path) -> list[int]:
    """IDs of the frames the simulator sends (its network's input frames)."""
    codec, network = load_contract(load_sim_config(sim_config).files.network)
    return [codec.frames[f].frame_id for f in network.input_frames]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "savgs", *args]


def run_hil(req: HilRequest) -> HilRun:
    """Start daemon and simulator as two processes on the chosen bus; collect both sides."""
    bus = choose_bus(req.bus)
    work = req.workdir
    work.mkdir(parents=True, exist_ok=True)
    interface = "socketcan" if bus == "vcan0" else "udp_multicast"
    bus_yaml = work / "bus.yaml"
    kwargs = write_bus_config(req.bus_config, bus_yaml, interface)
    daemon_data = yaml.safe_load(Path(req.daemon_config).read_text())
    daemon_data["control_law"]["args"] = {"artifact": str(Path(req.artifact_path).resolve()),
                                          "vehicle": str(Path(req.vehicle_path).resolve()),
                                          "controller_config": str(Path(req.controller_config).resolve())}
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
            return [a.replace("{bus_yaml}", str(bus_yaml)) for a in req.sim_cmd_template]
        cmd = _cli("sim", "--sim-config", req.sim_config, "--scenario", req.scenario, "--bus-config", str(bus_yaml),
                   "--duration", repr(req.duration_s), "--out", str(work / out_dir))
        if req.seed is not None:
            cmd += ["--seed", str(req.seed)]
        if req.limits is not None:
            cmd += ["--limits", req.limits]
        return cmd

    record_path = work / "bus.log" if req.record else None
    daemon_record_path = work / DAEMON_RECORD_NAME if req.record else None
    if daemon_record_path is not None:
        daemon_cmd += ["--record", str(daemon_record_path)]
    plan = HilPlan(daemon_cmd=daemon_cmd, sim_cmd=sim_cmd("sim"), workdir=str(work), setup_lo=bus == "isolated",
                   record_path=str(record_path) if record_path else None, bus_kwargs=kwargs,
                   kill_sim_at_s=req.kill_sim_at_s,
                   restart_sim_cmd=sim_cmd("sim_restart") if req.restart_sim_at_s is not None else None,
                   restart_sim_at_s=req.restart_sim_at_s, timeout_s=req.duration_s * 3 + STARTUP_GRACE_S,
                   sim_frame_ids=_sensor_frame_ids(req.sim_config),
                   extra_cmds=[[a.replace("{bus_yaml}", str(bus_yaml)).replace("{daemon_yaml}", str(daemon_yaml))
                                for a in t] for t in req.extra_cmd_templates])
    status = launch(plan, isolated=bus == "isolated")
    inner = _read_json(work / "inner.json", "the inner orchestrator's status")
    summary = _read_json(work / "daemon_summary.json", "the daemon summary")
    sim_dir = work / ("sim_restart" if req.restart_sim_at_s is not None else "sim")
    plays_sim = req.sim_cmd_template is None and (req.kill_sim_at_s is None or req.restart_sim_at_s is not None)
    metrics = _read_json(sim_dir / "metrics.json", "the simulator metrics") if plays_sim else {}
    if status != 0 and req.kill_sim_at_s is None:
        raise HilError(f"HIL run failed (exits {inner}); logs in {work}")
    return HilRun(metrics, summary, sim_dir / "groundtruth.npz", record_path, bus, work, daemon_record_path)


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise HilError(f"{what} is missing or unreadable ({path}: {exc}); logs in {path.parent}") from None
