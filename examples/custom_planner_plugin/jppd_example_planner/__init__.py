"""An example third-party jppd plugin: the ``cautious_straight`` planner."""
