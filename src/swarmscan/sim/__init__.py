"""Simulator: textured virtual building, renderer, drone dynamics, emulated sensors, scenarios. Owns ground truth."""
