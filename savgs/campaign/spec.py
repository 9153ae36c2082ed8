"""The campaign file (``config/campaigns/*.yaml``) and the runs it names.

One job: load and validate a campaign file into frozen dataclasses (``load_campaign``: errors are
``ConfigError`` naming the file and the dotted field) and expand it into the list of run specs
(``plan_campaign``): the §4 scenario runs as a product, or a seeded random sample, over scenarios,
levels (MIL/SIL), actuator limit sets, exogenous angles Δθ_e [deg] (Fig. 24), road seeds, H-inf
weight variants (eq. 20-22, each resynthesised) and the vehicle parameter spread (factors on the
nominal values of config/vehicle.yaml and config/actuator.yaml); and the fleet replay (every log in a
folder replayed against a controller). Every value a run uses is fixed here, in the client, from
the campaign's ``seed``; a run's ``key`` is the sha256 of its spec and of the bytes of every config
file it reads, so a finished run is recognised on a re-run and a changed config is not.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from common.config import ConfigError, bounded, build, file_sha256, load_yaml, read_yaml, replace_checked
from firmware_model.hinf import HinfConfig
from firmware_model.vehicle import VehicleParams, corner_design, load_vehicle
from savgs.replay.harness import DEFAULT_TOL
from savgs.runners.request import DEFAULT_CORNER, ConfigPaths
from sim_bridge.actuator import ActuatorParams, load_actuator

ScenarioName = Literal["bump", "load_transfer", "road_a", "road_b", "road_c"]
Level = Literal["mil", "sil"]            # HIL runs are wall-clock paced on a real bus: not campaign material
LimitSetName = Literal["peak", "continuous"]
SEED_BOUND = 2 ** 31 - 1                 # road and sensor seeds drawn below this (numpy legacy seeding range)
SPAWN_ROAD_SEEDS, SPAWN_SPREAD = 1, 2    # SeedSequence spawn keys: independent streams of the campaign seed


@dataclass(frozen=True)
class FactorRange:
    """A factor on a nominal value: a product takes ``points`` evenly spaced values from ``min`` to
    ``max`` (one point: the mid value), a sample draws uniformly in [min, max]."""

    min: float = bounded(gt=0.0)
    max: float = bounded(gt=0.0)
    points: int = bounded(ge=1, default=3)

    def __post_init__(self) -> None:
        if self.min > self.max:
            raise ValueError(f"min {self.min} above max {self.max}")

    def grid(self) -> tuple[float, ...]:
        if self.points == 1:
            return (0.5 * (self.min + self.max),)
        return tuple(float(v) for v in np.linspace(self.min, self.max, self.points))


@dataclass(frozen=True)
class Spread:
    """Vehicle parameter spread, each a factor on the nominal value (None: nominal)."""

    sprung_mass: FactorRange | None = None       # × sprung mass (payload: the total mass moves with it)
    unsprung_mass: FactorRange | None = None     # × the corner's unsprung mass
    tyre_stiffness: FactorRange | None = None    # × the corner's tyre stiffness
    damper_scale: FactorRange | None = None      # × every slope of the corner's damper map (knees kept)
    actuator_limits: FactorRange | None = None   # × torque and power of both limit sets

    def ranges(self) -> dict[str, FactorRange]:
        return {f.name: r for f in dataclasses.fields(self) if (r := getattr(self, f.name)) is not None}


@dataclass(frozen=True)
class WeightsVariant:
    """An H-inf weight set: the shipped config/controller.yaml with dotted ``hinf`` fields scaled
    (e.g. ``output_weights.sprung_acceleration.gain: 2.0``); empty: the shipped controller."""

    name: str
    scale: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class RunAxes:
    """The scenario runs: every combination of the axes (``mode: product``) or ``samples`` spread
    points drawn from the campaign seed, each run on every combination of the discrete axes
    (``mode: sample``). An empty axis means the scenario's own value."""

    scenarios: tuple[ScenarioName, ...]
    levels: tuple[Level, ...] = ("mil",)
    limits: tuple[LimitSetName, ...] = ()
    duration_s: float | None = bounded(gt=0.0, unit="s", default=None)
    exo_angles_deg: tuple[float, ...] = ()
    road_seeds: tuple[int, ...] = ()
    random_road_seeds: int = bounded(ge=0, default=0)     # this many more seeds drawn from the campaign seed
    weights: tuple[WeightsVariant, ...] = ()
    spread: Spread = field(default_factory=Spread)
    mode: Literal["product", "sample"] = "product"
    samples: int = bounded(ge=1, default=1)

    def __post_init__(self) -> None:
        if not self.scenarios:
            raise ValueError("scenarios: at least one")
        if not self.levels:
            raise ValueError("levels: at least one")


