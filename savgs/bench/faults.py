"""``savgs bench faults``: the input-fault contract (README "Input faults") run case by case on a
real bus, and measured.

One job: for each ``FaultCase`` of ``CASES``, run the real daemon against a fault and report
DESIGN.md §8's keys: ``detected_ms``, ``safe_ms``, ``recovered_ms``, ``max_abs_speed_radps``,
``faulty_frames_used``, ``passed`` (and why, per check).

Where each case runs (``bus``):
- ``isolated``: ``savgs daemon`` and the fault process (``savgs.bench.fault_injector``) as two OS
  processes on udp_multicast inside a lo-only network namespace (``savgs.hil``), recorded on both
  sides. Every sensor-frame fault, the daemon-side view of a spoofed command (udp_multicast echoes
  the daemon's own frames: masquerade by echo count) and the daemon's SIGSTOP need two processes.
- ``virtual``: the daemon's cycle (``EcuCore``) and the simulator node with its drive
  (``SimNode``, ``sim_bridge.drive_link``) in one process on python-can's virtual bus
  (``savgs.sil.run_sil``) with the fault injector as a third node: the spoofed command's effect on
  the *drive* needs the drive model, not a second process.

Measured, not assumed. Times are from the first faulty frame (the injector's report; for the SIGSTOP
case the stop): ``detected_ms`` to the first daemon output that shows it (a command out of ACTIVE,
or a status/diagnosis frame with one of the case's cause bits), ``safe_ms`` to the first command in
SAFE (None if the case does not go SAFE), ``recovered_ms`` from the last faulty frame to the first
ACTIVE command after it (None if the daemon never left ACTIVE). ``max_abs_speed_radps``: the largest
commanded SL speed from the first to the last faulty frame (isolated: the daemon's SAVGS_CMD;
virtual: the speed the drive followed). Reactions are looked for until ``POST_S`` after the last
faulty frame (the fault process keeps the inputs valid for a while after, then stops).
``faulty_frames_used``: isolated, the daemon's own consumption log (``daemon --record``) replayed
through ``EcuCore`` in lockstep with a law that records what it is stepped with (the replay must
reproduce every recorded command and status frame: ``replay_mismatches`` 0), counting steps on a
value carrying a faulty frame's marker (``fault_injector.MARKERS``) plus ACTIVE commands sent while
the newest drained frame of an input was older than its timeout; virtual, the commands the drive
applied from the spoofer.

SecOC (``vehicle`` full): the MAC failure and the replayed authenticated frame exist only on the full
car's CAN FD network (classic frames have no room for an authenticator). Those cases run the same
way on the full car (the four-corner ``savgs daemon`` against ``savgs.bench.full_fault_injector``,
isolated), scored on the attacked corner's commands and the status frame; ``faulty_frames_used``
there counts the injector's faulty frames (its report lists them) that passed every check of the
ECU in the same exact replay of the daemon's consumption log (a superset of those used).
"""

from __future__ import annotations

import math
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from common.config import ConfigError
from dbc.codec import Codec, load_codec
from dbc.contract import Network
from savgs.bench import fault_injector as fi
from savgs.errors import UserError
from savgs.paths import (
    DEFAULT_BUS_CONFIG,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_DAEMON_CONFIG,
    DEFAULT_SIM_CONFIG,
    DEFAULT_VEHICLE_CONFIG,
)

MS_PER_S = 1000.0
WINDOW_START_S = 1.0        # fault window, after the daemon's first ACTIVE command (injector)
WINDOW_END_S = 1.5          # 0.5 s: the attack length
MAX_RUN_S = 60.0            # the injector's own limit (start-up on a loaded VM included)
STOP_AT_S = 1.5             # SIGSTOP this long after the daemon's first command
STOP_FOR_S = 0.024          # the 24 ms daemon stall
SLEW_CYCLES_ALLOWED = 3     # max |speed| may exceed the pre-fault one by this many slew steps (detection time)
BASELINE_S = 0.2            # commands this long before the fault give the reference speed
POST_S = 0.2                # the reaction to a fault is looked for until this long after its last frame
VIRTUAL_SCENARIO = "bump"
VIRTUAL_ATTACK_S = (1.0, 1.5)   # on the flat lead-in before the bump: the drive's own commands are small
TIMEOUT_BITS = ("TimeoutBodyAcc", "TimeoutWheel", "TimeoutActDrive")


