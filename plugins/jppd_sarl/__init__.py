"""SARL (Chen et al. 2019, "Crowd-robot interaction: crowd-aware robot navigation with
attention-based deep reinforcement learning") as a jppd planner plugin (entry point ``sarl``).

Modules: ``sarl_config`` (what a checkpoint fixes: state, reward, network), ``features`` (the
rotated joint state, static points, the action set, the one-step lookahead; numpy),
``network`` (the value network; torch), ``checkpoint``, ``policy`` (lookahead action choice),
``planner`` (the ``sarl`` planner), ``episodes`` (training episodes in the simulator),
``train_config`` / ``training`` / ``curves`` / ``train_cli`` (``jppd sarl-train``). docs/sarl.md.
"""
