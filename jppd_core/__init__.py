"""jppd_core: types, interfaces, registry, scenario schema, simulator, closed loop and metrics.

The core is algorithm-free: it imports no plugin and none of torch, casadi, osqp, cvxpy or
filterpy.
"""

__version__ = "0.1.0"
