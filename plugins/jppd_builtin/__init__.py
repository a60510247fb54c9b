"""jppd_builtin: the built-in components, registered through the ``builtin`` entry point.

They register exactly like a third-party plugin would (``jppd_builtin.plugin``); the core never
imports this package. One module per component:

| kind | name | class | module |
|---|---|---|---|
| tracker | ``ground_truth`` | ``GroundTruthTracker`` | ``ground_truth`` |
| predictor | ``constant_velocity`` | ``ConstantVelocityPredictor`` | ``constant_velocity`` |
| planner | ``straight`` | ``StraightPlanner`` | ``straight`` |
| planner | ``orca`` | ``OrcaPlanner`` | ``orca_planner`` |
| guidance | ``none`` | ``NoGuidance`` | ``no_guidance`` |
| safety_filter | ``passthrough`` | ``PassthroughFilter`` | ``passthrough`` |
"""
