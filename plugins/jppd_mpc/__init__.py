"""jppd_mpc plugin package (work in progress)."""
