"""jppd_cbf: the ``cbf_qp`` control-barrier-function safety filter (OSQP)."""
