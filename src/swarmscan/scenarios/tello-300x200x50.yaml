# The paper's section 4.1 example: DJI Tellos (13 min of battery, 8 m/s) and a 300 x 200 x 50 m building.
# The camera is 640 x 370 with 90 degrees horizontal field of view, i.e. about 60 degrees vertical with
# square pixels - the paper's HFOV = pi/2, VFOV = pi/3. The Tello has no gimbal; the simulated one keeps a
# pitch gimbal so that the method's roof pass can be flown.
name: tello-300x200x50
description: Section 4.1 - four Tello-class drones (13 min, 8 m/s) on a 300 x 200 x 50 m building, D = 10 m.
seed: 300
world:
  size_m: [300.0, 200.0, 50.0]
  ground_size_m: 800.0
  neighbour_clearance_m: 40.0
  texels_per_m: 32.0
camera:
  width: 640
  height: 370
  hfov_deg: 90.0
frame_rate_hz: 10.0
physics_rate_hz: 50.0
drone:
  preset: tello
wind:
  steady_mps: 3.0
  direction_deg: 120.0
  gust_std_mps: 1.0
  gust_tau_s: 4.0
sensors:
  telemetry_rate_hz: 25.0
mission:
  n_drones: 4
  distance_m: 10.0
  overlap: 0.4
  gap_m: 5.0
  speed_mps: 8.0
  battery_s: 780.0
  rough_bounds_margin_m: 5.0
  takeoff_height_m: 2.0
  min_separation_m: 5.0
placement:
  position_std_m: 0.3
  yaw_std_deg: 3.0
