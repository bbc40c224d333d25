"""Perception: visual odometry, Kalman filter, online map, distance to the wall, building edges.

Estimators here receive only what a drone sends (:class:`~swarmscan.drones.messages.CameraFrame`,
:class:`~swarmscan.drones.messages.Telemetry`), configuration and the planned start pose; nothing here imports
the simulator (tests/perception/test_no_ground_truth.py checks it). Modules are imported lazily by users:

* :mod:`.localizer` — :class:`DroneLocalizer` (VO + Kalman filter + tracking against the drone's own map)
* :mod:`.vo`, :mod:`.features` — FAST + KLT front-end, essential-matrix relative pose
* :mod:`.kalman` — the paper's constant-velocity filter
* :mod:`.online_map` — :class:`OnlineMap`, voxel-filtered points of every drone, PLY
* :mod:`.wall_distance` — :func:`estimate_wall_distance`
* :mod:`.edges` — :func:`detect_vertical_border`, :func:`detect_roof_line`
* :mod:`.smoother` — :func:`smooth_trajectory`, after the flight, on the sightings recorded in :mod:`.corrections`
"""