@dataclass(frozen=True)
class FaultCase:
    """One row of the fault matrix (module docstring)."""

    name: str
    fault: str                          # savgs.bench.fault_injector fault ("none": a plain run)
    bus: str                            # isolated | virtual
    expect: tuple[str, ...]             # status/diagnosis bits that name the cause (any of them)
    degrades: bool                      # the daemon must leave ACTIVE
    stop_daemon: bool = False           # SIGSTOP the daemon for STOP_FOR_S
    forbid: tuple[str, ...] = ()        # bits that must stay 0 around the fault (a cause it is not)
    corner: str | None = None           # the full car: the attacked corner (None: the quarter car)


CASES: tuple[FaultCase, ...] = (
    FaultCase("silence", "silence", "isolated", TIMEOUT_BITS, True),
    FaultCase("crc", "crc", "isolated", ("CrcFailBodyAcc",), True),
    FaultCase("counter_frozen", "counter_frozen", "isolated", ("CounterFailBodyAcc",), True),
    FaultCase("counter_jumping", "counter_jump", "isolated", ("CounterFailBodyAcc",), True),
    FaultCase("masquerade_1x", "masquerade_1x", "isolated", ("CounterFailBodyAcc", "RateFailBodyAcc"), True),
    FaultCase("masquerade_3x", "masquerade_3x", "isolated", ("CounterFailBodyAcc", "RateFailBodyAcc"), True),
    FaultCase("masquerade_10x", "masquerade_10x", "isolated", ("CounterFailBodyAcc", "RateFailBodyAcc"), True),
    FaultCase("spoofed_command_daemon", "spoof_cmd", "isolated", ("Masquerade",), True),
    FaultCase("spoofed_command_drive", "spoof_cmd", "virtual", ("Masquerade",), True),
    FaultCase("wrong_dlc", "dlc", "isolated", ("FormatFailBodyAcc",), True),
    FaultCase("out_of_range", "range", "isolated", ("RangeFailBodyAcc",), True),
    FaultCase("implausible_angle_travel", "angle_travel", "isolated", ("PlausFailActDrive",), True),
    FaultCase("implausible_angle_rate", "angle_rate", "isolated", ("PlausFailActDrive",), True),
    FaultCase("drive_disabled", "drive_disabled", "isolated", ("DriveFault",), True),
    FaultCase("drive_overtemp", "drive_overtemp", "isolated", ("DriveFault",), True),
    FaultCase("unknown_id_flood", "unknown_flood", "isolated", (), False),
    FaultCase("daemon_sigstop", "none", "isolated", ("OwnStall",), False, stop_daemon=True, forbid=TIMEOUT_BITS),
    FaultCase("mac_failure", "mac", "isolated", ("AuthFailFL",), True, forbid=("CrcFailFL",), corner="FL"),
    FaultCase("replayed_frame", "replay", "isolated", ("AuthFailRR",), True, forbid=("CounterFailRR",), corner="RR"),
)


@dataclass(frozen=True)
class FaultsRequest:
    cases: tuple[str, ...] | None = None          # names; None: all
    out_dir: Path | None = None                   # keep each case's files here (None: a temporary directory)
    daemon_config: Path = DEFAULT_DAEMON_CONFIG
    sim_config: Path = DEFAULT_SIM_CONFIG
    bus_config: Path = DEFAULT_BUS_CONFIG
    controller_config: Path = DEFAULT_CONTROLLER_CONFIG
    vehicle_config: Path = DEFAULT_VEHICLE_CONFIG
    log: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True)


def select_cases(names: Sequence[str] | None) -> tuple[FaultCase, ...]:
    if not names:
        return CASES
    by_name = {c.name: c for c in CASES}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise UserError(f"unknown fault case {unknown[0]!r} (cases: {', '.join(by_name)})")
    return tuple(by_name[n] for n in names)


