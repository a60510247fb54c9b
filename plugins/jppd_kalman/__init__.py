"""jppd_kalman plugin package (work in progress)."""
