"""Scenarios: one YAML file describes a whole simulated mission (world, camera, drones, wind, sensors, goals).

``load_scenario("small")`` reads a preset shipped in ``swarmscan/scenarios/``; any other argument is a path.
A file may start from a preset with ``extends: <preset>`` and override only what differs. Every section
is a typed dataclass; unknown keys and out-of-range values raise :class:`~swarmscan.errors.ConfigError`
with one line saying which. :meth:`Scenario.to_dict` gives the resolved configuration for the run folder.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.geometry import Box3, CameraIntrinsics
from swarmscan.sim.battery import BatteryConfig
from swarmscan.sim.dynamics import DynamicsConfig
from swarmscan.sim.sensors import SensorNoiseConfig
from swarmscan.sim.truth import TruthConfig
from swarmscan.sim.wind import WindConfig

log = logging.getLogger(__name__)

PRESETS = ("paper", "paper-sides", "paper-targets", "paper-targets-dense", "small", "small-targets",
           "tello-300x200x50")
"""Names of the scenario files shipped with the package."""


def _convert(value: Any, type_str: str, where: str) -> Any:
    """Coerce a YAML value to the annotated type of a config field (annotations are strings here)."""
    optional = "None" in type_str
    if value is None:
        if optional:
            return None
        raise ConfigError(f"{where} must not be empty")
    base = type_str.replace("| None", "").strip()
    try:
        if base == "bool":
            if not isinstance(value, bool):
                raise ValueError("expected true or false")
            return value
        if base == "int":
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError("expected a whole number")
            return int(float(value))
        if base == "float":
            if isinstance(value, bool):
                raise ValueError("expected a number")
            v = float(value)
            if not np.isfinite(v):
                raise ValueError("expected a finite number")
            return v
        if base == "str":
            if not isinstance(value, str):
                raise ValueError("expected text")
            return value
        if base.startswith("tuple"):
            if isinstance(value, str) or not hasattr(value, "__iter__"):
                raise ValueError("expected a list of numbers")
            return tuple(float(v) for v in value)
        if base.startswith("dict"):
            if not isinstance(value, dict):
                raise ValueError("expected a mapping")
            return copy.deepcopy(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: bad value {value!r} ({exc})") from None
    return value


def _build(cls, d: Any, section: str):
    """Dataclass ``cls`` from mapping ``d``; unknown keys and bad values are ConfigErrors naming ``section``."""
    if d is None:
        d = {}
    if not isinstance(d, dict):
        raise ConfigError(f"scenario section '{section}' must be a mapping, got {type(d).__name__}")
    flds = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(flds))
    if unknown:
        raise ConfigError(f"unknown key(s) in scenario section '{section}': {', '.join(unknown)} "
                          f"(known: {', '.join(sorted(flds))})")
    kwargs = {k: _convert(v, str(flds[k].type), f"{section}.{k}") for k, v in d.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"scenario section '{section}': {exc}") from None


def _plain(obj) -> dict:
    """Dataclass -> YAML-friendly dict (tuples as lists)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else copy.deepcopy(v)
    return out


@dataclass(frozen=True)
class CameraConfig:
    """The drones' camera: from field-of-view angles, or from explicit intrinsics (fx given)."""

    width: int = 640
    """Image width, pixels."""
    height: int = 480
    """Image height, pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view, degrees (ignored when fx is given)."""
    vfov_deg: float | None = None
    """Vertical field of view, degrees; empty for square pixels."""
    fx: float | None = None
    """Focal length x, pixels (explicit intrinsics)."""
    fy: float | None = None
    """Focal length y, pixels; defaults to fx."""
    cx: float | None = None
    """Principal point x, pixels; defaults to the image centre."""
    cy: float | None = None
    """Principal point y, pixels; defaults to the image centre."""
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    """OpenCV distortion (k1, k2, p1, p2, k3) of the lens; applied to rendered images by the camera model."""

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ConfigError(f"camera size {self.width}x{self.height} must be at least 16x16 pixels")
        if len(self.distortion) != 5:
            raise ConfigError(f"camera distortion needs 5 coefficients (k1 k2 p1 p2 k3), got {len(self.distortion)}")
        self.intrinsics()  # validates FOV / focal lengths

    def intrinsics(self) -> CameraIntrinsics:
        if self.fx is not None:
            fy = self.fy if self.fy is not None else self.fx
            cx = self.cx if self.cx is not None else (self.width - 1) / 2.0
            cy = self.cy if self.cy is not None else (self.height - 1) / 2.0
            K = CameraIntrinsics(self.width, self.height, self.fx, fy, cx, cy, tuple(self.distortion))
        else:
            vfov = None if self.vfov_deg is None else np.radians(self.vfov_deg)
            K0 = CameraIntrinsics.from_fov(self.width, self.height, np.radians(self.hfov_deg), vfov)
            K = dataclasses.replace(K0, dist=tuple(self.distortion))
        return K