def run_faults(req: FaultsRequest) -> dict[str, Any]:
    """Every selected case; the DESIGN.md §8 object (``cases``, ``all_passed``)."""
    cases = select_cases(req.cases)
    codec = load_codec()
    with tempfile.TemporaryDirectory(prefix="savgs-faults-") as tmp:
        root = req.out_dir if req.out_dir is not None else Path(tmp)
        rows = []
        for case in cases:
            req.log(f"fault case {case.name} ({case.bus})")
            work = root / case.name
            if case.bus == "virtual":
                row = _run_virtual(case, req, codec)
            elif case.corner is not None:
                row = _run_isolated_full(case, work)
            else:
                row = _run_isolated(case, req, codec, work)
            req.log(f"  {'PASS' if row['passed'] else 'FAIL'} detected {row['detected_ms']} ms, safe "
                    f"{row['safe_ms']} ms, recovered {row['recovered_ms']} ms, max |speed| "
                    f"{row['max_abs_speed_radps']} rad/s, faulty frames used {row['faulty_frames_used']}, "
                    f"checks {row['checks']}")
            rows.append(row)
    return {"cases": rows, "all_passed": all(r["passed"] for r in rows)}


# ----------------------------------------------------------------------------- isolated (two processes)

def _artifact() -> str:
    from firmware_model.step import DEFAULT_ARTIFACT
    from savgs.controller_source import obtain_controller

    obtain_controller(None, config_path=str(DEFAULT_CONTROLLER_CONFIG), vehicle_path=str(DEFAULT_VEHICLE_CONFIG),
                      corner_name="rear")
    return str(Path(DEFAULT_ARTIFACT).resolve())


def _axle_artifacts(car: Any) -> None:
    """Each axle's default controller, synthesised where missing or stale (as ``_artifact``)."""
    from savgs.controller_source import obtain_controller

    for axle, a in car.params.axles.items():
        obtain_controller(None, config_path=str(car.config_path(a.controller_config)),
                          vehicle_path=str(car.vehicle_path), corner_name=axle)


def _run_isolated(case: FaultCase, req: FaultsRequest, codec: Codec, work: Path) -> dict[str, Any]:
    import json

    from savgs.hil import HilError, HilRequest, run_hil

    work.mkdir(parents=True, exist_ok=True)
    report_path = work / "injector.json"
    window = (WINDOW_START_S, WINDOW_END_S) if case.fault != "none" else (WINDOW_END_S, WINDOW_END_S)
    template = (sys.executable, "-m", "savgs.bench.fault_injector", "{bus_yaml}", repr(MAX_RUN_S), case.fault,
                repr(window[0]), repr(window[1]), str(report_path), "0.0")
    hil = HilRequest(scenario="bump", duration_s=MAX_RUN_S, bus="isolated", exo_angle_deg=fi.EXO_OFFSET_DEG,
                     artifact_path=_artifact(), controller_config=str(req.controller_config),
                     vehicle_path=str(req.vehicle_config), corner="rear", sim_config=str(req.sim_config),
                     daemon_config=str(req.daemon_config), bus_config=str(req.bus_config), workdir=work / "hil",
                     record=True, sim_cmd_template=template,
                     stop_daemon_at_s=STOP_AT_S if case.stop_daemon else None, stop_daemon_for_s=STOP_FOR_S)
    try:
        run = run_hil(hil)
    except HilError as exc:
        return _failed(case, f"run failed: {exc}")
    inj = json.loads(report_path.read_text()) if report_path.is_file() else {}
    inner = json.loads((work / "hil" / "inner.json").read_text())
    if case.stop_daemon:
        t0, t1 = inner.get("daemon_stopped_s"), inner.get("daemon_continued_s")
    else:
        t0, t1 = inj.get("first_faulty_s") or inj.get("window_start_s"), inj.get("last_faulty_s") or inj.get(
            "window_end_s")
    if t0 is None or t1 is None or run.daemon_record_path is None:
        return _failed(case, "the fault was never injected (the daemon did not reach ACTIVE?)")
    daemon_yaml = work / "hil" / "daemon.yaml"
    trace = read_daemon_log(run.daemon_record_path, codec)
    used, mismatches = faulty_inputs_used(run.daemon_record_path, daemon_yaml, codec)
    row = _scored(case, trace, float(t0), float(t1), run, used, mismatches, codec, daemon_yaml)
    counts = run.daemon_summary["ecu"]
    row["daemon_counts"] = {k: counts[k] for k in ("own_stalls", "masquerade_cycles", "foreign_frames",
                                                   "cmd_slewed") if k in counts}
    row["daemon_counts"]["inputs"] = {n: {k: v for k, v in s.items() if isinstance(v, int) and v}
                                      for n, s in counts["inputs"].items()}
    if case.fault == "unknown_flood":
        row["checks"]["flood_counted"] = counts["foreign_frames"] > 0
    row["passed"] = all(row["checks"].values())
    return row


