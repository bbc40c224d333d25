"""The exported QGroundControl .plan files are read by a real parser: MAVSDK 4.x MissionRaw's importer.

MAVSDK needs a System before its plugins work; a pymavlink thread sending HEARTBEATs on loopback UDP
plays the autopilot (DESIGN.md §8b), on a free port.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest

from swarmscan.geometry import Box3
from swarmscan.planning import PlanRequest, plan_mission
from swarmscan.planning import qgc_export as q


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture(scope="module")
def mission_raw():
    mavsdk_mod = pytest.importorskip("mavsdk.mavsdk", reason="MAVSDK (extra 'drones') is not installed")
    mavutil = pytest.importorskip("pymavlink.mavutil", reason="pymavlink (extra 'drones') is not installed")
    from mavsdk.component_type import ComponentType
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    port = _free_udp_port()
    m = mavsdk_mod.Mavsdk(mavsdk_mod.Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    m.add_any_connection(f"udpin://127.0.0.1:{port}")
    stop = threading.Event()

    def heartbeat():
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        while not stop.is_set():
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR, mavutil.mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
            time.sleep(0.1)
        conn.close()

    th = threading.Thread(target=heartbeat, daemon=True)
    th.start()
    system = m.first_autopilot(10.0)
    if system is None:
        stop.set()
        pytest.skip("MAVSDK found no system on loopback UDP (no networking in this sandbox?)")
    yield MissionRaw(system)
    stop.set()
    th.join(timeout=2)


def test_mavsdk_imports_our_plan(tmp_path, mission_raw):
    m = plan_mission(PlanRequest(Box3.from_size((30, 20, 15)), 2, speed_mps=2.0, distance_m=5.0, overlap=0.4,
                                 resource_m=1e5, gap_m=2.0))
    origin = q.GeoOrigin(59.97, 30.32, 10.0, heading_deg=90.0)
    plans = q.mission_plans(m, origin)
    assert set(plans) == {"d0.plan", "d1.plan"}
    path = tmp_path / "d1.plan"
    path.write_text(plans["d1.plan"])
    data = mission_raw.import_qgroundcontrol_mission(str(path))
    items = data.mission_items
    doc = json.loads(plans["d1.plan"])
    assert len(items) == len(doc["mission"]["items"])
    cmds = [it.command for it in items]
    assert cmds[0] == q.MAV_CMD_DO_CHANGE_SPEED and cmds[1] == q.MAV_CMD_NAV_TAKEOFF and cmds[-1] == q.MAV_CMD_NAV_LAND
    d = m.drones[1]
    assert cmds.count(q.MAV_CMD_IMAGE_START_CAPTURE) == d.n_images
    assert q.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW in cmds
    # the waypoints come back at the right place: compare lat/lon (1e-7 deg) with our own conversion
    nav = [it for it in items if it.command == q.MAV_CMD_NAV_WAYPOINT]
    assert len(nav) == len(d.waypoints) - 2
    for it, w in zip(nav, d.waypoints[1:-1], strict=True):
        lat, lon, _ = origin.to_wgs84(w.position)
        assert abs(it.x - round(lat * 1e7)) <= 1 and abs(it.y - round(lon * 1e7)) <= 1
        assert it.z == pytest.approx(w.position[2] - d.waypoints[0].position[2], abs=1e-3)
    gimbal_pitches = [it.param1 for it in items if it.command == q.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW]
    assert -90.0 in gimbal_pitches and 0.0 in gimbal_pitches


def test_geo_origin_conversion_distances_and_heading():
    o = q.GeoOrigin(45.0, 7.0, 100.0, heading_deg=30.0)
    lat0, lon0, alt0 = o.to_wgs84(np.zeros(3))
    assert (lat0, lon0, alt0) == (45.0, 7.0, 100.0)
    lat, lon, alt = o.to_wgs84(np.array([1000.0, 0.0, 5.0]))
    # +x points 30 deg east of north: 866 m north, 500 m east
    north = (lat - 45.0) * 111132.0
    east = (lon - 7.0) * 111320.0 * np.cos(np.radians(45.0))
    assert north == pytest.approx(866.0, rel=5e-3) and east == pytest.approx(500.0, rel=5e-3) and alt == 105.0
    assert o.compass_yaw_deg(0.0) == pytest.approx(30.0)  # camera along +x
    assert o.compass_yaw_deg(90.0) == pytest.approx(300.0)  # along +y, 90 deg CCW of +x


def test_battery_mode_writes_one_plan_per_sortie():
    m = plan_mission(PlanRequest(Box3.from_size((60, 40, 30)), 3, speed_mps=1.0, distance_m=5.0, overlap=0.4,
                                 battery_s=300.0, gap_m=2.0, split_by_battery=True))
    plans = q.mission_plans(m, q.GeoOrigin())
    assert len(plans) == sum(d.n_sorties for d in m.drones)
    assert "d0_sortie00.plan" in plans
