"""Perception: visual odometry, Kalman filter, online map, distance to the wall, building edges."""