@dataclass
class DaemonTrace:
    """What the daemon produced (its consumption log's transmitted frames) and drained."""

    commands: list[tuple[float, str, float]]             # now_s, mode, SL speed command
    status: list[tuple[float, dict[str, float]]]         # now_s, signals of SAVGS_STATUS and SAVGS_DIAG merged
    drained_last: list[tuple[float, dict[int, float]]]   # per produced command: newest drained stamp per ID


def read_daemon_log(path: Path, codec: Codec, network: Network | None = None,
                    corner: str | None = None) -> DaemonTrace:
    """The trace of ``corner`` of ``network`` (default: the quarter car's contract and its corner)."""
    from savgs.replay.contract import SHIPPED_NETWORK

    net = network or SHIPPED_NETWORK
    wiring = net.corner(corner) if corner is not None else net.corners[0]
    mode_ref, speed_ref = wiring.command["mode"], wiring.command["sl_speed_cmd_rad_s"]
    modes = codec.choices(mode_ref.frame, mode_ref.signal)
    status_frames = net.status.frames
    commands: list[tuple[float, str, float]] = []
    status: list[tuple[float, dict[str, float]]] = []
    newest: dict[int, float] = {}
    drained: list[tuple[float, dict[int, float]]] = []
    for msg in can.LogReader(str(path)):
        if msg.is_rx:
            newest[msg.arbitration_id] = max(newest.get(msg.arbitration_id, -math.inf), msg.timestamp)
            continue
        d = codec.decode(msg)
        if d.name == mode_ref.frame:
            commands.append((msg.timestamp, modes.get(int(d.signals[mode_ref.signal]), "?"),
                             d.signals[speed_ref.signal]))
            drained.append((msg.timestamp, dict(newest)))
        elif d.name in status_frames:
            if status and status[-1][0] == msg.timestamp:
                status[-1][1].update(d.signals)
            else:
                status.append((msg.timestamp, dict(d.signals)))
    return DaemonTrace(commands, status, drained)


def stale_commands(trace: DaemonTrace, codec: Codec, daemon_yaml: Path) -> int:
    """ACTIVE commands sent while some input's newest drained frame was older than its timeout (the
    run's daemon config): a stale value used."""
    from daemon.main import load_daemon_config

    cfg = load_daemon_config(daemon_yaml)
    timeouts = {codec.frames[n].frame_id: c.timeout_periods * (codec.frames[n].cycle_time_s or 0.0)
                for n, c in cfg.ecu.inputs.items()}
    stale = 0
    for (t, mode, _), (_, newest) in zip(trace.commands, trace.drained_last, strict=True):
        if mode == "ACTIVE" and any(t - newest.get(i, -math.inf) > tmo for i, tmo in timeouts.items()):
            stale += 1
    return stale


class _Spy:
    """A control law that records the inputs it is stepped with (for ``faulty_inputs_used``)."""

    def __init__(self, law: Any, seen: list[Any]) -> None:
        self._law = law
        self._seen = seen

    @property
    def max_speed_rad_s(self) -> float:
        return self._law.max_speed_rad_s

    @property
    def rate_hz(self) -> float:
        return self._law.rate_hz

    def reset(self, inputs: Any, exo_angle_rad: float) -> None:
        self._law.reset(inputs, exo_angle_rad)

    def step(self, inputs: Any, exo_angle_rad: float) -> float:
        self._seen.append(inputs)
        return self._law.step(inputs, exo_angle_rad)


