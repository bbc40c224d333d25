# The paper's simulated experiment (section 4.2): a 60 x 40 x 30 m building, three drones at 1 m/s,
# distance D = 5 m to the walls, 40 % overlap between rows.
# One departure, on purpose: the paper's five-minute battery cannot fly this plan. With a real (pinhole)
# 90 deg x 74 deg camera at D = 5 m, 40 % overlap needs rows 4.5 m apart and a ~820 m snake per drone
# (`swarmscan plan` says so and what would fix it); the paper's 345 m come from its footprint formula,
# which leaves gaps between rows. So the battery here is 20 minutes; everything else is the paper's.
# This variant also scans the two side facades, so that the whole building can be judged (`paper` leaves
# them unseen); the two outer drones then fly ~1180 m, hence a 25-minute battery.
# Frames at 5 Hz (0.2 m of motion between frames at 1 m/s) keep the simulation affordable.
name: paper-sides
description: The paper's section 4.2 experiment with the side facades scanned too (the outer drones fly ~1180 s, so a 25-minute battery).
seed: 42
world:
  size_m: [60.0, 40.0, 30.0]
  ground_size_m: 200.0
  neighbour_clearance_m: 20.0
camera:
  width: 640
  height: 480
  hfov_deg: 90.0
frame_rate_hz: 5.0
physics_rate_hz: 50.0
drone:
  preset: paper
  battery_s: 1500.0
  cruise_speed_mps: 1.0
  hover_height_m: 2.0
wind:
  steady_mps: 2.0
  direction_deg: 60.0
  gust_std_mps: 0.5
  gust_tau_s: 3.0
sensors:
  telemetry_rate_hz: 25.0
mission:
  n_drones: 3
  distance_m: 5.0
  overlap: 0.4
  gap_m: 2.0
  speed_mps: 1.0
  battery_s: 1500.0
  rough_bounds_margin_m: 2.0
  takeoff_height_m: 2.0
  min_separation_m: 3.0
  # the paper's plan (section 4.2) has no side facades; here they are scanned (31 % of the facade and roof
  # surface): the two outer drones' snakes grow to ~1180 m, beyond the 20-minute battery of `paper`
  side_facades: true
placement:
  position_std_m: 0.3
  yaw_std_deg: 3.0
