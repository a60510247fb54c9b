"""Hook implementations of the jppd_cbf plugin (entry point ``cbf = "jppd_cbf.plugin"``).

Registers the safety filter ``cbf_qp`` (``jppd_cbf.cbf_qp.CbfQpFilter``; parameters in
``jppd_cbf.params``). osqp is imported only when the filter is built.
"""

from __future__ import annotations

from jppd_cbf.params import CbfQpParams
from jppd_core.hookspecs import ComponentInfo, hookimpl


def _cbf_qp(params, context):
    from jppd_cbf.cbf_qp import CbfQpFilter

    return CbfQpFilter.from_params(params, context)


@hookimpl
def jppd_register_safety_filters() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "cbf_qp", "safety_filter", _cbf_qp,
            "CBF-QP (OSQP): closest command keeping every barrier; releases with slack or brakes, counted.",
            CbfQpParams,
        )
    ]
