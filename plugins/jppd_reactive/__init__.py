"""jppd_reactive plugin package (work in progress)."""
