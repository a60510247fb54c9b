"""Hook implementations of the jppd_mpc plugin."""
