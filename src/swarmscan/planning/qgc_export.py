"""QGroundControl ``.plan`` export: one mission per drone (per sortie in battery mode), in WGS84.

The local world frame (x along the building, y across, z up, metres) is placed on the Earth by a
:class:`GeoOrigin`: the latitude, longitude and altitude of the world origin and the compass heading of
the world +x axis. Over the few kilometres of a building scan a local tangent plane on the WGS84
ellipsoid is accurate to centimetres.

Mission items are MAVLink commands as QGroundControl writes them (``SimpleItem``): a speed change, a
take-off, waypoints with the vehicle yaw, gimbal pitch commands where the pitch changes, a single-image
camera trigger at every capture point, and a landing at the base. Altitudes are relative to the
take-off point (``MAV_FRAME_GLOBAL_RELATIVE_ALT``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from swarmscan.errors import ConfigError
from swarmscan.planning.mission import DronePlan, Mission, Waypoint

# MAVLink command ids (common.xml) and frames.
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000
MAV_CMD_IMAGE_START_CAPTURE = 2000
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2

_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class GeoOrigin:
    """Where the world frame sits on the Earth."""

    lat_deg: float = 59.9715
    """Latitude of the world origin, degrees (default: a campus in Saint Petersburg)."""
    lon_deg: float = 30.3238
    """Longitude of the world origin, degrees."""
    alt_m: float = 0.0
    """Altitude (AMSL) of the world origin, metres."""
    heading_deg: float = 90.0
    """Compass bearing of the world +x axis, degrees clockwise from north (90: x points east)."""

    def __post_init__(self) -> None:
        if not (-85.0 < self.lat_deg < 85.0) or not (-180.0 <= self.lon_deg <= 180.0):
            raise ConfigError(f"origin lat/lon {self.lat_deg}, {self.lon_deg} out of range")
        if not all(math.isfinite(v) for v in (self.alt_m, self.heading_deg)):
            raise ConfigError("origin altitude and heading must be finite numbers")

    def to_wgs84(self, p_world: np.ndarray) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of a world point (3,)."""
        h = math.radians(self.heading_deg)
        x, y, z = (float(v) for v in p_world)
        east = x * math.sin(h) - y * math.cos(h)
        north = x * math.cos(h) + y * math.sin(h)
        phi = math.radians(self.lat_deg)
        s = 1.0 - _WGS84_E2 * math.sin(phi) ** 2
        r_meridian = _WGS84_A * (1.0 - _WGS84_E2) / s ** 1.5
        r_normal = _WGS84_A / math.sqrt(s)
        lat = self.lat_deg + math.degrees(north / r_meridian)
        lon = self.lon_deg + math.degrees(east / (r_normal * math.cos(phi)))
        return lat, lon, self.alt_m + z

    def compass_yaw_deg(self, yaw_world_deg: float) -> float:
        """Compass heading (0 north, clockwise, [0, 360)) of a world yaw (CCW from +x)."""
        return (self.heading_deg - yaw_world_deg) % 360.0


def _item(seq: int, command: int, params: list, frame: int = MAV_FRAME_MISSION) -> dict:
    clean = [None if (isinstance(v, float) and math.isnan(v)) else v for v in params]
    return {"autoContinue": True, "command": command, "doJumpId": seq, "frame": frame, "params": clean,
            "type": "SimpleItem"}


def _nav_item(seq: int, command: int, wp_pos: np.ndarray, home_z: float, origin: GeoOrigin, p1: float = 0.0,
              yaw: float = math.nan) -> dict:
    lat, lon, _ = origin.to_wgs84(wp_pos)
    rel = float(wp_pos[2] - home_z)
    d = _item(seq, command, [p1, 0.0, 0.0, yaw, lat, lon, round(rel, 3)], MAV_FRAME_GLOBAL_RELATIVE_ALT)
    d.update({"AMSLAltAboveTerrain": None, "Altitude": round(rel, 3), "AltitudeMode": 1})
    return d


def plan_items(waypoints: list[Waypoint], speed_mps: float, origin: GeoOrigin, acceptance_m: float = 0.5) -> dict:
    """A QGroundControl ``.plan`` document for one flight (base to base)."""
    if len(waypoints) < 2:
        raise ConfigError("a flight needs at least two waypoints")
    home = waypoints[0].position
    items: list[dict] = []

    def seq() -> int:
        return len(items) + 1

    items.append(_item(seq(), MAV_CMD_DO_CHANGE_SPEED, [1.0, float(speed_mps), -1.0, 0.0, 0.0, 0.0, 0.0]))
    airborne = waypoints[1:-1] if len(waypoints) > 2 else waypoints[1:]
    first = airborne[0]
    items.append(_nav_item(seq(), MAV_CMD_NAV_TAKEOFF, np.array([home[0], home[1], max(first.position[2],
                           home[2] + 1.0)]), home[2], origin, yaw=origin.compass_yaw_deg(first.yaw_deg)))
    pitch = None
    for w in airborne:
        if pitch is None or abs(w.pitch_deg - pitch) > 1e-6:
            items.append(_item(seq(), MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                               [float(w.pitch_deg), 0.0, math.nan, math.nan, 0.0, 0.0, 0.0]))
            pitch = w.pitch_deg
        items.append(_nav_item(seq(), MAV_CMD_NAV_WAYPOINT, w.position, home[2], origin,
                               p1=0.0, yaw=round(origin.compass_yaw_deg(w.yaw_deg), 3)))
        items[-1]["params"][1] = acceptance_m
        if w.capture:
            items.append(_item(seq(), MAV_CMD_IMAGE_START_CAPTURE, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    items.append(_nav_item(seq(), MAV_CMD_NAV_LAND, waypoints[-1].position, home[2], origin))
    lat, lon, alt = origin.to_wgs84(home)
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {"cruiseSpeed": float(speed_mps), "firmwareType": MAV_AUTOPILOT_PX4, "globalPlanAltitudeMode": 1,
                    "hoverSpeed": float(speed_mps), "items": items, "plannedHomePosition": [lat, lon, alt],
                    "vehicleType": MAV_TYPE_QUADROTOR, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def drone_plans(drone: DronePlan, speed_mps: float, origin: GeoOrigin) -> dict[str, dict]:
    """File name -> ``.plan`` document for every sortie of ``drone`` (``<id>.plan`` for a single sortie)."""
    by_sortie: dict[int, list[Waypoint]] = {}
    for w in drone.waypoints:
        by_sortie.setdefault(w.sortie, []).append(w)
    if len(by_sortie) == 1:
        return {f"{drone.id}.plan": plan_items(next(iter(by_sortie.values())), speed_mps, origin)}
    return {f"{drone.id}_sortie{k:02d}.plan": plan_items(wps, speed_mps, origin)
            for k, wps in sorted(by_sortie.items())}


def mission_plans(mission: Mission, origin: GeoOrigin) -> dict[str, str]:
    """File name -> JSON text of every ``.plan`` of the mission."""
    out: dict[str, str] = {}
    for d in mission.drones:
        for name, doc in drone_plans(d, mission.speed_mps, origin).items():
            out[name] = json.dumps(doc, indent=1) + "\n"
    return out
