"""``savgs bench soak``: a long HIL road run that watches the daemon for leaks and unexplained state
changes.

One job: run ``savgs daemon`` and ``savgs sim`` on a road scenario for ``duration_s`` on the
isolated bus (``savgs.hil``), sample the daemon's resident memory and open descriptors every
``SAMPLE_EVERY_S`` from the inner orchestrator (``/proc/<pid>``), record only the daemon's status
and diagnosis frames (10 ms), and report DESIGN.md §8's keys: ``rss_growth_bytes`` (last sample
minus the first sample at or after ``warmup_s`` from the start of the daemon's loop: start-up
imports, the artifact and the first histogram pages are not a leak), ``fd_growth`` (the same for
descriptors), ``overruns`` (the daemon's skipped-deadline count) and ``state_changes`` (its state-
machine transitions). The daemon itself names the cause of each departure from ACTIVE
(``left_active_causes``: an input's timeout, own stall, latch or degrade rule, a drive fault, a
masquerade, the clock, the fault domain; ``unexplained_state_changes``: departures with none). The
recorded status windows add which bits were reported (``explained_by``: cause -> windows naming it;
the recorder, a thread at normal priority, may lose frames on a loaded machine, so
``unexplained_in_status`` — a window leaving ACTIVE with no bit in it or the one before — is only
indicative).
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from dbc.codec import load_codec
from savgs.paths import (
    DEFAULT_BUS_CONFIG,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_DAEMON_CONFIG,
    DEFAULT_SIM_CONFIG,
    DEFAULT_VEHICLE_CONFIG,
)
from sim_bridge.node import load_sim_config

SAMPLE_EVERY_S = 1.0
STATUS_FRAMES = ("SAVGS_STATUS", "SAVGS_DIAG")
NOT_CAUSES = frozenset({"State", "CmdClamped", "WakeLateP99_us", "WakeLateMax_us", "SensorToCmdP99_us",
                        "OverrunCount"})


class SoakError(RuntimeError):
    """The soak could not run (one line)."""


@dataclass(frozen=True)
class SoakRequest:
    duration_s: float
    warmup_s: float = 30.0
    scenario: str = "road_a"
    out_dir: Path | None = None
    daemon_config: Path = DEFAULT_DAEMON_CONFIG
    sim_config: Path = DEFAULT_SIM_CONFIG
    bus_config: Path = DEFAULT_BUS_CONFIG
    controller_config: Path = DEFAULT_CONTROLLER_CONFIG
    vehicle_config: Path = DEFAULT_VEHICLE_CONFIG


def growth(samples: list[list[float]], warmup_s: float, column: int) -> int:
    """Last sample minus the first at or after ``warmup_s`` (column 1: RSS bytes, 2: descriptors)."""
    after = [s for s in samples if s[0] >= warmup_s]
    if len(after) < 2:
        raise SoakError(f"fewer than 2 daemon samples after the {warmup_s:g} s warm-up: run longer")
    return int(after[-1][column] - after[0][column])


def explain(status_log: Path) -> dict[str, Any]:
    """The cause bits of the daemon's status windows, and the state changes no bit explains: a window
    that reports a state other than ACTIVE after one that reported ACTIVE, with no cause bit in
    either (a change shorter than a window does not show in the windows' State, its causes do)."""
    codec = load_codec()
    states = codec.choices("SAVGS_STATUS", "State")
    windows: list[dict[str, float]] = []   # one per status frame, its diagnosis frame merged in
    for msg in can.LogReader(str(status_log)):
        d = codec.decode(msg)
        if not d.usable:
            continue
        if d.name == STATUS_FRAMES[0]:
            windows.append(dict(d.signals))
        elif d.name in STATUS_FRAMES and windows:
            windows[-1].update(d.signals)
    causes: Counter[str] = Counter()
    left_active = unexplained = 0
    previous_bits: set[str] = set()
    previous_state = None
    for sig in windows:
        bits = {k for k, v in sig.items() if k not in NOT_CAUSES and v}
        causes.update(bits)
        state = states.get(int(sig.get("State", -1)))
        if previous_state == "ACTIVE" and state != "ACTIVE":
            left_active += 1
            unexplained += not (bits or previous_bits)
        previous_bits, previous_state = bits, state
    return {"status_windows": len(windows), "explained_by": dict(causes.most_common()),
            "left_active_in_status": left_active, "unexplained_in_status": unexplained}


ROAD_MARGIN_M = 1000.0   # the road record is this much longer than the run covers


def long_road_sim_config(req: SoakRequest, root: Path) -> Path:
    """A copy of the simulator config whose scenario file's random-road record covers the whole
    run (the shipped 10 km last 360 s at 100 km/h): ``root/soak_sim.yaml``."""
    import yaml

    from common.atomic import write_text

    cfg = load_sim_config(req.sim_config)
    scenarios = yaml.safe_load(Path(cfg.files.scenarios).read_text())
    speed_m_s = float(scenarios["scenarios"][req.scenario].get("speed_km_h", 0.0)) / 3.6
    road = scenarios["roads"]["iso8608"]
    road["length_m"] = max(float(road["length_m"]), math.ceil(speed_m_s * req.duration_s + ROAD_MARGIN_M))
    root.mkdir(parents=True, exist_ok=True)
    write_text(root / "soak_scenarios.yaml", yaml.safe_dump(scenarios, sort_keys=False))
    sim = yaml.safe_load(Path(req.sim_config).read_text())
    sim["files"] = {**{k: str(Path(v).resolve()) for k, v in vars(cfg.files).items()},
                    "scenarios": str((root / "soak_scenarios.yaml").resolve())}
    write_text(root / "soak_sim.yaml", yaml.safe_dump(sim, sort_keys=False))
    return root / "soak_sim.yaml"


def run_soak(req: SoakRequest) -> dict[str, Any]:
    from savgs.bench.faults import _artifact
    from savgs.hil import HilError, HilRequest, run_hil
    from sim_bridge.scenarios import load_scenario

    if not (math.isfinite(req.duration_s) and req.duration_s > req.warmup_s + 2 * SAMPLE_EVERY_S):
        raise SoakError(f"--duration {req.duration_s:g} s must exceed the {req.warmup_s:g} s warm-up by a few samples")
    with tempfile.TemporaryDirectory(prefix="savgs-soak-") as tmp:
        root = req.out_dir if req.out_dir is not None else Path(tmp)
        work = root / "hil"
        sim_config = long_road_sim_config(req, root)
        scenario = load_scenario(load_sim_config(sim_config).files.scenarios, req.scenario)
        hil = HilRequest(scenario=req.scenario, duration_s=req.duration_s, bus="isolated",
                         exo_angle_deg=scenario.spec.theta_e_offset_deg, artifact_path=_artifact(),
                         controller_config=str(req.controller_config), vehicle_path=str(req.vehicle_config),
                         corner="rear", sim_config=str(sim_config), daemon_config=str(req.daemon_config),
                         bus_config=str(req.bus_config), workdir=work, record=True, record_daemon=False,
                         record_frames=STATUS_FRAMES, sample_every_s=SAMPLE_EVERY_S)
        try:
            run = run_hil(hil)
        except HilError as exc:
            raise SoakError(str(exc)) from None
        inner = json.loads((work / "inner.json").read_text())
        raw = inner.get("daemon_samples") or []
        if not raw:
            raise SoakError(f"no daemon samples in {work / 'inner.json'}")
        # warm-up from the start of the daemon's loop (its summary's duration before the last sample),
        # not from its launch: imports and the artifact take tens of seconds on a loaded machine
        loop_start_s = raw[-1][0] - run.daemon_summary["duration_s"]
        samples = [[t - loop_start_s, rss, fds] for t, rss, fds in raw]
        ecu = run.daemon_summary["ecu"]
        assert run.record_path is not None
        report = {
            "duration_s": run.daemon_summary["duration_s"],
            "rss_growth_bytes": growth(samples, req.warmup_s, 1),
            "fd_growth": growth(samples, req.warmup_s, 2),
            "overruns": run.daemon_summary["timing"]["overruns"],
            "state_changes": ecu["transitions"],
            "left_active": sum(ecu["left_active_causes"].values()) + ecu["left_active_unexplained"],
            "left_active_causes": ecu["left_active_causes"],
            "unexplained_state_changes": ecu["left_active_unexplained"],
            "warmup_s": req.warmup_s,
            "rss_bytes": {"after_warmup": next(int(s[1]) for s in samples if s[0] >= req.warmup_s),
                          "last": int(samples[-1][1]), "max": int(max(s[1] for s in samples))},
            "open_fds": {"after_warmup": next(int(s[2]) for s in samples if s[0] >= req.warmup_s),
                         "last": int(samples[-1][2])},
            "samples": len(samples),
            "cycles_in_state": ecu["cycles_in_state"],
            "fault_counts": {"own_stalls": ecu["own_stalls"], "masquerade_cycles": ecu["masquerade_cycles"],
                             "internal_faults": ecu["internal_faults"], "clock_faults": ecu["clock_faults"],
                             "inputs": {n: {k: v for k, v in s.items() if isinstance(v, int) and v
                                            and k not in ("accepted", "passed")}
                                        for n, s in ecu["inputs"].items()}},
            "timing": {k: run.daemon_summary["timing"][k] for k in ("cycles", "misses", "skipped")},
            **explain(run.record_path),
        }
    print(f"soak: {report['duration_s']:.0f} s, {report['samples']} samples", file=sys.stderr)
    return report
