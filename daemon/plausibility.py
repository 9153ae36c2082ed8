"""Plausibility rules of the ECU's input signals: which value a sensor or drive cannot report, and
what the ECU does when one does.

One job: the ``ecu.plausibility`` section of config/daemon.yaml, a rule per signal *role* of the
wire contract (``dbc.contract``: input roles such as ``sl_angle_rad``, drive-status roles such as
``enabled``), compiled into per-frame checks for every corner that has the role. A rule may bound
the physical value (``min``/``max``, inside the DBC range: an encoder angle outside the SL's
travel), bound its rate of change between two frames (``max_rate_per_s`` plus ``rate_tolerance``
for noise and quantisation: faster than the sensed quantity can move), or name a ``bad_value``
(a drive flag: DriveEnabled 0, OverTemp 1). Each rule says its ``reaction`` and its ``reason``:

- ``use``: the value is used; the violation is only counted and reported (PlausFail bit);
- ``reject``: the frame is a fault like a CRC failure (``daemon.inputs``): never used, its cycle's
  values of that frame discarded, counted in the error hysteresis;
- ``degrade``: the frame's values are kept but its corner is invalid while they say so (zero
  speed at once, DEGRADED, then SAFE: ``daemon.state``).

A rule on a drive-status role reports as DriveFault, any other as PlausFail (SAVGS_STATUS /
SAVGS_DIAG). Rules are checked (``daemon.inputs.InputValidity.ingest``) only on frames that passed
format, CRC, timestamp, counter, rate and DBC range checks: a value breaks its rule if it is outside
[lo, hi], equals ``bad_value``, or differs from the input's last used value by more than
``max_rate_per_s * dt + rate_tolerance`` (dt between their bus timestamps).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from common.config import ConfigError, bounded
from dbc.codec import Codec
from dbc.contract import Network


class Reaction(IntEnum):
    """What a violated rule does (module docstring)."""

    USE = 0
    REJECT = 1
    DEGRADE = 2


@dataclass(frozen=True)
class PlausibilityRule:
    """One entry of ``ecu.plausibility``: the rule of one signal role."""

    reaction: str                                    # use | reject | degrade
    reason: str                                      # why the value is implausible and why this reaction
    min: float | None = None                         # physical, the signal's unit
    max: float | None = None
    max_rate_per_s: float | None = bounded(gt=0, default=None, unit="signal unit per s")
    rate_tolerance: float = bounded(ge=0, default=0.0, unit="signal unit")   # noise + quantisation per frame
    bad_value: float | None = None                   # a flag's value that is a fault

    def __post_init__(self) -> None:
        if self.reaction not in REACTIONS:
            raise ValueError(f"reaction: must be one of {', '.join(REACTIONS)}, got {self.reaction!r}")
        if not self.reason.strip():
            raise ValueError("reason: must say why")
        if self.min is not None and self.max is not None and not self.min < self.max:
            raise ValueError(f"min {self.min} must be < max {self.max}")
        if self.min is None and self.max is None and self.max_rate_per_s is None and self.bad_value is None:
            raise ValueError("a rule needs min/max, max_rate_per_s or bad_value")


REACTIONS = {"use": Reaction.USE, "reject": Reaction.REJECT, "degrade": Reaction.DEGRADE}


class CompiledRule(NamedTuple):
    """A rule bound to one signal of one frame (what ``daemon.inputs`` evaluates per frame)."""

    signal: str
    lo: float                # -inf / +inf when unbounded
    hi: float
    max_rate_per_s: float    # inf: no rate rule
    rate_tolerance: float
    bad_value: float         # NaN: none
    reaction: Reaction
    drive: bool              # a drive-status role: reported as DriveFault


def compile_rules(rules: Mapping[str, PlausibilityRule], codec: Codec, network: Network,
                  source: str, field: str = "ecu.plausibility") -> dict[str, tuple[CompiledRule, ...]]:
    """Per input frame, the rules of the roles its corners map into it (a role no corner has, or a
    bound outside the signal's DBC range, is a ``ConfigError``)."""
    by_frame: dict[str, list[CompiledRule]] = {}
    for role, rule in rules.items():
        where = f"{field}.{role}"
        refs = [(c.inputs.get(role) or c.drive_status.get(role), role in c.drive_status) for c in network.corners]
        if not refs or any(ref is None for ref, _ in refs):
            known = sorted({*network.corners[0].inputs, *network.corners[0].drive_status})
            raise ConfigError(source, where, f"not a signal role of {network.source} (roles: {', '.join(known)})")
        for ref, drive in refs:
            assert ref is not None
            lo_dbc, hi_dbc = codec.frames[ref.frame].ranges[ref.signal]
            lo = -math.inf if rule.min is None else rule.min
            hi = math.inf if rule.max is None else rule.max
            if (rule.min is not None and not lo_dbc <= lo <= hi_dbc) or (rule.max is not None
                                                                          and not lo_dbc <= hi <= hi_dbc):
                raise ConfigError(source, where, f"[{rule.min}, {rule.max}] outside the DBC range of {ref} "
                                  f"[{lo_dbc}, {hi_dbc}]")
            compiled = CompiledRule(ref.signal, lo, hi, rule.max_rate_per_s or math.inf, rule.rate_tolerance,
                                    math.nan if rule.bad_value is None else rule.bad_value,
                                    REACTIONS[rule.reaction], drive)
            frame_rules = by_frame.setdefault(ref.frame, [])
            if compiled not in frame_rules:
                frame_rules.append(compiled)
    return {f: tuple(r) for f, r in by_frame.items()}