def _exact_replay(log_path: Path, daemon_yaml: Path, codec: Codec, wrap_law: Callable[[Any], Any] = lambda law: law,
                  observe: Callable[[Any], None] | None = None) -> int:
    """Lockstep replay of the daemon's consumption log with the daemon's laws (``wrap_law`` around
    them; ``observe`` sees the core): its mismatches."""
    from daemon.main import load_daemon_config
    from dbc.logs import read_meta
    from savgs.replay.lockstep import lockstep
    from savgs.replay.log import read_log
    from savgs.replay.session import ReplayRequest, daemon_law, replay_setup

    cfg = load_daemon_config(daemon_yaml)
    log = read_log(log_path, codec)
    meta = read_meta(log_path)
    setup = replay_setup(ReplayRequest(log=log_path, daemon_config=daemon_yaml), meta, log, codec, cfg)
    return lockstep(log, codec, setup, lambda: wrap_law(daemon_law(cfg, str(daemon_yaml))), consumption_order=True,
                    final_shutdown=(meta or {}).get("final_shutdown"), observe=observe).mismatches


def faulty_inputs_used(log_path: Path, daemon_yaml: Path, codec: Codec) -> tuple[int, int]:
    """Lockstep replay of the daemon's consumption log with a recording law: (steps on a value with
    a faulty frame's marker, replay mismatches)."""
    seen: list[Any] = []
    mismatches = _exact_replay(log_path, daemon_yaml, codec, lambda law: _Spy(law, seen))
    body_marker = fi.MARKERS[fi.BODY][1]
    angle_marker = fi.MARKERS[fi.DRIVE][1]
    used = sum(1 for x in seen if body_marker(x.sprung_acc_m_s2) or angle_marker(x.sl_angle_rad))
    return used, mismatches


def faulty_frames_passed(log_path: Path, daemon_yaml: Path, codec: Codec,
                         faulty: set[tuple[int, bytes]], since_s: float) -> tuple[int, int]:
    """Exact replay of the daemon's consumption log: (frames of ``faulty`` stamped at or after
    ``since_s`` that passed every check of the ECU, replay mismatches). The time matters: a replayed
    frame is a byte-exact copy of a genuine one sent before the fault."""
    passed = [0]

    def probe(core: Any) -> None:
        checked = core.reader.ingest

        def ingest(msg: can.Message, now_s: float) -> bool:
            ok = checked(msg, now_s)
            if ok and msg.timestamp >= since_s and (msg.arbitration_id, bytes(msg.data)) in faulty:
                passed[0] += 1
            return ok

        core.reader.ingest = ingest

    mismatches = _exact_replay(log_path, daemon_yaml, codec, observe=probe)
    return passed[0], mismatches


def _scored(case: FaultCase, trace: DaemonTrace, t0: float, t1: float, run: Any, used: int, mismatches: int,
            codec: Codec, daemon_yaml: Path) -> dict[str, Any]:
    """``score``'s row with the frames used (plus stale commands) and the replay's checks."""
    row = score(case, trace, t0, t1, run.daemon_summary["ecu"]["slew_step_radps"])
    row["faulty_frames_used"] = used + stale_commands(trace, codec, daemon_yaml)
    row["replay_mismatches"] = mismatches
    row["checks"]["replay_reproduces_the_daemon"] = mismatches == 0
    row["checks"]["no_faulty_frame_used"] = row["faulty_frames_used"] == 0
    return row


