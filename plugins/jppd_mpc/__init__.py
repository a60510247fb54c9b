"""MPC baselines: ``mpc_cv`` (nonlinear MPC over forecast participants) and ``sicnav`` (bilevel MPC
with the participants' ORCA responses as KKT conditions), both solved with CasADi and ipopt."""
