"""Simulation: trajectories, IMU synthesis consistent with the mechanization, GNSS fixes
with the paper's Table 1 error figures."""
