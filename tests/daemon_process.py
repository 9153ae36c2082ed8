"""The files a test needs to start the real ``savgs daemon`` process on its own (no simulator)."""

from __future__ import annotations

from pathlib import Path

import yaml

from tests.conftest import CONFIG


def daemon_process_files(tmp_path: Path, artifact_path: Path) -> tuple[Path, Path]:
    """A daemon YAML (the shipped one with the session's controller, no RT priority, outputs in
    ``tmp_path``) and a bus YAML on python-can's virtual bus, for a ``savgs daemon`` process alone."""
    data = yaml.safe_load((CONFIG / "daemon.yaml").read_text())
    data["network"] = str(CONFIG / "network.yaml")
    data["control_law"]["args"] = {"artifact": str(artifact_path), "vehicle": str(CONFIG / "vehicle.yaml"),
                                   "controller_config": str(CONFIG / "controller.yaml")}
    data["realtime"].update(sched_fifo_priority=0, cpu_affinity=[], mlockall=False)  # a test, not the ECU box
    data["paths"] = {"timing_histogram": str(tmp_path / "timing.json"), "summary": str(tmp_path / "summary.json")}
    daemon_yaml = tmp_path / "daemon.yaml"
    daemon_yaml.write_text(yaml.safe_dump(data, sort_keys=False))
    bus = yaml.safe_load((CONFIG / "bus.yaml").read_text())
    bus["interface"] = "virtual"
    bus_yaml = tmp_path / "bus.yaml"
    bus_yaml.write_text(yaml.safe_dump(bus, sort_keys=False))
    return daemon_yaml, bus_yaml
