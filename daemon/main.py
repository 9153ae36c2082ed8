"""The ECU daemon process: config, bus, RT setup, the fixed-rate loop, clean shutdown.

One job: run ``EcuCore`` on a real bus in real time (DESIGN.md §6). Each cycle drains the
bus (at most ``max_frames_per_cycle`` frames, oldest first). With
``scheduler.input_wait_periods`` it then waits on the bus up to that many periods after the
wake-up for a frame of every input not yet heard from this cycle (polling for the first
``scheduler.input_poll_us``, then blocking), so a simulator that sent late is used at once,
not a period later (``input_wait_expired`` counts the cycles whose wait ran out). It stamps
the cycle with ``time.time()`` *after* draining — the timebase of the frames' kernel
timestamps (socketcan, udp_multicast: CLOCK_REALTIME), never the time a frame was read —
calls ``EcuCore.cycle`` and sends what it returns. Deadlines are CLOCK_MONOTONIC
(scheduler.py).

Per cycle the loop records into ``daemon.timing``: wake lateness and compute time (the
scheduler), and on cycles where the controller ran, each input's age at use
(``now_s - frame timestamp``) and sensor-to-command latency (newest used frame's
timestamp to the ``time.time()`` right after SAVGS_CMD was sent; once per sensor sample,
see daemon/timing.py). The run summary also gives the loop's CPU use (``cpu_percent``:
process CPU time over wall time of the loop, percent of one core) and, with ``scheduler.phase_us``, the phase the
deadlines were put at on the CLOCK_REALTIME grid (scheduler.py).

The loop never raises: a bus receive or send error is counted; an exception in a cycle
forces SAFE, is counted, and a zero-speed command is still sent. SIGINT/SIGTERM stop the
loop; then a final SAFE zero-speed command and a status frame are sent, and the full
timing histograms and a run summary are written atomically.

With ``record_path`` the daemon records what it consumed (openpilot's process replay): a
python-can writer chosen by the suffix (candump ``.log``, ``.asc``, ``.blf``; ``.mf4`` is
converted at exit from the text the loop wrote, ``dbc.logs``) gets, per
cycle, every frame drained (oldest first, received: ``is_rx``) and then every frame the
cycle produced (``is_rx`` False, stamped with the cycle's ``now_s``), the shutdown frames
last; ``<log>.meta.json`` (``dbc.logs``) says so with ``consumption_order``. Lockstep replay of such a log
needs no guessing: the input frames between two recorded commands are what that cycle
drained, and the command's timestamp is its ``now_s`` (savgs/replay.py).

Under a service supervisor (systemd ``Type=notify``, ``$NOTIFY_SOCKET``) the loop says READY=1
after its first cycle, feeds the watchdog from completed cycles and says STOPPING=1 on the way
out (daemon/service.py); without one nothing of it runs.

``firmware`` (python | c, daemon/firmware.py) picks the build the cycle runs: the control law's
factory unless ``control_law.factory`` names one, and the codec (the C twin of the cantools
codec for c). The control laws come from ``make_control_laws``: that factory
("module:function"), called once per corner as
``factory(axle=..., **args)`` and refused if it reports a ``rate_hz`` other than the DBC's;
``run_daemon`` also accepts another factory (SIL, tests).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can

from common.atomic import write_text
from common.clock import grid_deadline_ns, realtime_offset_ns
from common.config import ConfigError, bounded, build, read_yaml
from common.paths import config_file
from common.rt import RealtimeConfig, RealtimeSetup, has_rt_priority, timer_slack_ns
from common.sdnotify import NotifyError
from common.signals import StopFlag, stop_on_signals
from common.units import NS_PER_S, NS_PER_US, PERCENT, US_PER_S
from daemon.diagnostics.config import DiagnosticsConfig
from daemon.ecu import ControlLaw, EcuConfig, EcuCore, check_ecu_wiring
from daemon.firmware import Firmware, firmware_codec, law_factory
from daemon.scheduler import Scheduler, SchedulerConfig, input_poll_s, make_waiter, sensor_period_start_s
from daemon.service import DaemonService, ServiceConfig
from daemon.timing import CycleTiming, TimingConfig
from dbc.bus import (
    DEFAULT_BUS_PATH,
    BusConfig,
    BusSetupError,
    bus_kwargs,
    echoes_own_frames,
    load_bus_config,
    open_bus,
)
from dbc.busload import MissingDataBitrate, bus_load
from dbc.codec import Codec
from dbc.contract import DEFAULT_NETWORK_PATH, Network, control_rate_hz, load_contract
from dbc.logs import (
    LOG_TIME_DECIMALS,
    FrameRecorder,
    LogFormatError,
    RunFiles,
    build_meta,
    check_log_suffix,
    write_meta,
)
from dbc.secoc import load_secoc

DEFAULT_CONFIG_PATH = config_file("daemon.yaml")
FACTORY_SEPARATOR = ":"
FULL_LOAD = 1.0   # worst-case bus load the configured rate may not exceed


class DaemonError(RuntimeError):
    """The daemon cannot start as configured; one line."""


@dataclass(frozen=True)
class ControlLawConfig:
    """``control_law``: where the firmware step comes from."""

    factory: str | None = None                       # "package.module:function"; None: the firmware's own
    args: dict[str, Any] = field(default_factory=dict)   # extra keyword arguments of the factory


@dataclass(frozen=True)
class PathsConfig:
    """``paths``: files written on exit (relative to the working directory)."""

    timing_histogram: str
    summary: str


@dataclass(frozen=True)
class DaemonConfig:
    """config/daemon.yaml."""

    rate_hz: float = bounded(gt=0, unit="Hz")    # not in the file: the command frames' cycle time (DBC)
    max_frames_per_cycle: int = bounded(gt=0)
    control_law: ControlLawConfig
    scheduler: SchedulerConfig
    realtime: RealtimeConfig
    ecu: EcuConfig
    timing: TimingConfig
    paths: PathsConfig
    network: str | None = None    # the wire contract (dbc/contract.py); None: the shipped config/network.yaml
    service: ServiceConfig = field(default_factory=ServiceConfig)   # under systemd (daemon/service.py)
    firmware: Firmware = "python"  # the build the ECU runs (daemon/firmware.py): python | c
    diagnostics: DiagnosticsConfig | None = None   # the UDS server (daemon/diagnostics/); None: none

    @property
    def network_path(self) -> Path:
        return Path(self.network) if self.network is not None else DEFAULT_NETWORK_PATH


def load_daemon_config(path: str | Path = DEFAULT_CONFIG_PATH) -> DaemonConfig:
    """Read config/daemon.yaml; the control rate comes from the network's DBC (set once:
    the command frames' GenMsgCycleTime). ``ConfigError`` names the file and the field."""
    source = str(path)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(source, "", "must be a mapping")
    if "rate_hz" in data:
        raise ConfigError(source, "rate_hz", "set by the DBC (GenMsgCycleTime of the command frames), not here")
    name = data.get("network")
    network = DEFAULT_NETWORK_PATH if name is None else Path(path).resolve().parent / str(name)
    rate_hz = control_rate_hz(*load_contract(network))
    return build(DaemonConfig, {**data, "rate_hz": rate_hz, "network": str(network)}, source)


