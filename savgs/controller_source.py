"""Where a run's controller comes from: a current artifact, or a fresh synthesis.

An artifact named explicitly must match the config it claims (controller YAML, vehicle YAML,
corner: ``firmware_model.artifact.controller_config_hash``): a stale one is refused. The default
artifact of the corner's axle (``savgs.paths.default_artifact_path``: ``out/controller.json`` rear,
``out/controller_front.json`` front, under the working directory) is instead rebuilt when
missing or stale (``savgs.synthesis``, paper §3), with a note on stderr that names where it is written
and, for a stale or corrupt one, where the old file was moved (``<name>.stale.json``), so ``make demo``
works on a fresh checkout and nothing is overwritten unannounced.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from common.config import ConfigError
from firmware_model.artifact import ControllerArtifact, controller_config_hash, load_artifact, write_artifact
from savgs.paths import DEFAULT_CONTROLLER_CONFIG, default_artifact_path, where
from savgs.synthesis import synthesise_artifact

STALE_SUFFIX = ".stale.json"   # out/controller.json -> out/controller.stale.json


def obtain_controller(artifact_path: str | Path | None, *, config_path: str | Path = DEFAULT_CONTROLLER_CONFIG,
                      vehicle_path: str | Path, corner_name: str) -> ControllerArtifact:
    """The controller for this controller YAML, vehicle YAML and corner: the named artifact
    (refused when stale), else the default one, synthesised and written when missing or stale."""
    expected = controller_config_hash(config_path, vehicle_path, corner_name)
    if artifact_path is not None:
        return load_artifact(artifact_path, expected)
    path = default_artifact_path(corner_name)
    if path.exists():
        try:
            return load_artifact(path, expected)
        except ConfigError as exc:
            kept = path.with_suffix(STALE_SUFFIX)
            why = (f"was synthesised from another configuration ({', '.join(map(str, (config_path, vehicle_path)))} "
                   f"or the corner changed since)" if exc.field == "config_sha256" else f"is unusable ({exc.message})")
            print(f"savgs: the controller {where(path)} {why}; synthesising a new one there (about 10 s); "
                  f"the old one is kept as {where(kept)}", file=sys.stderr)
            os.replace(path, kept)
    else:
        print(f"savgs: no controller at {where(path)}; synthesising one there (about 10 s)", file=sys.stderr)
    artifact = synthesise_artifact(config_path, vehicle_path, corner_name).artifact
    write_artifact(path, artifact)
    return artifact
