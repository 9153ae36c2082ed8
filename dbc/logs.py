"""Recorded bus traffic: the log formats, the run metadata beside a log, and the writers.

One job: the on-disk side of the wire. A log is a python-can writer's file picked by its
suffix (``LOG_SUFFIXES``: candump ``.log``, Vector ``.asc``, ``.blf``, ASAM MDF 4 ``.mf4`` with
the DBC embedded, ``dbc.mf4``); ``open_writer`` opens the writer of a path; ``<log>.meta.json``
beside it says where the frames came from (``RecordMeta``: the sha256 of the daemon, bus and
simulator configs and of the DBC, the controller artifact, scenario, rate, exogenous angle,
bus, tool version, and what lockstep replay needs: does the daemon read its own frames back,
the drain-to-send latency, whether the log is in the daemon's consumption order). Logs and
metadata are written atomically: on any error nothing is left at the target path.
``FrameRecorder`` is the daemon-side writer: per cycle the frames drained, then the frames
produced (stamped with the cycle's instant), so lockstep replay needs no guessing. An ``.mf4``
is never written in the daemon's loop (asammdf appends in batches that take milliseconds): the
loop writes candump text beside it and ``close`` converts it.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import can

from common.atomic import atomic_path, write_text
from common.config import file_sha256

LOG_SUFFIXES = (".log", ".asc", ".blf", ".mf4")   # python-can writers/readers picked by suffix
MF4_SUFFIX = ".mf4"
LOOP_LOG_SUFFIX = ".partial.log"   # what a daemon recording into .mf4 writes in its loop, converted at close
# The loop log's time resolution (candump's 6 decimals): a recording daemon runs its cycle on times
# rounded to it, so that the log holds exactly what the cycle saw (an input age at the 3 ms timeout
# would otherwise flip between the run and its replay).
LOG_TIME_DECIMALS = 6
DEFAULT_DBC = Path(__file__).resolve().parent / "savgs.dbc"   # embedded in an .mf4 unless told otherwise
META_SCHEMA = "savgs-record/1"
META_SUFFIX = ".meta.json"
OWN_FRAMES_ECHOED = ("udp_multicast",)   # interfaces that deliver a sender's own frames back to it
PACKAGE = "savgs-hil"


class LogFormatError(ValueError):
    """A log path or file python-can cannot read or write; one line naming it."""


def check_log_suffix(path: str | Path) -> str:
    """The log format of ``path`` by its suffix; ``LogFormatError`` for any other suffix."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise LogFormatError(f"{p}: unknown log suffix {p.suffix or '(none)'!r} (supported: {', '.join(LOG_SUFFIXES)})")
    return suffix


def meta_path(log_path: str | Path) -> Path:
    """``<log>.meta.json`` beside the log."""
    p = Path(log_path)
    return p.with_name(p.name + META_SUFFIX)


def tool_version() -> str:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        return "unknown"


@contextlib.contextmanager
def atomic_log(target: str | Path) -> Iterator[Path]:
    """A temporary path beside ``target`` with its suffix (``can.Logger`` picks the same writer);
    renamed over ``target`` on success, removed on error."""
    check_log_suffix(target)
    with atomic_path(target) as tmp:
        yield tmp


def open_writer(path: str | Path, dbc: str | Path | None = None) -> can.Listener:
    """The python-can writer of ``path`` by its suffix (``can.Logger``); an ``.mf4`` gets ``dbc``
    (default: the shipped DBC) embedded and is written by ``dbc.mf4.Mf4LogWriter``."""
    if check_log_suffix(path) == MF4_SUFFIX:
        from dbc.mf4 import Mf4LogWriter  # asammdf (and pandas) only when an MF4 is written

        return Mf4LogWriter(str(path), database=str(dbc or DEFAULT_DBC))
    return can.Logger(str(path))


def write_log(target: str | Path, messages: Iterable[can.Message], dbc: str | Path | None = None) -> int:
    """Write ``messages`` to ``target`` (format by suffix; ``dbc`` embedded in an .mf4) atomically;
    returns the frame count."""
    n = 0
    with atomic_log(target) as tmp:
        logger = open_writer(tmp, dbc)
        try:
            for msg in messages:
                logger.on_message_received(msg)
                n += 1
        finally:
            logger.stop()
    return n


