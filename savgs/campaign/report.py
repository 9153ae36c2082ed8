"""The campaign report: what the records of a plan say, as JSON, markdown and figures.

One job: group a plan's ``ok`` scenario records by (scenario, level, limit set, weight variant) and
give, per group, the distribution (min, 5th percentile, median, 95th percentile, max) of the
Table 1-2 ratios SAVGS / passive (§4.2: z̈_s and ΔF_tz RMS and peak, Δl_s peak) and of the average
power [W], and the worst case found (the run with the highest z̈_s RMS ratio: the least comfort
gained, with its spread factors, seed and Δθ_e); the Fig. 24 optimum where the campaign sweeps
Δθ_e; and, for a fleet replay, each log's compared commands, mismatches and largest difference.
Pure (``campaign_report``, ``render_markdown``) but for ``write_report``, which writes the files
atomically and draws the figures (ratio histograms under a spread, Δθ_e sweep curves).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from common.atomic import write_text
from savgs.campaign.spec import Plan
from savgs.reports import TABLE_ROWS, parabolic_minimum

RATIO_KEYS = tuple(key for _, _, key in TABLE_ROWS)
RATIO_LABELS = {key: f"{param} {measure}" for param, measure, key in TABLE_ROWS}
PERCENTILES = (5.0, 50.0, 95.0)
WORST_KEY = "zs_acc_rms"      # the worst case: least sprung-acceleration RMS gained (§4.2's main figure)


def _stats(values: list[float]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"min": None, "p5": None, "median": None, "p95": None, "max": None}
    p5, p50, p95 = np.percentile(v, PERCENTILES)
    return {"min": float(v.min()), "p5": float(p5), "median": float(p50), "p95": float(p95), "max": float(v.max())}


def group_label(spec: dict[str, Any], result: dict[str, Any]) -> str:
    label = f"{spec['scenario']} {spec['level']} {result['limits']}"
    return label if spec["weights"] is None else f"{label} {spec['weights']}"


def _sweeps(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Δθ_e sweeps: records equal but for the angle, ordered by it; the Fig. 24 optimum of each."""
    curves: dict[str, list[tuple[float, dict[str, Any]]]] = defaultdict(list)
    for r in records:
        spec = r["spec"]
        if spec["exo_angle_deg"] is None:
            continue
        rest = {k: v for k, v in spec.items() if k not in ("exo_angle_deg", "key")}
        curves[json.dumps(rest, sort_keys=True)].append((float(spec["exo_angle_deg"]), r["result"]))
    out = []
    for rest_text, points in curves.items():
        if len(points) < 2:
            continue
        points.sort(key=lambda p: p[0])
        angles = np.array([p[0] for p in points])
        acc = np.array([p[1]["ratio"]["zs_acc_rms"] for p in points])
        tyre = np.array([p[1]["ratio"]["tire_force_dyn_rms"] for p in points])
        power = np.array([p[1]["savgs"]["power_avg_w"] for p in points])
        k = int(np.argmin(acc))
        out.append({"run": json.loads(rest_text), "angles_deg": angles.tolist(), "zs_acc_rms_ratio": acc.tolist(),
                    "tire_force_dyn_rms_ratio": tyre.tolist(), "power_avg_w": power.tolist(),
                    "optimum_deg": float(angles[k]), "optimum_interp_deg": parabolic_minimum(angles, acc),
                    "at_optimum": {"zs_acc_rms_ratio": float(acc[k]), "tire_force_dyn_rms_ratio": float(tyre[k]),
                                   "power_avg_w": float(power[k])}})
    return out


