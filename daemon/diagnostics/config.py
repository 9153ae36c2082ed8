"""``diagnostics`` section of config/daemon.yaml: the UDS server's CAN IDs, timing, identity, DIDs,
security access, calibration limits and its non-volatile store (ISO 14229-1, ISO 15765-2).

One job: typed, validated parameters (``common.config.build``); every ID and DID number lives in
the YAML with its reason, none in code.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Literal

from common.config import ConfigError, bounded
from common.paths import config_file

CAN_STD_ID_MAX = 0x7FF          # 11-bit identifiers (ISO 15765-2 normal addressing)
DID_MAX = 0xFFFF
DEFAULT_KEY_FILE = config_file("diagnostics_dev.key")

HostMode = Literal["auto", "thread", "process"]


@dataclass(frozen=True)
class IdentificationConfig:
    """Identification DIDs (ISO 14229-1 annex C: 0xF187 part number, 0xF18C serial number)."""

    part_number: str
    serial_number: str


@dataclass(frozen=True)
class DidConfig:
    """The DID number of every data identifier the server reads or writes."""

    part_number: int = bounded(ge=0, le=DID_MAX)
    software_version: int = bounded(ge=0, le=DID_MAX)
    serial_number: int = bounded(ge=0, le=DID_MAX)
    controller_sha256: int = bounded(ge=0, le=DID_MAX)
    config_sha256: int = bounded(ge=0, le=DID_MAX)
    ecu_state: int = bounded(ge=0, le=DID_MAX)
    timing_p99: int = bounded(ge=0, le=DID_MAX)
    fault_counters: int = bounded(ge=0, le=DID_MAX)
    cal_exo_angle: int = bounded(ge=0, le=DID_MAX)
    cal_safe_after_cycles: int = bounded(ge=0, le=DID_MAX)
    cal_degraded_recover_cycles: int = bounded(ge=0, le=DID_MAX)
    cal_recover_debounce_cycles: int = bounded(ge=0, le=DID_MAX)
    cal_init_debounce_cycles: int = bounded(ge=0, le=DID_MAX)

    def __post_init__(self) -> None:
        seen: dict[int, str] = {}
        for f in fields(self):
            did = getattr(self, f.name)
            if did in seen:
                raise ValueError(f"DID 0x{did:04X} of {f.name} is also {seen[did]}")
            seen[did] = f.name


@dataclass(frozen=True)
class SecurityConfig:
    """SecurityAccess (0x27) level 1: seed/key, key = HMAC-SHA256(secret, seed) truncated (README)."""

    key_file: str | None                              # hex secret; None: the shipped development key
    seed_bytes: int = bounded(ge=2, le=16)
    key_bytes: int = bounded(ge=2, le=32)
    max_attempts: int = bounded(ge=1)
    lockout_s: float = bounded(ge=0, unit="s")

    @property
    def key_path(self) -> Path:
        return DEFAULT_KEY_FILE if self.key_file is None else Path(self.key_file)


@dataclass(frozen=True)
class CalibrationLimits:
    """What a WriteDataByIdentifier of a calibration DID may set (else NRC 0x31)."""

    exo_angle_min_deg: float = bounded(ge=0, le=180, unit="deg")
    exo_angle_max_deg: float = bounded(ge=0, le=180, unit="deg")
    max_debounce_cycles: int = bounded(ge=1, le=0xFFFF)

    def __post_init__(self) -> None:
        if self.exo_angle_min_deg > self.exo_angle_max_deg:
            raise ValueError(f"exo_angle_min_deg {self.exo_angle_min_deg} > exo_angle_max_deg {self.exo_angle_max_deg}")


@dataclass(frozen=True)
class StoreConfig:
    """Non-volatile memory of the ECU (written atomically, read at start)."""

    dtc_memory: str
    calibration: str


@dataclass(frozen=True)
class DiagnosticsConfig:
    """``diagnostics`` section of config/daemon.yaml."""

    enabled: bool
    host: HostMode
    physical_request_id: int = bounded(ge=0, le=CAN_STD_ID_MAX)
    physical_response_id: int = bounded(ge=0, le=CAN_STD_ID_MAX)
    functional_request_id: int = bounded(ge=0, le=CAN_STD_ID_MAX)
    publish_period_cycles: int = bounded(ge=1)
    dtc_eval_period_s: float = bounded(gt=0, unit="s")
    p2_server_ms: int = bounded(ge=1, le=0xFFFF, unit="ms")
    p2_star_server_ms: int = bounded(ge=10, le=655350, unit="ms")
    s3_server_s: float = bounded(gt=0, unit="s")
    apply_timeout_s: float = bounded(gt=0, unit="s")
    dtc_base: int = bounded(ge=0, le=0xFFFF)
    identification: IdentificationConfig
    dids: DidConfig
    security: SecurityConfig
    calibration: CalibrationLimits
    store: StoreConfig
    isotp: dict[str, int] = field(default_factory=dict)    # can-isotp TransportLayer params (validated by it)

    def __post_init__(self) -> None:
        ids = (self.physical_request_id, self.physical_response_id, self.functional_request_id)
        if len(set(ids)) != len(ids):
            raise ValueError("physical_request_id, physical_response_id and functional_request_id must differ")
        if self.p2_star_server_ms % 10:
            raise ValueError(f"p2_star_server_ms {self.p2_star_server_ms} must be a multiple of 10 ms (ISO 14229-1 "
                             "sends it in 10 ms units)")


def check_ids_free(config: DiagnosticsConfig, used_ids: dict[int, str], source: str) -> None:
    """The diagnostic CAN IDs must not be frames of the wire contract."""
    for name in ("physical_request_id", "physical_response_id", "functional_request_id"):
        can_id = getattr(config, name)
        if can_id in used_ids:
            raise ConfigError(source, f"diagnostics.{name}", f"0x{can_id:03X} is frame {used_ids[can_id]} of the DBC")
