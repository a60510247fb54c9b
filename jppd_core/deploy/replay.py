"""``jppd replay LOG.mcap``: a deployment log's inputs through a fresh stack, commands compared.

The log's ``jppd_deploy`` metadata gives the scenario (its text as deployed), the overrides and
the seed; the stack is rebuilt and reset as the runtime did, and each logged cycle is fed in file
order: the warm-up cycles to the tracker, every cycle on which the runtime started a step to
``ControlCycle.step`` with the logged scan (when new), odometry, localization pose and goal. The
replayed step's command, turned into the body-frame Twist as the runtime does, is compared with the
logged ``/cmd_vel`` of the cycles whose command came from their step (``source == "cycle"``);
cycles where the runtime sent a deadline fallback or braked on missing input are listed apart
(their steps still run, so later cycles stay comparable). A truncated or malformed file is
replayed as far as it is complete and reported with the byte offset where it stops.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core import errors
from jppd_core.deploy import ros2types as R
from jppd_core.deploy.messages import SensorFrame, body_twist


def replay(path: str, tolerance: float = 1e-9) -> dict[str, Any]:
    from jppd_core.deploy.cli import build
    from jppd_core.deploy.config import load_deploy
    from jppd_core.deploy.mcap_log import read_log

    if not Path(path).is_file():
        raise errors.UserError(f"{path}: no such file; expected an .mcap written by jppd deploy --log")
    meta, messages, offset, why = read_log(path)
    if not meta:
        where = f" (unreadable from byte {offset}: {why})" if offset is not None else ""
        raise errors.UserError(f"{path}: no jppd_deploy metadata record{where}; expected a log of jppd deploy --log")
    if meta.get("writer") == "jppd run":
        raise errors.UserError(f"{path}: written by jppd run --mcap (simulated cycles, warm-up not logged); expected a "
                               f"log of jppd deploy --log to replay")
    topics = json.loads(meta["topics"])
    with tempfile.TemporaryDirectory() as tmp:
        scen = Path(tmp) / Path(meta["scenario_path"]).name
        scen.write_text(meta["scenario_text"])
        cfg = Path(tmp) / "deploy.yaml"
        goal = json.loads(meta.get("goal", "null"))
        cfg.write_text(json.dumps({"scenario": scen.name, "set": json.loads(meta["overrides"]),
                                   "seed": int(meta["seed"]), "goal": list(goal) if goal else None,
                                   "frames": json.loads(meta["frames"]),
                                   "topics": {k: {"name": v} for k, v in topics.items()}}))
        dc = load_deploy(str(cfg))
        _, cycle, builder = build(dc)
    ep = dc.scenario.episode
    cycle.reset(dc.seed)
    builder.reset()
    if dc.goal is not None:
        from jppd_core.deploy.messages import PoseMsg

        builder.goal = PoseMsg.of(0.0, dc.frames.map, dc.goal[0], dc.goal[1], 0.0)
    role = {v: k for k, v in topics.items()}
    inputs: dict[str, Any] = {}
    logged_twist = None
    diffs: list[float] = []
    differ: list[int] = []
    fallbacks: list[tuple[int, str]] = []
    steps = 0
    for topic, typename, msg in messages:
        r = role.get(topic)
        if r == "scan":
            inputs["scan"] = R.scan_from(msg)
        elif r == "odom":
            inputs["odom"] = R.odom_from(msg)
        elif r == "pose":
            inputs["pose"] = R.pose_from(msg)
        elif r == "goal":
            inputs["goal"] = R.pose_from(msg)
        elif r == "cmd_vel":
            logged_twist = R.twist_from(msg)
        elif topic == "/jppd/cycle":
            rec = msg
            frame = SensorFrame(inputs.pop("scan", None) if rec["new_scan"] else None, inputs.get("odom"),
                                inputs.get("pose"), inputs.get("goal"))
            inputs.pop("scan", None)
            new_scan = builder.update(frame)
            t = rec["stamp"]
            if rec["source"] == "warm_up":
                if new_scan is not None:
                    pos, heading = builder.localization()
                    cycle.warm_up(builder.build(t, new_scan, pos, heading))
                continue
            if rec["source"] != "cycle":
                fallbacks.append((rec["heartbeat"], rec["source"]))
            if not rec["started"]:
                continue
            pos, heading = builder.localization()
            pose = cycle.check_pose(pos, heading, builder.odometry_pose())
            obs = builder.build(t, new_scan, pose.position, pose.heading)
            result = cycle.step(obs, pose)
            steps += 1
            if rec["source"] == "cycle" and logged_twist is not None:
                twist = body_twist(result.command, obs.frame, pose.heading)
                d = float(np.max(np.abs(twist.as_array() - logged_twist.as_array())))
                diffs.append(d)
                if not d <= tolerance:
                    differ.append(rec["heartbeat"])
    notes = []
    if offset is not None:
        notes.append(f"{path}: truncated or malformed at byte {offset} ({why}); replayed the {steps} complete steps "
                     f"before it")
    if fallbacks:
        kinds: dict[str, int] = {}
        for _, k in fallbacks:
            kinds[k] = kinds.get(k, 0) + 1
        notes.append(f"{path}: {len(fallbacks)} cycles sent a runtime fallback, not compared: {kinds}")
    return {"log": str(path), "steps": steps, "compared": len(diffs), "differ": len(differ),
            "first_differ": differ[0] if differ else None, "differ_heartbeats": differ[:50],
            "max_abs_diff": max(diffs) if diffs else 0.0, "tolerance": tolerance,
            "truncated_at": offset, "notes": notes, "period": ep.control_period}
