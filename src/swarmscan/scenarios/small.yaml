# A small building and two drones: the scenario the tests and `make demo` fly.
# Sized so that a whole mission (the planner gives about 156 m of trajectory per drone: ~105 s at 1.5 m/s,
# i.e. ~1,050 frames in all at 5 frames/s) simulates in well under two minutes of CPU.
name: small
description: A 12 x 8 x 6 m building with balconies and pilasters, two drones at 4 m, light wind.
seed: 1
world:
  size_m: [12.0, 8.0, 6.0]
  neighbour_clearance_m: 10.0
camera:
  width: 640
  height: 480
  hfov_deg: 90.0
frame_rate_hz: 5.0
physics_rate_hz: 50.0
drone:
  preset: paper
  max_speed_mps: 2.5
  max_vertical_speed_mps: 1.0
  max_accel_mps2: 2.0
  max_yaw_rate_dps: 45.0
  battery_s: 300.0
  cruise_speed_mps: 1.5
  hover_height_m: 1.5
wind:
  steady_mps: 1.0
  direction_deg: 30.0
  gust_std_mps: 0.3
  gust_tau_s: 3.0
sensors:
  telemetry_rate_hz: 25.0
mission:
  n_drones: 2
  distance_m: 4.0
  overlap: 0.4
  gap_m: 1.0
  speed_mps: 1.5
  battery_s: 300.0
  rough_bounds_margin_m: 1.0
  takeoff_height_m: 1.5
  min_separation_m: 2.0
placement:
  position_std_m: 0.15
  yaw_std_deg: 2.0
