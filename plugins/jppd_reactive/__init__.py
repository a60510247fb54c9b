"""jppd_reactive: the reactive baseline planners ``dwa`` and ``vo``."""