@dataclass(frozen=True)
class DroneConfig:
    """One drone model: its dynamics, battery and autopilot behaviour. In YAML all keys sit flat in ``drone:``."""

    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    """Speed, acceleration, yaw-rate limits, gimbal, jitter, wind drag."""
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    """Energy model."""
    hover_height_m: float = 1.5
    """Height the autopilot climbs to on take-off when the mission sets none, metres."""
    takeoff_speed_mps: float = 0.8
    """Climb rate of the autopilot's take-off, m/s."""
    land_speed_mps: float = 0.5
    """Descent rate of the autopilot's landing, m/s."""
    command_latency_s: float = 0.05
    """Delay between a command being sent and the autopilot acting on it, seconds."""
    command_timeout_s: float = 1.0
    """Without a new velocity command for this long the autopilot stops and hovers, seconds."""

    def __post_init__(self) -> None:
        for name in ("hover_height_m", "takeoff_speed_mps", "land_speed_mps", "command_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"drone {name} = {getattr(self, name)} must be positive")
        if self.command_latency_s < 0:
            raise ConfigError(f"drone command_latency_s {self.command_latency_s} must be >= 0")

    _OWN = ("hover_height_m", "takeoff_speed_mps", "land_speed_mps", "command_latency_s", "command_timeout_s")

    @staticmethod
    def preset(name: str) -> DroneConfig:
        """``tello`` (13 min at 8 m/s, 8 m/s max) or ``paper`` (5 min at 1 m/s)."""
        if name == "tello":
            return DroneConfig(DynamicsConfig(max_speed_mps=8.0, max_accel_mps2=4.0, max_yaw_rate_dps=100.0),
                               BatteryConfig.tello(), hover_height_m=1.2)
        if name == "paper":
            return DroneConfig(DynamicsConfig(max_speed_mps=3.0, max_accel_mps2=2.0, max_yaw_rate_dps=45.0),
                               BatteryConfig.paper())
        raise ConfigError(f"unknown drone preset {name!r} (known: tello, paper)")

    @staticmethod
    def from_dict(d: Any) -> DroneConfig:
        if d is None:
            d = {}
        if not isinstance(d, dict):
            raise ConfigError("scenario section 'drone' must be a mapping")
        d = dict(d)
        base = DroneConfig.preset(str(d.pop("preset"))) if "preset" in d else DroneConfig()
        dyn_keys = {f.name for f in dataclasses.fields(DynamicsConfig)}
        bat_keys = {f.name for f in dataclasses.fields(BatteryConfig)}
        dyn = {k: d.pop(k) for k in list(d) if k in dyn_keys}
        bat = {k: d.pop(k) for k in list(d) if k in bat_keys}
        own = {k: d.pop(k) for k in list(d) if k in DroneConfig._OWN}
        if d:
            raise ConfigError(f"unknown key(s) in scenario section 'drone': {', '.join(sorted(d))} "
                              f"(known: preset, {', '.join(sorted(dyn_keys | bat_keys | set(DroneConfig._OWN)))})")
        dynamics = _build(DynamicsConfig, {**_plain(base.dynamics), **dyn}, "drone")
        battery = _build(BatteryConfig, {**_plain(base.battery), **bat}, "drone")
        flds = {f.name: f for f in dataclasses.fields(DroneConfig)}
        kw = {k: _convert(v, str(flds[k].type), f"drone.{k}") for k, v in own.items()}
        try:
            return dataclasses.replace(base, dynamics=dynamics, battery=battery, **kw)
        except ConfigError as exc:
            raise ConfigError(f"scenario section 'drone': {exc}") from None

    def to_dict(self) -> dict:
        out = {**_plain(self.dynamics), **_plain(self.battery)}
        out.update({k: getattr(self, k) for k in self._OWN})
        return out


@dataclass(frozen=True)
class MissionConfig:
    """What the planner is given: the goals and the drones' budget (paper section 4)."""

    n_drones: int = 3
    """Number of drones flying at once."""
    distance_m: float = 5.0
    """Distance D from the camera to the wall, metres."""
    overlap: float = 0.4
    """Wanted overlap between neighbouring rows of images, 0..1."""
    gap_m: float = 2.0
    """Gap G between neighbouring sub-areas, metres."""
    speed_mps: float = 1.0
    """Cruise speed along the trajectory, m/s."""
    battery_s: float = 300.0
    """Battery time the planner may budget, seconds."""
    rough_bounds_margin_m: float = 0.0
    """The rough bounds given to the planner exceed the real building by this much on each side and on top, m."""
    takeoff_height_m: float = 1.5
    """Height the drones climb to on take-off, metres."""
    footprint_model: str = "pinhole"
    """``pinhole`` (a real camera's footprint) or ``paper`` (the paper's formulas 6-9)."""
    min_separation_m: float = 2.0
    """Separation between drones the safety monitor must keep, metres."""
    reserve_fraction: float = 0.1
    """Share of every battery the plan must leave unused, [0, 1)."""
    split_by_battery: bool = False
    """Plan sub-sub-areas and several sorties per drone when one battery cannot cover a sub-area (paper 3.4)."""
    side_facades: bool = True
    """The outer drones also scan the side facades (x ends; not in the paper, which leaves them unseen)."""
    scale_climb_m: float = 0.0
    """Climb before the first row that lets the barometer fix the map's scale, metres (0: none, as in the paper)."""

    def __post_init__(self) -> None:
        if not (0.0 <= self.reserve_fraction < 1.0):
            raise ConfigError(f"mission reserve_fraction {self.reserve_fraction} must be in [0, 1)")
        if self.n_drones < 1:
            raise ConfigError(f"mission n_drones {self.n_drones} must be at least 1")
        for name in ("distance_m", "speed_mps", "battery_s", "takeoff_height_m", "min_separation_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"mission {name} = {getattr(self, name)} must be positive")
        if not (0.0 <= self.overlap < 1.0):
            raise ConfigError(f"mission overlap {self.overlap} must be in [0, 1)")
        if not (math.isfinite(self.scale_climb_m) and self.scale_climb_m >= 0):
            raise ConfigError(f"mission scale_climb_m {self.scale_climb_m} must be a finite number >= 0 metres")
        if self.gap_m < 0 or self.rough_bounds_margin_m < 0:
            raise ConfigError("mission gap_m and rough_bounds_margin_m must be >= 0")
        if self.footprint_model not in ("pinhole", "paper"):
            raise ConfigError(f"mission footprint_model {self.footprint_model!r} must be 'pinhole' or 'paper'")


@dataclass(frozen=True)
class PlacementConfig:
    """How precisely a person places the drones on their start points by hand."""

    position_std_m: float = 0.2
    """Horizontal placement error, each axis, metres."""
    yaw_std_deg: float = 2.0
    """Heading placement error, degrees."""

    def __post_init__(self) -> None:
        if self.position_std_m < 0 or self.yaw_std_deg < 0:
            raise ConfigError("placement errors must be >= 0")


@dataclass
class Scenario:
    """A complete simulated mission. Build objects from it: ``world_config()``, ``camera``, ``drone``..."""

    name: str = "custom"
    """Short name, used for run folders."""
    seed: int = 0
    """Seed of every random process of the simulation (wind, noise, placement, textures unless set)."""
    description: str = ""
    """One sentence for people."""
    world: dict = field(default_factory=dict)
    """Passed to :meth:`swarmscan.sim.world.WorldConfig.from_dict`."""
    camera_config: CameraConfig = field(default_factory=CameraConfig)
    """The drones' camera (YAML key ``camera``)."""
    camera_model: dict = field(default_factory=dict)
    """Image effects (noise, exposure) passed to the simulator's camera model."""
    frame_rate_hz: float = 10.0
    """Camera frames per second of each drone."""
    physics_rate_hz: float = 50.0
    """Integration rate of the dynamics, Hz."""
    drone: DroneConfig = field(default_factory=DroneConfig)
    """The drone model (all drones alike)."""
    wind: WindConfig = field(default_factory=WindConfig)
    """Steady wind and gusts."""
    sensors: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    """Telemetry rate, noise and bias."""
    mission: MissionConfig = field(default_factory=MissionConfig)
    """The planner's inputs."""
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    """Hand-placement error of the start poses."""
    truth: TruthConfig = field(default_factory=TruthConfig)
    """Collision and proximity thresholds of the truth recorder."""

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise ConfigError("scenario name must be a non-empty string")
        if not (0 < self.frame_rate_hz <= self.physics_rate_hz):
            raise ConfigError(f"frame_rate_hz {self.frame_rate_hz} must be in (0, physics_rate_hz "
                              f"{self.physics_rate_hz}]")
        if not (10.0 <= self.physics_rate_hz <= 1000.0):
            raise ConfigError(f"physics_rate_hz {self.physics_rate_hz} must be in [10, 1000]")
        if self.sensors.telemetry_rate_hz > self.physics_rate_hz:
            raise ConfigError(f"telemetry_rate_hz {self.sensors.telemetry_rate_hz} exceeds physics_rate_hz "
                              f"{self.physics_rate_hz}")
        from swarmscan.sim.camera_model import CameraEffectsConfig

        try:
            CameraEffectsConfig.from_dict(self.camera_model)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"scenario section 'camera_model': {exc}") from None
        if self.mission.speed_mps > self.drone.dynamics.max_speed_mps:
            raise ConfigError(f"mission speed {self.mission.speed_mps} m/s exceeds the drone's maximum "
                              f"{self.drone.dynamics.max_speed_mps} m/s")

    # -- objects built from it ---------------------------------------------------------------------------
    @property
    def camera(self) -> CameraIntrinsics:
        """The drones' calibrated camera."""
        return self.camera_config.intrinsics()

    def world_config(self):
        """The :class:`swarmscan.sim.world.WorldConfig` (imported lazily; the world seed defaults to ours)."""
        from swarmscan.sim.world import WorldConfig

        d = dict(self.world)
        d.setdefault("seed", self.seed)
        return WorldConfig.from_dict(d)

    def takeoff_height_m(self) -> float:
        return self.mission.takeoff_height_m

    def rough_bounds(self, building_box: Box3) -> Box3:
        """The rough bounds the planner is given: the real box grown by the margin (not below the ground)."""
        m = self.mission.rough_bounds_margin_m
        return Box3(building_box.min - np.array([m, m, 0.0]), building_box.max + np.array([m, m, m]))

    # -- (de)serialisation --------------------------------------------------------------------------------
    _SECTIONS = {"camera": CameraConfig, "wind": WindConfig, "sensors": SensorNoiseConfig,
                 "mission": MissionConfig, "placement": PlacementConfig, "truth": TruthConfig}

    @staticmethod
    def from_dict(d: Any) -> Scenario:
        if not isinstance(d, dict):
            raise ConfigError(f"a scenario must be a mapping, got {type(d).__name__}")
        d = dict(d)
        if "extends" in d:
            base = _read_preset_dict(str(d.pop("extends")))
            base.pop("name", None)
            d = _deep_merge(base, d)
        known = {"name", "seed", "description", "world", "camera_model", "frame_rate_hz", "physics_rate_hz",
                 "drone", *Scenario._SECTIONS}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown scenario key(s): {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        kw: dict[str, Any] = {}
        for key, cls in Scenario._SECTIONS.items():
            if key in d:
                kw["camera_config" if key == "camera" else key] = _build(cls, d[key], key)
        if "drone" in d:
            kw["drone"] = DroneConfig.from_dict(d["drone"])
        flds = {f.name: f for f in dataclasses.fields(Scenario)}
        for key in ("name", "seed", "description", "world", "camera_model", "frame_rate_hz", "physics_rate_hz"):
            if key in d:
                kw[key] = _convert(d[key], str(flds[key].type), key)
        return Scenario(**kw)

    def to_dict(self) -> dict:
        """The resolved configuration; ``Scenario.from_dict(s.to_dict()) == s``."""
        out: dict[str, Any] = {"name": self.name, "seed": self.seed, "description": self.description,
                               "world": copy.deepcopy(self.world), "camera": _plain(self.camera_config),
                               "camera_model": copy.deepcopy(self.camera_model),
                               "frame_rate_hz": self.frame_rate_hz, "physics_rate_hz": self.physics_rate_hz,
                               "drone": self.drone.to_dict()}
        for key in ("wind", "sensors", "mission", "placement", "truth"):
            out[key] = _plain(getattr(self, key))
        return out

    def to_yaml(self) -> str:
        import yaml

        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.to_yaml())
        return path


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _parse_yaml(text: str, where: str) -> dict:
    import yaml

    try:
        d = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "syntax error"
        raise ConfigError(f"scenario {where} is not valid YAML: {first}") from None
    if not isinstance(d, dict):
        raise ConfigError(f"scenario {where} must contain a mapping")
    return d


def _read_preset_dict(name: str) -> dict:
    if name not in PRESETS:
        raise ConfigError(f"unknown scenario preset {name!r} (presets: {', '.join(PRESETS)}; or give a .yaml path)")
    text = resources.files("swarmscan").joinpath("scenarios", f"{name}.yaml").read_text()
    return _parse_yaml(text, f"preset '{name}'")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A preset by name (``paper``, ``small``, ``tello-300x200x50``) or a YAML file by path."""
    s = str(name_or_path)
    p = Path(s)
    if s in PRESETS and not p.exists():
        sc = Scenario.from_dict(_read_preset_dict(s))
    elif p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise ConfigError(f"scenario file {p} not found")
        sc = Scenario.from_dict(_parse_yaml(p.read_text(), str(p)))
    else:
        raise ConfigError(f"unknown scenario {s!r}: not a preset ({', '.join(PRESETS)}) nor a .yaml file")
    log.debug("scenario %s loaded (seed %d)", sc.name, sc.seed)
    return sc
