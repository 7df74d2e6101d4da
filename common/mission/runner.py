"""The in-process mission runner: the whole method in one process, no Zenoh.

Per control step k (the same order as the distributed lockstep stack):
simulator -> (scan_k carrying its pose, pose_k) -> perception (scan_k)
-> (points_k, obstacles_k, areas_k, observed_k) -> planner (pose_k, obstacles_k, areas_k, observed_k)
-> (goal_k, path_k, status_k) -> follower (pose_k, path_k, points_k, obstacles_k) -> cmd_k -> simulator step.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common import messages as m
from common.mission.config import MissionConfig
from common.mission.follower_stage import FollowerStage
from common.mission.perception_stage import PerceptionOutput, PerceptionStage
from common.mission.planner_stage import PlannerOutput, PlannerStage
from common.mission.setup import MissionSetup, prepare_mission
from common.mission.sim_side import Sensed, SimulationSide
from common.mission.summary import build_summary


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One control step, for observers (logging, plotting): truth and what the robot knew."""

    sensed: Sensed
    perception: PerceptionOutput
    planner: PlannerOutput
    cmd: m.CmdVel
    people: np.ndarray  # truth [N, 5] (x, y, yaw, length, width): for visualisation only
    perception_ms: float
    planner_ms: float
    remaining: np.ndarray  # bool [H, W]: target cells the planner has neither seen nor discarded


class MissionObserver(Protocol):
    def on_setup(self, setup: MissionSetup, mission_id: str) -> None: ...

    def on_step(self, record: StepRecord) -> None: ...

    def on_end(self, summary: dict, side: SimulationSide) -> None: ...


@dataclass(frozen=True, eq=False)
class MissionResult:
    summary: dict
    trajectory: np.ndarray  # [T, 4] (t, x, y, yaw) of the robot, truth
    setup: MissionSetup
    side: SimulationSide
    planner: PlannerStage
    perception: PerceptionStage


def run_mission(
    cfg: MissionConfig,
    *,
    observers: tuple[MissionObserver, ...] = (),
    mission_id: str | None = None,
    setup: MissionSetup | None = None,
) -> MissionResult:
    mission_id = mission_id or uuid.uuid4().hex[:12]
    wall0 = time.perf_counter()
    setup = setup or prepare_mission(cfg)
    for obs in observers:
        obs.on_setup(setup, mission_id)

    side = SimulationSide(setup)
    perception = PerceptionStage(setup.plan, setup.target, setup.perception_config())
    planner = PlannerStage(setup.plan, setup.target, cfg, visibility_range_m=setup.visibility_range_m)
    follower = FollowerStage.for_mission(setup.plan, cfg)
    planning_ms: list[float] = []

    while side.end_reason is None:
        sensed = side.sense()
        t0 = time.perf_counter()
        per = perception.update(sensed.scan)
        t1 = time.perf_counter()
        pl = planner.update(sensed.pose, per.obstacles, per.areas, per.observed)
        t2 = time.perf_counter()
        cmd = follower.update(sensed.pose, pl.path, per.points, per.obstacles)
        if pl.path.replanned:
            planning_ms.append(pl.path.planning_ms)
        if observers:
            record = StepRecord(
                sensed,
                per,
                pl,
                cmd,
                side.sim.people(),
                (t1 - t0) * 1e3,
                (t2 - t1) * 1e3,
                planner.observed.remaining,
            )
            for obs in observers:
                obs.on_step(record)
        side.advance(cmd, pl.status)

    summary = build_summary(
        side,
        planning_ms=planning_ms,
        wall_time_s=time.perf_counter() - wall0,
        strategy=planner.strategy_name,
        mission_id=mission_id,
    )
    for obs in observers:
        obs.on_end(summary, side)
    return MissionResult(summary, side.trajectory_array(), setup, side, planner, perception)