@dataclass(frozen=True)
class FleetReplay:
    """Every log matching ``pattern`` in the folder ``logs`` (relative to the campaign file) replayed
    in lockstep against ``controller`` (an artifact; None: the daemon's own law)."""

    logs: str
    pattern: str = "*.log"
    controller: str | None = None
    controller_config: str | None = None   # the YAML ``controller`` was made from (None: the one it names)
    tol: float = bounded(gt=0.0, default=DEFAULT_TOL)


@dataclass(frozen=True)
class CampaignFile:
    name: str
    seed: int = bounded(ge=0)
    corner: str = DEFAULT_CORNER
    runs: RunAxes | None = None
    replay: FleetReplay | None = None


@dataclass(frozen=True)
class Campaign:
    """A loaded campaign: the file, its directory, the configs its runs read."""

    path: Path
    spec: CampaignFile
    configs: ConfigPaths
    weights: dict[str, HinfConfig | None]   # variant name -> its config (None: the shipped artifact)


@dataclass(frozen=True)
class Plan:
    """The campaign's runs in a fixed order; each spec is a JSON-able dict with its ``key``."""

    campaign: Campaign
    runs: tuple[dict[str, Any], ...]
    weights_hash: dict[str, str]            # variant name -> hash of what its controller is made from


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _scaled(obj: Any, dotted: str, factor: float, source: str, where: str) -> Any:
    """``obj`` with the field at ``dotted`` multiplied by ``factor`` (validated: ``replace_checked``)."""
    head, _, rest = dotted.partition(".")
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise ConfigError(source, where, f"no such controller field {dotted!r}")
    value = getattr(obj, head)
    if rest:
        return replace_checked(obj, source, where, **{head: _scaled(value, rest, factor, source, where)})
    if isinstance(value, bool) or not isinstance(value, float | int):
        raise ConfigError(source, where, f"{dotted!r} is not a number ({value!r})")
    parent = where[: -len(head) - 1]        # ``where`` ends with ``.head``: replace_checked appends it
    return replace_checked(obj, source, parent, **{head: float(value) * factor})


def weights_config(shipped: HinfConfig, variant: WeightsVariant, source: str, where: str) -> HinfConfig:
    cfg = shipped
    for dotted, factor in variant.scale.items():
        cfg = _scaled(cfg, dotted, factor, source, f"{where}.scale.{dotted}")
    return cfg