def _run_isolated_full(case: FaultCase, work: Path) -> dict[str, Any]:
    """A full-car case (module docstring): the four-corner daemon and the full-car injector, isolated."""
    import dataclasses
    import json

    from dbc.contract import FULL_NETWORK_PATH, load_contract
    from firmware_model.full_car import DEFAULT_FULL_CAR_PATH, load_full_car
    from savgs import full_car_mil as fcm
    from savgs.hil import HilError, run_hil
    from savgs.paths import DEFAULT_SCENARIOS_CONFIG
    from savgs.runners.full_car import FullLevelRequest, hil_request
    from sim_bridge.full_car_roads import full_car_inputs

    assert case.corner is not None
    work.mkdir(parents=True, exist_ok=True)
    report_path = work / "injector.json"
    template = (sys.executable, "-m", "savgs.bench.full_fault_injector", "{bus_yaml}", repr(MAX_RUN_S), case.fault,
                case.corner, repr(WINDOW_START_S), repr(WINDOW_END_S), str(report_path))
    try:
        car = load_full_car(DEFAULT_FULL_CAR_PATH)
        _axle_artifacts(car)
        inputs = full_car_inputs(car, str(DEFAULT_SCENARIOS_CONFIG), VIRTUAL_SCENARIO, fcm.PLANT_STEP_S)
        req = FullLevelRequest(fcm.FullCarRequest(scenario=VIRTUAL_SCENARIO), level="hil", bus="isolated",
                               fault_domain="corner", record=True)
        run = run_hil(dataclasses.replace(hil_request(req, inputs, work / "hil"), sim_cmd_template=template))
    except (HilError, ConfigError, UserError) as exc:
        return _failed(case, f"run failed: {exc}")
    inj = json.loads(report_path.read_text()) if report_path.is_file() else {}
    t0, t1 = inj.get("first_faulty_s"), inj.get("last_faulty_s")
    if t0 is None or t1 is None or run.daemon_record_path is None:
        return _failed(case, "the fault was never injected (the daemon did not reach ACTIVE?)")
    codec, network = load_contract(FULL_NETWORK_PATH)
    daemon_yaml = work / "hil" / "daemon.yaml"
    trace = read_daemon_log(run.daemon_record_path, codec, network, case.corner)
    faulty = {(int(i), bytes.fromhex(h)) for i, h in inj.get("faulty_frames", [])}
    used, mismatches = faulty_frames_passed(run.daemon_record_path, daemon_yaml, codec, faulty, float(t0))
    row = _scored(case, trace, float(t0), float(t1), run, used, mismatches, codec, daemon_yaml)
    frame = network.corner(case.corner).input_frames[0]
    counts = run.daemon_summary["ecu"]["inputs"][frame]
    row["checks"]["auth_failures_counted"] = counts["auth"] + counts["freshness"] > 0
    row["daemon_counts"] = {"inputs": {frame: {k: v for k, v in counts.items() if isinstance(v, int) and v}}}
    row["passed"] = all(row["checks"].values())
    return row


def _ms(t: float | None, t0: float) -> float | None:
    return None if t is None else round((t - t0) * MS_PER_S, 3)


def score(case: FaultCase, trace: DaemonTrace, t0: float, t1: float, slew_step_rad_s: float) -> dict[str, Any]:
    """The timing figures and checks of one isolated case from the daemon's trace."""
    t_react = t1 + POST_S     # a reaction to this fault comes before this (the run goes on after it)
    after = [c for c in trace.commands if t0 <= c[0] <= t_react]
    first_out = next((c[0] for c in after if c[1] != "ACTIVE"), None)
    first_bit = next((t for t, s in trace.status if t0 <= t <= t_react and any(s.get(b) for b in case.expect)),
                     None)
    detected = min((t for t in (first_out, first_bit) if t is not None), default=None)
    safe = next((c[0] for c in after if c[1] == "SAFE"), None)
    back = (next((c[0] for c in trace.commands if c[0] > t1 and c[1] == "ACTIVE"), None)
            if first_out is not None else None)
    window = [abs(c[2]) for c in trace.commands if t0 <= c[0] <= t1]
    before = [abs(c[2]) for c in trace.commands if t0 - BASELINE_S <= c[0] < t0 and c[1] == "ACTIVE"]
    max_speed = max(window, default=0.0)
    slew = slew_step_rad_s
    checks: dict[str, bool] = {"active_before_fault": bool(before)}
    if case.expect:
        checks["cause_bit_reported"] = first_bit is not None
    if case.degrades:
        checks["left_active"] = first_out is not None and first_out <= t1
        checks["recovered"] = back is not None
    else:
        checks["stayed_active"] = not any(c[1] != "ACTIVE" for c in trace.commands
                                          if t0 <= c[0] <= t1 + BASELINE_S) or case.stop_daemon
    checks["speed_not_driven"] = max_speed <= max(before, default=0.0) + SLEW_CYCLES_ALLOWED * slew
    for bit in case.forbid:
        checks[f"{bit}_not_blamed"] = not any(s.get(bit) for t, s in trace.status if t0 <= t <= t1 + BASELINE_S)
    return {"name": case.name, "bus": case.bus, "fault": case.fault, "detected_ms": _ms(detected, t0),
            "safe_ms": _ms(safe, t0), "recovered_ms": _ms(back, t1), "max_abs_speed_radps": max_speed,
            "faulty_frames_used": 0, "passed": False, "checks": checks}


