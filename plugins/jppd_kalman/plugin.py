"""Hook implementations of the jppd_kalman plugin."""
