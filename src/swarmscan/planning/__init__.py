"""The paper's method parameters (formulas 1-9), work division, snake trajectories, mission I/O and exports."""
