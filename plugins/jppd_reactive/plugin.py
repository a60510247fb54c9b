"""Hook implementations of the jppd_reactive plugin."""