def spread_vehicle(vehicle: VehicleParams, corner: str, factors: dict[str, float], source: str,
                   where: str = "runs.spread") -> VehicleParams:
    """The vehicle with the spread ``factors`` applied (validated overrides of the frozen dataclasses)."""
    c = vehicle.corners[corner]
    if "unsprung_mass" in factors:
        c = replace_checked(c, source, f"{where}.unsprung_mass", unsprung_mass_kg=c.unsprung_mass_kg
                            * factors["unsprung_mass"])
    if "tyre_stiffness" in factors:
        c = replace_checked(c, source, f"{where}.tyre_stiffness", tyre_stiffness_n_m=c.tyre_stiffness_n_m
                            * factors["tyre_stiffness"])
    if "damper_scale" in factors:
        d, f = c.damper, factors["damper_scale"]
        damper = replace_checked(d, source, f"{where}.damper_scale",
                                 compression_low_n_s_m=d.compression_low_n_s_m * f,
                                 compression_high_n_s_m=d.compression_high_n_s_m * f,
                                 rebound_low_n_s_m=d.rebound_low_n_s_m * f, rebound_high_n_s_m=d.rebound_high_n_s_m * f)
        c = replace_checked(c, source, f"{where}.damper_scale", damper=damper)
    changes: dict[str, Any] = {"corners": {**vehicle.corners, corner: c}}
    if "sprung_mass" in factors:
        added_kg = vehicle.sprung_mass_kg * (factors["sprung_mass"] - 1.0)
        changes.update(sprung_mass_kg=vehicle.sprung_mass_kg + added_kg, total_mass_kg=vehicle.total_mass_kg + added_kg)
    return replace_checked(vehicle, source, f"{where}.sprung_mass" if "sprung_mass" in factors else where, **changes)


def spread_actuator(actuator: ActuatorParams, factors: dict[str, float], source: str,
                    where: str = "runs.spread.actuator_limits") -> ActuatorParams:
    """The actuator with both limit sets' torque and power scaled by ``factors['actuator_limits']``."""
    f = factors.get("actuator_limits")
    if f is None:
        return actuator
    sets = {name: replace_checked(lim, source, f"{where}.{name}", torque_n_m=lim.torque_n_m * f,
                                  power_w=lim.power_w * f) for name, lim in actuator.limit_sets.items()}
    return replace_checked(actuator, source, where, limit_sets=sets)


def load_campaign(path: str | Path, configs: ConfigPaths | None = None) -> Campaign:
    """Read and validate a campaign file; every weight variant, spread extreme and exogenous angle is
    checked against the configs here, before any run starts."""
    path = Path(path)
    source = str(path)
    spec = build(CampaignFile, read_yaml(path), source)
    if spec.runs is None and spec.replay is None:
        raise ConfigError(source, "runs", "a campaign needs runs, replay or both")
    configs = configs or ConfigPaths()
    vehicle = load_vehicle(configs.vehicle)
    if spec.corner not in vehicle.corners:
        raise ConfigError(source, "corner", f"no such corner in {configs.vehicle} (have: {', '.join(vehicle.corners)})")
    weights: dict[str, HinfConfig | None] = {}
    runs = spec.runs
    if runs is not None:
        shipped = load_yaml(HinfConfig, configs.controller, "hinf")
        for i, variant in enumerate(runs.weights):
            if variant.name in weights:
                raise ConfigError(source, f"runs.weights[{i}].name", f"duplicate variant name {variant.name!r}")
            weights[variant.name] = weights_config(shipped, variant, source, f"runs.weights[{i}]") \
                if variant.scale else None
        lo, hi = vehicle.corners[spec.corner].sl_range_deg
        for i, angle in enumerate(runs.exo_angles_deg):
            if not lo <= angle <= hi:
                raise ConfigError(source, f"runs.exo_angles_deg[{i}]", f"{angle} deg outside the SL range [{lo:g}, "
                                  f"{hi:g}] deg of corner {spec.corner}")
        for i, seed in enumerate(runs.road_seeds):
            if not 0 <= seed < SEED_BOUND:
                raise ConfigError(source, f"runs.road_seeds[{i}]", f"must be in [0, {SEED_BOUND}), got {seed}")
        ranges = runs.spread.ranges()
        actuator = load_actuator(configs.actuator)
        for pick in ("min", "max"):   # every bound is monotonic in its factor: the extremes decide
            factors = {name: getattr(r, pick) for name, r in ranges.items()}
            corner_design(spread_vehicle(vehicle, spec.corner, factors, source), spec.corner)
            spread_actuator(actuator, factors, source)
    if spec.replay is not None:
        folder = (path.parent / spec.replay.logs)
        if not folder.is_dir():
            raise ConfigError(source, "replay.logs", f"no such folder {folder}")
        if spec.replay.controller is not None and not (path.parent / spec.replay.controller).is_file():
            raise ConfigError(source, "replay.controller", f"no such artifact {path.parent / spec.replay.controller}")
    return Campaign(path, spec, configs, weights)