def load_network(config: DaemonConfig) -> tuple[Codec, Network]:
    """The codec of the network's DBC and the resolved wire contract of ``config``."""
    return load_contract(config.network_path)


def ecu_codec(config: DaemonConfig, codec: Codec, source: str = str(DEFAULT_CONFIG_PATH)) -> Codec:
    """The codec the ECU cycle runs with: ``codec``, or its C twin with ``firmware: c`` (daemon/firmware.py)."""
    return firmware_codec(config.firmware, codec, source)


def make_control_laws(config: DaemonConfig, network: Network,
                      source: str = str(DEFAULT_CONFIG_PATH)) -> dict[str, ControlLaw]:
    """One control law per corner from ``control_law.factory``, called as
    ``factory(axle=<the corner's axle>, **args)``; every failure to find or build it is a
    ``ConfigError`` naming the config field, and a law discretised at another rate than the
    DBC's is refused."""
    spec = law_factory(config.firmware, config.control_law.factory)
    module_name, sep, func_name = spec.partition(FACTORY_SEPARATOR)
    where = "control_law.factory"
    if not sep or not module_name or not func_name:
        raise ConfigError(source, where, f"must be 'module:function', got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(source, where, f"cannot import {module_name!r}: {exc}") from None
    factory = getattr(module, func_name, None)
    if not callable(factory):
        raise ConfigError(source, where, f"{module_name} has no function {func_name!r}")
    # one instance per corner: each corner's controller has its own state
    laws = {c.name: _build_law(factory, spec, c.axle, config, source) for c in network.corners}
    return laws


def _build_law(factory: Callable[..., Any], spec: str, axle: str, config: DaemonConfig, source: str) -> ControlLaw:
    try:
        law = factory(axle=axle, **config.control_law.args)
    except ConfigError:
        raise
    except (ValueError, TypeError, OSError, LookupError) as exc:
        raise ConfigError(source, "control_law", f"{spec} failed: {exc}") from None
    for method in ("reset", "step"):
        if not callable(getattr(law, method, None)):
            raise ConfigError(source, "control_law.factory",
                              f"{spec} returned {type(law).__name__}, which has no {method}()")
    law_rate_hz = getattr(law, "rate_hz", None)   # the firmware reports the rate it was discretised at
    if isinstance(law_rate_hz, float | int) and not math.isclose(law_rate_hz, config.rate_hz):
        raise ConfigError(source, "control_law", f"the DBC's control rate is {config.rate_hz:g} Hz, but the law "
                          f"from {spec} was discretised at {law_rate_hz:g} Hz (re-run `savgs synth` at this rate)")
    return law


def check_bus_load(config: DaemonConfig, bus_config: BusConfig, codec_database: Any,
                   bus_source: str = "the bus config") -> float:
    """Worst-case bus load at ``rate_hz``; refuse a rate the bus cannot carry, and a bus config
    (``bus_source``) without the data bitrate the network's CAN FD frames need."""
    try:
        load = bus_load(codec_database, bus_config.bitrate, config.rate_hz, bus_config.data_bitrate).load_worst_case
    except MissingDataBitrate as exc:   # a classic bus config under an FD network
        raise DaemonError(f"{bus_source}: data_bitrate: not set, but the network's {exc} "
                          "(the full car: --bus-config config/bus_full.yaml)") from None
    if load > FULL_LOAD:
        raise DaemonError(f"rate_hz {config.rate_hz:g} needs {load:.0%} of the {bus_config.bitrate} bit/s bus "
                          "(worst case): the bus cannot carry it; lower the rate or raise the bitrate")
    return load


def check_phase(config: DaemonConfig) -> int | None:
    """``scheduler.phase_us`` in ns, refused unless it and the input wait after it lie within
    one period; None if unset."""
    phase_us = config.scheduler.phase_us
    period_us = US_PER_S / config.rate_hz
    wait_us = config.scheduler.input_wait_periods * period_us
    if not (phase_us or 0.0) + wait_us < period_us:
        raise DaemonError(f"scheduler.phase_us {phase_us or 0:g} us + the input wait {wait_us:g} us "
                          f"(input_wait_periods {config.scheduler.input_wait_periods:g}) must stay below "
                          f"the period {period_us:g} us at rate_hz {config.rate_hz:g}")
    return None if phase_us is None else round(phase_us * NS_PER_US)


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def check_record_path(path: str | Path) -> Path:
    """``path`` if its suffix names a python-can writer; ``DaemonError`` otherwise."""
    try:
        check_log_suffix(path)
    except LogFormatError as exc:
        raise DaemonError(f"--record {exc}") from None
    return Path(path)


def _open_service(config: DaemonConfig, bus_config: BusConfig) -> DaemonService:
    """The supervisor link of this run (off without ``$NOTIFY_SOCKET``); a malformed environment is a
    ``DaemonError``."""
    bus = bus_kwargs(bus_config)
    status = f"ECU cycling at {config.rate_hz:g} Hz on {bus['interface']} {bus.get('channel', '')}".rstrip()
    try:
        return DaemonService.from_env(config.service, status)
    except NotifyError as exc:
        raise DaemonError(f"service supervisor: {exc}") from None


def _open_recorder(path: str | Path, dbc_path: str | Path) -> FrameRecorder:
    try:
        return FrameRecorder(check_record_path(path), dbc_path)
    except LogFormatError as exc:
        raise DaemonError(f"--record {exc}") from None


def _record_meta(recorder: FrameRecorder, *, config: DaemonConfig, config_path: str | Path,
                 bus_config_path: str | Path, bus_config: BusConfig, dbc_path: str | Path,
                 exo_angle_deg: float, ecu_summary: dict[str, Any]) -> dict[str, Any]:
    """``<log>.meta.json`` of a daemon recording (``dbc.logs.build_meta``), in consumption order."""
    bus = {k: v for k, v in bus_kwargs(bus_config).items() if k in ("interface", "channel")}
    artifact = config.control_law.args.get("artifact")
    files = RunFiles(daemon_config=str(config_path), bus_config=str(bus_config_path), sim_config=None,
                     dbc=str(dbc_path), artifact=artifact if isinstance(artifact, str) else None,
                     controller_config=None)
    return build_meta(recorder.path, files, source="daemon", frames=recorder.frames_in + recorder.frames_out,
                      scenario=None, rate_hz=config.rate_hz, exo_angle_deg=exo_angle_deg, bus=bus,
                      cycle_latency_s=0.0,   # every produced frame carries its cycle's now_s
                      extra={"recorder": "daemon", "consumption_order": True, "final_shutdown": True,
                             "frames_drained": recorder.frames_in, "frames_produced": recorder.frames_out,
                             "daemon_summary": ecu_summary})


class _LoopCounters:
    __slots__ = ("input_wait_expired", "loop_faults", "rx_errors", "tx_errors")

    def __init__(self) -> None:
        self.rx_errors = self.tx_errors = self.loop_faults = self.input_wait_expired = 0


def run_daemon(config_path: str | Path = DEFAULT_CONFIG_PATH, bus_config_path: str | Path = DEFAULT_BUS_PATH, *,
               duration_s: float | None = None, summary_path: str | Path | None = None,
               control_law_factory: Callable[[DaemonConfig], dict[str, ControlLaw]] | None = None,
               stop: StopFlag | None = None, exo_angle_deg: float | None = None,
               log: Callable[[str], None] = _stderr, record_path: str | Path | None = None) -> dict[str, Any]:
    """Run the daemon until SIGINT/SIGTERM, ``stop``, or ``duration_s``; returns the run
    summary (also written to ``summary_path`` or ``paths.summary``). ``exo_angle_deg``
    overrides ``ecu.command.exo_angle_deg`` (a scenario's θ_e); ``record_path`` records what
    each cycle consumed and produced (module docstring)."""
    source = str(config_path)
    if record_path is not None:
        check_record_path(record_path)
    config = load_daemon_config(config_path)
    codec, network = load_network(config)
    secoc = load_secoc(codec, network)   # a missing or loose key file stops here, before anything runs
    dbc_path = network.dbc_path
    bus_config = load_bus_config(bus_config_path)
    load = check_bus_load(config, bus_config, codec.database, str(bus_config_path))
    phase_ns = check_phase(config)
    check_ecu_wiring(config.ecu, codec, network, source)   # config vs DBC first: no artifact load for a mistake
    cycle_codec = ecu_codec(config, codec, source)   # firmware: c without its C build stops here
    laws = control_law_factory(config) if control_law_factory else make_control_laws(config, network, source)
    timing = CycleTiming(config.timing, tuple(config.ecu.inputs))
    core = EcuCore(config.ecu, cycle_codec, network, laws, rate_hz=config.rate_hz, timing=timing, source=source,
                   exo_angle_deg=exo_angle_deg, own_frames_echoed=echoes_own_frames(bus_config),
                   secoc=secoc)
    service = _open_service(config, bus_config)
    if len(network.corners) > 1:   # a vehicle: each corner's own sensor-to-command latency too
        ids = {c.name: {codec.frame(f).frame_id for f in c.input_frames} for c in network.corners}
        timing.track_corners({name: [i for i, st in enumerate(core.validity.inputs) if st.frame_id in fids]
                              for name, fids in ids.items()})
    diag = _start_diagnostics(config, core, timing, codec, network, bus_config, config_path, bus_config_path)
    recorder = _open_recorder(record_path, dbc_path) if record_path is not None else None
    stop = stop or StopFlag()
    signals = contextlib.ExitStack()   # from here on a SIGTERM is a clean stop
    signals.enter_context(stop_on_signals(stop))
    rt = RealtimeSetup(config.realtime)
    report = rt.apply()
    try:
        waiter = make_waiter(config.scheduler)
    except Exception:
        rt.restore()
        signals.close()
        service.close()
        if recorder is not None:
            recorder.close()
        if diag is not None:
            diag.stop()
        raise
    report.timer_slack_ns = timer_slack_ns()      # as the wait strategy left it
    poll_s = input_poll_s(config.scheduler, has_rt_priority(), report.warnings)
    for line in [*report.lines(), *(diag.startup_lines if diag is not None else ())]:
        log(line)
    bus: can.BusABC | None = None
    counters = _LoopCounters()
    start_ns = time.monotonic_ns()
    cpu_start_s = time.process_time()
    try:
        bus = open_bus(bus_config)
        period_ns = round(NS_PER_S / config.rate_hz)
        end_ns = None if duration_s is None else start_ns + round(duration_s * NS_PER_S)
        body = _make_body(core, timing, bus, config.max_frames_per_cycle, counters, recorder,
                          config.scheduler.input_wait_periods / config.rate_hz, poll_s,
                          None if phase_ns is None else phase_ns / NS_PER_S, None if diag is None else diag.tick)
        scheduler = Scheduler(period_ns, waiter, timing)
        first_ns = None if phase_ns is None else grid_deadline_ns(time.monotonic_ns(), realtime_offset_ns(),
                                                                    period_ns, phase_ns)
        scheduler.run(body, stop, end_ns, first_ns, heartbeat=service.heartbeat)
        if not stop.requested:
            stop.request("duration reached")
    finally:
        service.stopping(stop.reason)
        service.close()
        elapsed_s = (time.monotonic_ns() - start_ns) / NS_PER_S
        cpu_s = time.process_time() - cpu_start_s
        if bus is not None:
            final = core.shutdown(time.time())
            for msg in final:
                _send_quiet(bus, msg, counters)
            if recorder is not None:
                recorder.produced(final)
        if recorder is not None:
            recorder.close()
        waiter.close()
        signals.close()
        rt.restore()
        if diag is not None:
            diag.stop()
        if bus is not None:
            bus.shutdown()
    summary = {
        "config": source,
        "bus": {k: v for k, v in bus_kwargs(bus_config).items() if k in ("interface", "channel")},
        "bus_load_worst_case": load,
        "rate_hz": config.rate_hz,
        "firmware": config.firmware,
        "wait": config.scheduler.wait,
        "phase_us": config.scheduler.phase_us,
        "input_wait_periods": config.scheduler.input_wait_periods,
        "input_poll_us": poll_s * US_PER_S,     # as used (0 without RT priority)
        "input_wait_expired": counters.input_wait_expired,
        "duration_s": elapsed_s,
        "cpu_s": cpu_s,
        "cpu_percent": PERCENT * cpu_s / elapsed_s if elapsed_s > 0 else 0.0,
        "stop_reason": stop.reason,
        "rx_errors": counters.rx_errors,
        "tx_errors": counters.tx_errors,
        "loop_faults": counters.loop_faults,
        "rt": asdict(report),
        "ecu": core.summary(),
        "timing": timing.summary(),
        "timing_histogram": config.paths.timing_histogram,
        "service": service.summary(),
        "diagnostics": None if diag is None else diag.summary(),
    }
    if recorder is not None:
        exo_deg = config.ecu.command.exo_angle_deg if exo_angle_deg is None else exo_angle_deg
        meta = _record_meta(recorder, config=config, config_path=config_path, bus_config_path=bus_config_path,
                            bus_config=bus_config, dbc_path=dbc_path, exo_angle_deg=exo_deg,
                            ecu_summary=summary["ecu"])
        meta_file = write_meta(recorder.path, meta)
        summary["record"] = {"log": str(recorder.path), "meta": str(meta_file), "frames_drained": recorder.frames_in,
                             "frames_produced": recorder.frames_out}
    timing.dump(config.paths.timing_histogram)
    write_text(summary_path or config.paths.summary, json.dumps(summary, indent=1) + "\n")
    return summary


def _start_diagnostics(config: DaemonConfig, core: EcuCore, timing: CycleTiming, codec: Codec, network: Network,
                       bus_config: BusConfig, config_path: str | Path, bus_config_path: str | Path) -> Any:
    """The UDS server (daemon/diagnostics/host.py), started before the RT setup; None when off."""
    if config.diagnostics is None or not config.diagnostics.enabled:
        return None
    from daemon.diagnostics.host import start_diagnostics

    artifact = config.control_law.args.get("artifact")
    handle = start_diagnostics(config.diagnostics, core=core, timing=timing, codec=codec, network=network,
                               bus_config=bus_config, state_config=config.ecu.state,
                               files={"daemon": config_path, "network": config.network_path,
                                      "dbc": network.dbc_path, "bus": bus_config_path},
                               artifacts={c.name: artifact if isinstance(artifact, str) else None
                                          for c in network.corners},
                               source=str(config_path), loop_cpus=config.realtime.cpu_affinity)
    return handle


def _send_quiet(bus: can.BusABC, msg: can.Message, counters: _LoopCounters) -> None:
    try:
        bus.send(msg)
    except Exception:
        counters.tx_errors += 1


def _make_body(core: EcuCore, timing: CycleTiming, bus: can.BusABC, max_frames: int,
               counters: _LoopCounters, recorder: FrameRecorder | None = None,
               input_wait_s: float = 0.0, input_poll_s: float = 0.0,
               phase_s: float | None = None, after_cycle: Callable[[], None] | None = None) -> Callable[[], None]:
    """The per-cycle body the scheduler calls (closure: no attribute look-ups per cycle).
    With ``recorder``: the drained frames, then the produced ones, go to the log (not
    recording costs one ``is None`` test per cycle and per produced batch). With
    ``input_wait_s``: the drain waits up to that long for the inputs not yet heard from in
    this period — a frame stamped at or after the period's start on the sensors' grid
    (``scheduler.sensor_period_start_s``; ``phase_s`` None: free-running) — polling the bus
    for the first ``input_poll_s`` of the wait and blocking on it after that. A frame of the
    previous period that arrived after its cycle (a late simulator) is used but does not end
    the wait: else every later cycle would find last period's frames queued and run one sample
    behind. ``after_cycle`` runs at the end of every cycle, after its frames went out (the
    diagnostics' cycle boundary, daemon/diagnostics/link.py)."""
    frames: list[can.Message] = []
    recv, send, cycle, wall, clock = bus.recv, bus.send, core.cycle, time.time, time.monotonic
    drained = recorder.drained if recorder is not None else None
    produced = recorder.produced if recorder is not None else None
    inputs = core.validity.inputs
    n_inputs = range(len(inputs))
    # one bit per input frame ID: the cycle has heard from every input when all bits are set
    input_bit = {state.frame_id: 1 << i for i, state in enumerate(inputs)}.get
    all_inputs = (1 << len(inputs)) - 1
    period_s, period_start = core.period_s, sensor_period_start_s
    ns = NS_PER_S
    per_corner = bool(timing.corner_s2c)

    def body() -> None:
        try:
            frames.clear()
            # without a wait every input counts as heard: a plain non-blocking drain, no clock reads
            heard = 0 if input_wait_s else all_inputs
            period_start_s = period_start(wall(), period_s, phase_s) if input_wait_s else -math.inf
            start = clock()
            wait_until = start + input_wait_s
            poll_until = min(start + input_poll_s, wait_until)
            try:
                while len(frames) < max_frames:
                    timeout = 0.0
                    if heard != all_inputs:
                        t = clock()
                        if t >= poll_until and t < wait_until:
                            timeout = wait_until - t
                    msg = recv(timeout)
                    if msg is None:
                        if timeout == 0.0 and heard != all_inputs and clock() < wait_until:
                            continue     # an empty poll: poll again, or block once the poll time is over
                        break
                    frames.append(msg)
                    if msg.timestamp >= period_start_s:
                        heard |= input_bit(msg.arbitration_id, 0)
            except Exception:
                counters.rx_errors += 1
            if input_wait_s and heard != all_inputs:
                counters.input_wait_expired += 1
            now_s = wall()
            if drained is not None:   # the log's resolution (dbc.logs.LOG_TIME_DECIMALS): an exact replay
                now_s = round(now_s, LOG_TIME_DECIMALS)
                for msg in frames:
                    msg.timestamp = round(msg.timestamp, LOG_TIME_DECIMALS)
            out = cycle(now_s, frames)
            cmd_sent_s = math.nan
            for msg in out:
                try:
                    send(msg)
                except Exception:
                    counters.tx_errors += 1
                if math.isnan(cmd_sent_s):   # SAVGS_CMD comes first: its send time, not SAVGS_STATUS's
                    cmd_sent_s = wall()
            if drained is not None:
                drained(frames)
                produced(out)
            if core.stepped:
                timing.record_command(core.newest_input_timestamp_s, cmd_sent_s)
                if per_corner:
                    timing.record_corner_commands(inputs, cmd_sent_s)
                for i in n_inputs:
                    timing.record_input_age(i, int((now_s - inputs[i].timestamp_s) * ns))
            if after_cycle is not None:   # the cycle boundary: diagnostics publish and apply (never raises)
                after_cycle()
        except Exception:  # never out of the loop: SAFE, counted, zero speed
            counters.loop_faults += 1
            try:  # shutdown() forces SAFE and builds the zero-speed command
                final = core.shutdown(wall())
                for msg in final:
                    send(msg)
                if produced is not None:
                    produced(final)
            except Exception:
                counters.tx_errors += 1

    return body


__all__ = ["BusSetupError", "DaemonConfig", "DaemonError", "RealtimeConfig", "load_daemon_config",
           "make_control_laws", "run_daemon"]
