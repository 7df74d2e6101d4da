"""What the owner of a mission serves: the simulator, or the bridge in front of a real robot.

The step services (services/runtime/step_service.py) fetch the mission set-up and answer steps; the owner
makes the set-up and drives the steps, so it is not one of them. It shares this instead:

- the set-up, as queryables (``mission_config``, ``map``): every service asks for it on start;
- the robot's sensors of each step, published in the order the stages wake on them (scan first:
  perception's only input, it carries the pose; then pose, then clock);
- the end of the mission on ``sim_status`` (with history: a late joiner sees it too).

Its own loop stays with the owner: the simulator steps the world in lockstep and resends a step
that got no answer; the bridge turns each LaserScan of the robot into a step.
"""

from __future__ import annotations

from common import messages as m
from common.grid import GridMap
from common.mission.config import MissionConfig
from services.runtime import Node
from services.runtime.service_base import map_msg


class MissionHost:
    """The mission's queryables and the owner's publishers (declared in that order)."""

    def __init__(self, node: Node, mission_id: str, resolved: MissionConfig, grid: GridMap) -> None:
        keys = node.keys
        self.mission_id = mission_id
        cfg_msg = m.MissionConfigMsg(mission_id=mission_id, config_json=resolved.to_json())
        the_map = map_msg(grid)
        node.queryable(keys.mission_config, lambda: cfg_msg)
        node.queryable(keys.map, lambda: the_map)
        self.pub_clock = node.publisher(keys.clock, msg_type=m.Clock)
        self.pub_pose = node.publisher(keys.pose, msg_type=m.Pose)
        self.pub_scan = node.publisher(keys.scan, msg_type=m.Scan)
        self.pub_end = node.publisher(keys.sim_status, msg_type=m.MissionStatus, history=1)

    def publish_step(self, scan: m.Scan, pose: m.Pose, clock: m.Clock) -> None:
        """One step's sensors: the scan first (perception's only input: it carries the pose)."""
        self.pub_scan.put(scan)
        self.pub_pose.put(pose)
        self.pub_clock.put(clock)

    def publish_end(self, *, stamp_s: float, step: int, end_reason: str, monitored_ratio: float) -> None:
        """The mission ended: every service stops on this."""
        self.pub_end.put(m.MissionStatus(
            stamp_s=stamp_s, step=step, state=end_reason, monitored_ratio=monitored_ratio,
            detail=f"mission {self.mission_id} ended",
        ))
