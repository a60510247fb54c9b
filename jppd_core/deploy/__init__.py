"""The deployment runtime (issue 23): ``jppd deploy``, ``jppd sim-serve``, ``jppd replay``.

    config.py     the deploy file (a scenario plus topics, frames, transport, log) and its checks
    messages.py   the messages on the wire as plain dataclasses (ROS 2 layouts), the observation
                  a cycle is given built from them, the command turned into a body-frame Twist
    robot_sim.py  the robot side played by the pymunk world (in process, or ``jppd sim-serve``)
    runtime.py    the deadline-keeping loop around ``jppd_core.cycle.ControlCycle``
    mcap_log.py   every cycle to MCAP with ROS 2 schemas (extra ``jppd[mcap]``)
    replay.py     ``jppd replay LOG.mcap``: a log's inputs through a fresh stack
    dds.py        ROS 2 on the wire over Cyclone DDS (extra ``jppd[ros2]``)

The core stays importable without any of the extras: only ``mcap_log``, ``replay`` and ``dds``
import them, when used.
"""
