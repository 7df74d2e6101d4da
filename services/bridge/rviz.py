"""The bridge's way back to ROS: the planner's path and goal and perception's dynamic areas for RViz."""

from __future__ import annotations

import threading

from common import messages as m
from common.geometry import Pose2D
from common.ros_cdr import CdrError, RosTypes
from services.bridge.config import BridgeConfig
from services.runtime import Node


class RvizPublisher:
    """The planner's path and goal and perception's dynamic areas, back to ROS for RViz (CDR)."""

    def __init__(self, node: Node, cfg: BridgeConfig, rt: RosTypes, done: threading.Event) -> None:
        keys = node.keys
        self.cfg, self.rt, self.done = cfg, rt, done
        self.inputs = (node.latest(keys.path, m.Path), node.latest(keys.goal, m.Goal),
                       node.latest(keys.dynamic_areas, m.DynamicAreas))
        session = node.session
        self.pubs = tuple(session.declare_publisher(cfg.key(t))
                          for t in (cfg.path_topic, cfg.goal_topic, cfg.areas_topic))
        self.log = node.log
        self.sent = [0, 0, 0]

    def encode(self, msg: m.Message) -> bytes | None:
        cfg, rt = self.cfg, self.rt
        if isinstance(msg, m.Path):
            return rt.encode_path(msg.points_xy, msg.stamp_s, frame_id=cfg.map_frame)
        if isinstance(msg, m.Goal):
            if not msg.has_goal:
                return None
            return rt.encode_pose_stamped(Pose2D(msg.x_m, msg.y_m, 0.0), msg.stamp_s, frame_id=cfg.map_frame)
        return rt.encode_area_markers(list(msg.polygons), msg.dense, msg.stamp_s, frame_id=cfg.map_frame)

    def loop(self) -> None:
        while not self.done.is_set():
            busy = False
            for i, (rx, pub) in enumerate(zip(self.inputs, self.pubs, strict=True)):
                msg = rx.take(timeout_s=0.0)
                if msg is None:
                    continue
                busy = True
                try:
                    data = self.encode(msg)
                except CdrError as exc:
                    self.log(f"cannot publish {type(msg).__name__} to ROS: {exc}")
                    continue
                if data is not None:
                    pub.put(data)
                    self.sent[i] += 1
            if not busy:
                self.done.wait(0.02)  # the viz rate limit (50 Hz at most), not a synchronisation

    def close(self) -> None:
        for pub in self.pubs:
            pub.undeclare()
