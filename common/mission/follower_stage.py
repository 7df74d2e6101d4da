"""The follower stage (Sec. 7.2.3): pose + path + obstacle returns -> velocity command."""

from __future__ import annotations

import numpy as np

from common import messages as m
from common.follower.base import make_follower
from common.mission.convert import pose_of
from common.offline.plan import OfflinePlan
from common.robot import RobotConfig


class FollowerStage:
    def __init__(self, plan: OfflinePlan, *, robot: RobotConfig, follower: str, dt_s: float) -> None:
        self._follower = make_follower(follower, plan=plan, robot=robot)
        self._dt_s = dt_s
        self._path_xy = np.zeros((0, 2))

    def stop(self, pose_in: m.Pose) -> m.CmdVel:
        """Zero velocity (watchdog: the path or the pose is too old to follow)."""
        self._follower.reset()
        return m.CmdVel(stamp_s=pose_in.stamp_s, step=pose_in.step, v_mps=0.0, w_rps=0.0)

    def update(self, pose_in: m.Pose, path_in: m.Path, obstacles: m.Obstacles) -> m.CmdVel:
        # a new path (its content, not only the replanned flag: in real-time mode the message that
        # carried the flag may have been superseded) restarts the follower's progress along it
        if path_in.replanned or not np.array_equal(path_in.points_xy, self._path_xy):
            self._follower.reset()
            self._path_xy = path_in.points_xy
        v, w = self._follower.command(
            pose=pose_of(pose_in),
            velocity=(pose_in.v_mps, pose_in.w_rps),
            path_xy=self._path_xy,
            obstacle_points_xy=obstacles.points_xy,
            dt_s=self._dt_s,
        )
        return m.CmdVel(stamp_s=pose_in.stamp_s, step=pose_in.step, v_mps=float(v), w_rps=float(w))
