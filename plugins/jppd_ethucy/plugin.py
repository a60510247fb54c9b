"""Hook implementations of the ETH/UCY plugin (entry point ``ethucy = "jppd_ethucy.plugin"``).

Predictors: every learned row of the protocol with a shipped checkpoint (``models.MODELS``:
social_lstm, social_lstm_mean, diffusion_predictor and the six ``<row>@<regime>``) as ``ethucy_<row>`` (``@`` -> ``_``),
the closed-loop adapter of ``components.py``; ``jppd plugins`` lists them. (``constant_velocity``
is the builtin plugin's.) The CLI commands (``jppd predict-eval``, ``jppd predict-train``) come
through the ``jppd.commands`` entry-point group, and recorded replay is a participant source of the
core scenario schema (``participants.recorded``, ``jppd_core.sim.recorded``).
"""

from __future__ import annotations

from jppd_core.hookspecs import ComponentInfo, hookimpl

from .components import LEARNED_ROWS, EthucyPredictorParams, component_name


def _factory(row: str):
    def make(params, context):
        from .components import EthucyPredictor  # torch only when built

        return EthucyPredictor(context, row, params)

    return make


@hookimpl
def jppd_register_predictors() -> list[ComponentInfo]:
    return [ComponentInfo(component_name(row), "predictor", _factory(row),
                          f"ETH/UCY row {row} (trained at 0.4 s) on the tracks' resampled histories.",
                          EthucyPredictorParams)
            for row in LEARNED_ROWS]
