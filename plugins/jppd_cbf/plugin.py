"""Hook implementations of the jppd_cbf plugin."""