def campaign_report(plan: Plan, records: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The report object of ``plan`` from ``records`` (key -> latest record; module docstring)."""
    mine = [records[r["key"]] for r in plan.runs if r["key"] in records]
    ok = [r for r in mine if r["status"] == "ok"]
    scen = [r for r in ok if r["spec"]["kind"] == "scenario"]
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in scen:
        groups[group_label(r["spec"], r["result"])].append(r)
    table = {}
    for label, rs in groups.items():
        worst = max(rs, key=lambda r: r["result"]["ratio"][WORST_KEY])
        table[label] = {
            "runs": len(rs),
            "ratio": {k: _stats([r["result"]["ratio"][k] for r in rs]) for k in RATIO_KEYS},
            "power_avg_w": _stats([r["result"]["savgs"]["power_avg_w"] for r in rs]),
            "limits_respected": all(r["result"]["limits_respected"] for r in rs),
            "worst": {"ratio": {k: worst["result"]["ratio"][k] for k in RATIO_KEYS},
                      "spread": worst["spec"]["spread"], "seed": worst["spec"]["seed"],
                      "exo_angle_deg": worst["spec"]["exo_angle_deg"], "key": worst["key"]},
        }
    replays = [r for r in ok if r["spec"]["kind"] == "replay"]
    fleet = None
    if any(r["kind"] == "replay" for r in plan.runs):
        rows = [{"log": r["spec"]["log"], **{k: r["result"].get(k) for k in
                                             ("commands_compared", "mismatches", "max_abs_diff")}} for r in replays]
        fleet = {"logs": len(rows), "logs_with_mismatches": sum(1 for x in rows if x["mismatches"]),
                 "mismatches": sum(x["mismatches"] for x in rows),
                 "max_abs_diff": max((x["max_abs_diff"] for x in rows), default=None), "per_log": rows}
    return {"campaign": plan.campaign.spec.name, "runs": len(plan.runs), "ok": len(ok),
            "failed": [{"key": r["key"], "error": r.get("error")} for r in mine if r["status"] != "ok"],
            "missing": len(plan.runs) - len(mine), "groups": table, "exo_sweeps": _sweeps(scen), "fleet": fleet}


def render_markdown(report: dict[str, Any]) -> str:
    lines = [f"# Campaign {report['campaign']}", "",
             f"{report['ok']} of {report['runs']} runs ok, {len(report['failed'])} failed, "
             f"{report['missing']} not run.", ""]
    if report["groups"]:
        lines += ["## SAVGS / passive (Tables 1-2): median [min, max] over the group's runs", "",
                  "| group | runs | " + " | ".join(RATIO_LABELS[k] for k in RATIO_KEYS) + " | P_avg [W] |",
                  "|---|---|" + "---|" * (len(RATIO_KEYS) + 1)]
        for label, g in report["groups"].items():
            cells = [f"{s['median']:.3f} [{s['min']:.3f}, {s['max']:.3f}]" if s["median"] is not None else "-"
                     for s in (g["ratio"][k] for k in RATIO_KEYS)]
            p = g["power_avg_w"]
            lines.append(f"| {label} | {g['runs']} | " + " | ".join(cells) + f" | {p['median']:.0f} |")
        lines += ["", "## Worst case found (highest z̈_s RMS ratio of each group)", ""]
        for label, g in report["groups"].items():
            w = g["worst"]
            spread = ", ".join(f"{k} ×{v:.3f}" for k, v in w["spread"].items()) or "nominal"
            lines.append(f"- {label}: z̈_s RMS {w['ratio']['zs_acc_rms']:.3f}, ΔF_tz RMS "
                         f"{w['ratio']['tire_force_dyn_rms']:.3f} at {spread}; seed {w['seed']}, "
                         f"Δθ_e {w['exo_angle_deg']}")
    for sw in report["exo_sweeps"]:
        run = sw["run"]
        opt = sw["at_optimum"]
        lines += ["", f"## Δθ_e sweep ({run['scenario']}, {run['level']}): optimum {sw['optimum_deg']:.1f} deg "
                  f"(parabolic {sw['optimum_interp_deg']:.1f}), z̈_s RMS ratio {opt['zs_acc_rms_ratio']:.3f}"
                  f", ΔF_tz RMS {opt['tire_force_dyn_rms_ratio']:.3f}, {opt['power_avg_w']:.0f} W"]
    if report["fleet"]:
        f = report["fleet"]
        lines += ["", f"## Fleet replay: {f['logs']} logs, {f['logs_with_mismatches']} with mismatches, "
                  f"{f['mismatches']} mismatches, max |diff| {f['max_abs_diff']}", "",
                  "| log | commands compared | mismatches | max abs diff |", "|---|---|---|---|"]
        lines += [f"| {r['log']} | {r['commands_compared']} | {r['mismatches']} | {r['max_abs_diff']} |"
                  for r in f["per_log"]]
    for fail in report["failed"]:
        lines.append(f"- failed {fail['key'][:12]}: {fail['error']}")
    return "\n".join(lines) + "\n"


def write_report(plan: Plan, records: dict[str, dict[str, Any]], out_dir: Path) -> dict[str, Any]:
    """report.json, report.md and the figures in ``out_dir``; answers the report with its files."""
    from savgs import plots  # matplotlib only when a report is drawn

    report = campaign_report(plan, records)
    files = {"json": str(out_dir / "report.json"), "markdown": str(out_dir / "report.md")}
    spread = any(r["kind"] == "scenario" and r["spread"] for r in plan.runs)
    if spread and report["groups"]:
        samples: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        for r in plan.runs:
            rec = records.get(r["key"])
            if rec and rec["status"] == "ok" and r["kind"] == "scenario":
                for k in RATIO_KEYS:
                    samples[group_label(r, rec["result"])][k].append(rec["result"]["ratio"][k])
        files["robustness"] = str(out_dir / "robustness.png")
        plots.ratio_histograms(files["robustness"], {g: {k: np.array(v) for k, v in m.items()}
                                                     for g, m in samples.items()}, RATIO_LABELS,
                               f"{report['campaign']}: Table 1-2 ratios under the parameter spread")
    for i, sw in enumerate(report["exo_sweeps"]):
        name = f"exo_sweep_{i}.png"
        files[f"exo_sweep_{i}"] = str(out_dir / name)
        curves = {"RMS z̈_s / passive": np.array(sw["zs_acc_rms_ratio"]),
                  "RMS ΔF_tz / passive": np.array(sw["tire_force_dyn_rms_ratio"])}
        plots.sweep_plot(out_dir / name, np.array(sw["angles_deg"]), curves, sw["optimum_deg"],
                         f"Fig. 24: exogenous command sweep, {sw['run']['scenario']} ({report['campaign']})")
    report["files"] = files
    write_text(files["json"], json.dumps(report, indent=1) + "\n")
    write_text(files["markdown"], render_markdown(report))
    return report