def _config_fingerprint(configs: ConfigPaths) -> str:
    """sha256 of every config file a scenario run reads."""
    return file_sha256(*(getattr(configs, f.name) for f in dataclasses.fields(configs)))


def _spread_points(axes: RunAxes, seed: int) -> list[dict[str, float]]:
    ranges = axes.spread.ranges()
    if axes.mode == "product":
        names = list(ranges)
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*(ranges[n].grid() for n in names))]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SPAWN_SPREAD,)))
    return [{name: float(rng.uniform(r.min, r.max)) for name, r in ranges.items()} for _ in range(axes.samples)]


def road_seeds(axes: RunAxes, seed: int) -> list[int | None]:
    drawn: list[int] = []
    if axes.random_road_seeds:
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SPAWN_ROAD_SEEDS,)))
        drawn = [int(s) for s in rng.integers(0, SEED_BOUND, size=axes.random_road_seeds)]
    seeds: list[int | None] = [*axes.road_seeds, *drawn]
    return seeds or [None]


def plan_campaign(campaign: Campaign) -> Plan:
    """Every run of ``campaign`` as a spec dict with its ``key`` (module docstring), in file order."""
    spec, runs = campaign.spec, []
    weights_hash: dict[str, str] = {}
    fingerprint = _config_fingerprint(campaign.configs)
    for name, cfg in campaign.weights.items():
        made_of = {"shipped": file_sha256(campaign.configs.controller)} if cfg is None else dataclasses.asdict(cfg)
        weights_hash[name] = sha256_text(_canonical({"weights": made_of, "corner": spec.corner,
                                                     "discretisation": file_sha256(campaign.configs.controller),
                                                     "vehicle": file_sha256(campaign.configs.vehicle)}))
    axes = spec.runs
    if axes is not None:
        variants = list(campaign.weights) or [None]
        combos = itertools.product(axes.scenarios, axes.levels, list(axes.limits) or [None],
                                   list(axes.exo_angles_deg) or [None], road_seeds(axes, spec.seed), variants,
                                   _spread_points(axes, spec.seed))
        for scenario, level, limits, exo, seed, variant, spread in combos:
            run = {"kind": "scenario", "scenario": scenario, "level": level, "limits": limits,
                   "duration_s": axes.duration_s, "seed": seed, "exo_angle_deg": exo, "corner": spec.corner,
                   "weights": variant, "spread": spread}
            controller = weights_hash[variant] if variant is not None else "shipped"
            run["key"] = sha256_text(_canonical({**run, "controller": controller, "configs": fingerprint}))
            runs.append(run)
    if spec.replay is not None:
        rp = spec.replay
        folder = campaign.path.parent / rp.logs
        controller = str(campaign.path.parent / rp.controller) if rp.controller else None
        controller_config = str(campaign.path.parent / rp.controller_config) if rp.controller_config else None
        made_of = {"controller": file_sha256(controller) if controller else None,
                   "daemon": file_sha256(campaign.configs.daemon), "vehicle": file_sha256(campaign.configs.vehicle),
                   "firmware": file_sha256(campaign.configs.firmware), "tol": rp.tol}
        for log in sorted(folder.glob(rp.pattern)):
            run = {"kind": "replay", "log": str(log), "controller": controller, "controller_config": controller_config,
                   "corner": spec.corner, "tol": rp.tol}
            run["key"] = sha256_text(_canonical({**run, "log_sha256": file_sha256(log), **made_of}))
            runs.append(run)
    keys = [r["key"] for r in runs]
    if len(set(keys)) != len(keys):
        raise ConfigError(str(campaign.path), "runs", "two runs of the campaign are the same run (repeated axis value)")
    return Plan(campaign, tuple(runs), weights_hash)
