"""The corner-fault policy comparison of the full car (issue 12; paper §4.3 car, SIL).

One job: run one corner's sensor fault (its corner-unit frame silent, or its CRC broken, from
``start_s`` to the end of the run) on the bump and on road B under each fault domain of
``daemon.supervisor`` (corner: only that corner holds its SL; axle: both corners of its axle;
vehicle: all four) at SIL (``savgs.runners.full_car``, deterministic: the same frames, noise and
road in every run), beside the run without a fault, and report per run the body attitude
excursions (max |pitch| and |roll| angle, roll acceleration RMS and peak), the comfort figures
(CM and pitch acceleration RMS; SAVGS / passive), the cycles each corner spent in SAFE, and
which policy is safest by the rule below.

Safest: the smallest worst body-angle excursion beyond the passive car's (max |pitch| and |roll|
angle over both roads, each minus the passive car's on that road): the fallback every policy
falls back to is the passive car (paper §1: a held SL is the passive suspension), so what a
policy must not add is attitude the car without SAVGS would not have; ties (within
``ANGLE_TIE_DEG``) go to the larger CM-acceleration RMS margin (1 − SAVGS/passive, summed over
the roads). The score against the run without a fault (what each policy gives up of the active
car) is reported beside it. ``bench/bench_fault_policy.py`` runs it and prints the JSON.
"""

from __future__ import annotations

from typing import Any

from daemon.main import load_daemon_config
from savgs import full_car_mil as fcm
from savgs.runners.full_car import CornerFault, FullLevelRequest, excursions, run_full

DOMAINS = ("corner", "axle", "vehicle")
ROADS = {"bump": None, "road_b": "continuous"}      # scenario -> limit set (None: the scenario's)
FAULT_CORNER = "FL"            # a front corner: the first to meet the bump
FAULT_START_S = {"bump": 1.8, "road_b": 5.0}   # bump: 0.18 s before the front wheels reach it (1.98 s)
DEFAULT_ROAD_B_S = 20.0        # road B shortened from 60 s: 15 s of fault, 8 SIL runs stay minutes
ANGLE_TIE_DEG = 0.01           # excursions closer than this count as equal
COMFORT_KEYS = ("cm_acc_rms", "pitch_acc_rms")


def _row(rep: dict[str, Any], run: fcm.FullCarRun) -> dict[str, Any]:
    return {**excursions(run), **{k: rep["savgs"][k] for k in COMFORT_KEYS},
            **{f"{k}_ratio": rep["ratio"][k] for k in COMFORT_KEYS}, "safe_cycles": rep["safe_cycles"],
            "held_by_supervisor_cycles": {c: v["held_by_supervisor_cycles"] for c, v in rep["ecu"]["corners"].items()}}


def compare(kind: str = "silent", road_b_s: float = DEFAULT_ROAD_B_S) -> dict[str, Any]:
    """Every (road, policy) run and the no-fault run per road (module docstring)."""
    out: dict[str, Any] = {"fault": {"corner": FAULT_CORNER, "kind": kind, "start_s": FAULT_START_S},
                           "roads": {}}
    for road, limits in ROADS.items():
        duration = road_b_s if road == "road_b" else None
        base = fcm.FullCarRequest(scenario=road, limits=limits, duration_s=duration)
        res = run_full(FullLevelRequest(base, level="sil"))
        rows = {"no_fault": _row(res.report(), res.savgs)}
        rows["passive"] = excursions(res.passive)
        for domain in DOMAINS:
            fault = CornerFault(FAULT_CORNER, kind, FAULT_START_S[road])
            res = run_full(FullLevelRequest(base, level="sil", fault=fault, fault_domain=domain))
            rows[domain] = _row(res.report(), res.savgs)
        out["roads"][road] = {"limits": res.inputs.limits, "duration_s": res.savgs.duration_s, "runs": rows}
    out["safest"], out["score"] = safest(out["roads"])
    out["shipped"] = load_daemon_config().ecu.supervisor.fault_domain   # config/daemon.yaml
    return out


def _worst_extra(roads: dict[str, Any], domain: str, reference: str) -> float:
    worst = 0.0
    for road in roads.values():
        runs = road["runs"]
        for key in ("pitch_angle_max_deg", "roll_angle_max_deg"):
            worst = max(worst, runs[domain][key] - runs[reference][key])
    return worst


def safest(roads: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The policy with the smallest worst angle excursion beyond the passive car (module rule)."""
    score = {d: {"worst_angle_beyond_passive_deg": _worst_extra(roads, d, "passive"),
                 "worst_angle_beyond_no_fault_deg": _worst_extra(roads, d, "no_fault"),
                 "roll_acc_peak_max": max(r["runs"][d]["roll_acc_peak"] for r in roads.values()),
                 "cm_acc_rms_margin": sum(1.0 - r["runs"][d]["cm_acc_rms_ratio"] for r in roads.values())}
             for d in DOMAINS}
    best = min(DOMAINS, key=lambda d: (round(score[d]["worst_angle_beyond_passive_deg"] / ANGLE_TIE_DEG),
                                       -score[d]["cm_acc_rms_margin"]))
    return best, score