def _failed(case: FaultCase, why: str) -> dict[str, Any]:
    return {"name": case.name, "bus": case.bus, "fault": case.fault, "detected_ms": None, "safe_ms": None,
            "recovered_ms": None, "max_abs_speed_radps": None, "faulty_frames_used": None, "passed": False,
            "checks": {"ran": False}, "error": why}


# ----------------------------------------------------------------------------- virtual (one process, drive model)

def _run_virtual(case: FaultCase, req: FaultsRequest, codec: Codec) -> dict[str, Any]:
    from daemon.main import load_daemon_config
    from dbc.contract import control_rate_hz, load_contract
    from savgs.runners.request import ConfigPaths, RunRequest
    from savgs.runners.setup import load_controller, load_setup
    from savgs.sil import run_sil
    from sim_bridge.node import SimNode, load_sim_config
    from sim_bridge.sensors import load_sensors

    try:
        configs = ConfigPaths(daemon=req.daemon_config, sim=req.sim_config, bus=req.bus_config,
                              controller=req.controller_config, vehicle=req.vehicle_config)
        run_req = RunRequest(scenario=VIRTUAL_SCENARIO, level="sil", configs=configs)
        setup = load_setup(run_req)
        law = load_controller(run_req, setup.corner)
        sim_cfg = load_sim_config(configs.sim)
        daemon_cfg = load_daemon_config(configs.daemon)
    except (ConfigError, UserError) as exc:
        return _failed(case, str(exc))
    net_codec, network = load_contract(sim_cfg.files.network)
    rate_hz = control_rate_hz(net_codec, network)
    node = SimNode(setup.corner, setup.actuator, setup.inputs, load_sensors(configs.sensors, rate_hz), net_codec,
                   sim_cfg.drive, network.corners[0], limit_set=setup.inputs.limits)
    injector = fi.Injector(net_codec, case.fault, fi.DEFAULT_SPRUNG_ACC_M_S2)
    t_start, t_end = VIRTUAL_ATTACK_S
    sent: list[float] = []
    states: list[tuple[float, str, bool]] = []

    def attacker(now_s: float) -> list[can.Message]:
        if not t_start <= now_s < t_end:
            return []
        frames = [m for m in injector.period(True)[0] if m.arbitration_id == net_codec.frame(fi.CMD).frame_id]
        for m in frames:
            m.timestamp = now_s + 0.25 / rate_hz   # between two of the ECU's commands
            sent.append(m.timestamp)
        return frames

    def on_cycle(now_s: float, ecu: Any, out: Sequence[can.Message]) -> None:
        states.append((now_s, ecu.state.name, ecu.own.cycle_masquerade))

    result = run_sil(node, daemon_cfg, net_codec, law, setup.inputs.theta_e_offset_deg, third_node=attacker,
                     on_cycle=on_cycle)
    t0, t1 = sent[0], sent[-1]
    truth = node.ground_truth()
    k0, k1 = math.ceil(t0 / truth.dt_s), math.ceil(t1 / truth.dt_s) + 1
    max_speed = float(max(abs(v) for v in truth.omega_cmd_rad_s[k0:k1]))
    used = sum(1 for row in node.link.log if row[4] == fi.ATTACK_SPEED_RAD_S and row[5] != 0.0)
    detected = next((t for t, st, masq in states if t >= t0 and (masq or st != "ACTIVE")), None)
    safe = next((t for t, st, _ in states if t >= t0 and st == "SAFE"), None)
    back = next((t for t, st, _ in states if t > t1 and st == "ACTIVE"), None)
    checks = {"cause_bit_reported": result.ecu_summary["masquerade_cycles"] > 0,
              "left_active": any(st != "ACTIVE" for t, st, _ in states if t0 <= t <= t1),
              "recovered": back is not None, "no_faulty_frame_used": used == 0,
              "speed_not_driven": max_speed < fi.ATTACK_SPEED_RAD_S / 2,
              "drive_rejected_spoofs": sum(node.link.rejected.values()) > 0}
    return {"name": case.name, "bus": case.bus, "fault": case.fault, "detected_ms": _ms(detected, t0),
            "safe_ms": _ms(safe, t0), "recovered_ms": _ms(back, t1), "max_abs_speed_radps": max_speed,
            "faulty_frames_used": used, "passed": all(checks.values()), "checks": checks,
            "drive_counts": node.link.counts()}