@dataclass(frozen=True)
class RunFiles:
    """The configuration a recorded run came from (hashed into the metadata)."""

    daemon_config: str
    bus_config: str
    sim_config: str | None
    dbc: str
    artifact: str | None
    controller_config: str | None


def _controller_meta(artifact: str | None) -> dict[str, Any] | None:
    if artifact is None or not Path(artifact).is_file():
        return None
    art = json.loads(Path(artifact).read_text())
    return {"artifact": str(artifact), "artifact_sha256": file_sha256(artifact),
            "config_sha256": art.get("config_sha256"), "rate_hz": art.get("rate_hz")}


def build_meta(log_path: str | Path, files: RunFiles, *, source: str, frames: int, scenario: str | None,
               rate_hz: float | None, exo_angle_deg: float | None, bus: Mapping[str, Any],
               cycle_latency_s: float, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The ``<log>.meta.json`` object of schema ``META_SCHEMA`` (deterministic: no dates).

    Keys: schema, log, format, frames, source, scenario, rate_hz (Hz), exo_angle_deg (deg),
    bus {interface, channel}, daemon_receives_own_frames, cycle_latency_s (s: drain to send),
    config_sha256 {daemon, bus, sim}, dbc_sha256, controller {artifact, artifact_sha256,
    config_sha256, rate_hz} or null, tool_version; plus ``extra`` (e.g. recorder,
    consumption_order)."""
    return {
        "schema": META_SCHEMA, "log": Path(log_path).name, "format": Path(log_path).suffix.lower().lstrip("."),
        "frames": frames, "source": source, "scenario": scenario, "rate_hz": rate_hz,
        "exo_angle_deg": exo_angle_deg, "bus": dict(bus),
        "daemon_receives_own_frames": bus.get("interface") in OWN_FRAMES_ECHOED,
        "cycle_latency_s": cycle_latency_s,
        "config_sha256": {"daemon": file_sha256(files.daemon_config), "bus": file_sha256(files.bus_config),
                          "sim": file_sha256(files.sim_config) if files.sim_config else None},
        "dbc_sha256": file_sha256(files.dbc), "controller": _controller_meta(files.artifact),
        "tool_version": tool_version(),
        **(extra or {}),
    }


def write_meta(log_path: str | Path, meta: Mapping[str, Any]) -> Path:
    path = meta_path(log_path)
    write_text(path, json.dumps(meta, indent=1, sort_keys=False) + "\n")
    return path


def read_meta(log_path: str | Path) -> dict[str, Any] | None:
    """The metadata beside a log, or None (a candump log has none, or it is of another schema)."""
    path = meta_path(log_path)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("schema") == META_SCHEMA else None


class FrameRecorder:
    """A log in consumption order: per cycle ``drained(frames)`` then ``produced(frames)``; an
    ``.mf4`` (``dbc`` embedded) is converted at ``close`` from the text log the loop wrote."""

    def __init__(self, path: str | Path, dbc: str | Path | None = None) -> None:
        self.path = Path(path)
        self.dbc = dbc
        mf4 = check_log_suffix(self.path) == MF4_SUFFIX
        self.loop_path = self.path.with_name(self.path.name + LOOP_LOG_SUFFIX) if mf4 else self.path
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = can.Logger(str(self.loop_path))
        except (OSError, ValueError) as exc:
            raise LogFormatError(f"{self.path}: cannot open the log ({exc})") from None
        self.frames_in = self.frames_out = 0

    def drained(self, frames: list[can.Message]) -> None:
        write = self.writer.on_message_received
        for msg in frames:
            write(msg)
        self.frames_in += len(frames)

    def produced(self, frames: list[can.Message]) -> None:
        write = self.writer.on_message_received
        for msg in frames:
            msg.is_rx = False
            write(msg)
        self.frames_out += len(frames)

    def close(self) -> None:
        self.writer.stop()
        if self.loop_path != self.path:
            reader = can.LogReader(str(self.loop_path))
            try:
                write_log(self.path, reader, self.dbc)
            finally:
                reader.stop()
            self.loop_path.unlink()
