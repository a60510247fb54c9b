"""jppd_cbf plugin package (work in progress)."""
