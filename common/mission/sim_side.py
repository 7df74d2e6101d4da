"""The simulator's side of a mission: truth, the lockstep clock, end conditions and metrics.

Used by the in-process runner and by `services/simulator`. Step k: `sense()` gives the pose,
scan and clock of step k; the planning side answers with the command of step k; `advance()`
applies it, checks the end conditions (collision, time limit, the planner's status) and
accumulates the metrics of Sec. 8.1.4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common import messages as m
from common.mission.convert import pose_msg, scan_msg
from common.mission.setup import MissionSetup
from common.sim.world import Simulator

END_REASONS = ("complete", "collision", "timeout", "stuck", "stopped")


@dataclass(frozen=True, eq=False)
class Sensed:
    clock: m.Clock
    pose: m.Pose
    scan: m.Scan


@dataclass
class TruthMetrics:
    path_length_m: float = 0.0
    clearances_m: list[float] = field(default_factory=list)  # robot footprint to nearest person, per step
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)  # (t, x, y, yaw)


class SimulationSide:
    def __init__(self, setup: MissionSetup) -> None:
        cfg = setup.cfg
        self.setup = setup
        self.sim = Simulator(
            setup.scenario.grid,
            robot=cfg.robot,
            start=setup.start,
            people_regions=setup.scenario.people_regions,
            n_people=setup.n_people,
            speed=cfg.obstacle_speed,
            seed=cfg.seed,
        )
        self.metrics = TruthMetrics()
        self.end_reason: str | None = None
        self.collision_with: str | None = None
        self.last_status: m.MissionStatus | None = None
        self._record()

    @property
    def step(self) -> int:
        return self.sim.step_index

    def sense(self) -> Sensed:
        k, t = self.sim.step_index, self.sim.time_s
        return Sensed(
            clock=m.Clock(step=k, time_s=t),
            pose=pose_msg(self.sim.robot_pose, self.sim.robot_velocity, stamp_s=t, step=k),
            scan=scan_msg(self.sim.scan(), step=k),
        )

    def advance(self, cmd: m.CmdVel, status: m.MissionStatus) -> str | None:
        """Apply the command of this step; return the end reason once the mission is over."""
        self.last_status = status
        if status.state != "running":
            self.end_reason = status.state
            return self.end_reason
        before = self.sim.robot_pose
        self.sim.step(cmd.v_mps, cmd.w_rps)
        after = self.sim.robot_pose
        self.metrics.path_length_m += math.hypot(after.x_m - before.x_m, after.y_m - before.y_m)
        self._record()
        hit = self.sim.collision()
        if hit is not None:
            self.collision_with = hit
            self.end_reason = "collision"
        elif self.sim.time_s >= self.setup.cfg.max_time_s - 1e-9:
            self.end_reason = "timeout"
        return self.end_reason

    def _record(self) -> None:
        p = self.sim.robot_pose
        self.metrics.trajectory.append((self.sim.time_s, p.x_m, p.y_m, p.yaw_rad))
        clearance = self.sim.person_clearance_m()
        if math.isfinite(clearance):
            self.metrics.clearances_m.append(clearance)

    def trajectory_array(self) -> np.ndarray:
        return np.asarray(self.metrics.trajectory, dtype=np.float64).reshape(-1, 4)
