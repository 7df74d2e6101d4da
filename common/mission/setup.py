"""Everything a mission needs before its first step: scenario, offline plan, monitoring target.

Each process of the distributed stack builds the same `MissionSetup` from the same
`MissionConfig` (deterministically), so no large arrays need to travel at start-up.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from common.errors import ConfigError
from common.geometry import Pose2D
from common.grid import GridMap
from common.maps.scenario import Scenario, load_scenario
from common.mission.config import MissionConfig
from common.mission.perception_stage import PerceptionConfig
from common.offline.plan import OfflineConfig, OfflinePlan, build_offline_plan, monitor_target


@dataclass(frozen=True, eq=False)
class MissionSetup:
    cfg: MissionConfig
    scenario: Scenario
    start: Pose2D  # robot start pose
    n_people: int  # number of simulated people
    visibility_range_m: float  # r_v in force
    plan: OfflinePlan  # Sec. 6
    target: np.ndarray  # bool [H, W]: free cells connected to the start (monitoring target)
    offline_s: float  # wall time of the offline planner

    @property
    def target_count(self) -> int:
        return int(self.target.sum())

    def perception_config(self) -> PerceptionConfig:
        cfg = self.cfg  # its areas carry O_th, the memory mode, the margin and the projection already
        return PerceptionConfig(visibility_range_m=self.visibility_range_m, detection=cfg.detection,
                                tracking=cfg.tracking, areas=cfg.areas)


def resolve_config(cfg: MissionConfig) -> tuple[MissionConfig, Scenario]:
    """Load the scenario and fill in what the config left to it (start, people, r_v).

    The resolved config is what the simulator publishes to the other services, which then
    build the same setup from it and the map message alone (`setup_from_grid`).
    """
    start = Pose2D(*cfg.start) if cfg.start is not None else None
    scenario = load_scenario(cfg.map, start=start)
    resolved = dataclasses.replace(
        cfg,
        obstacles=cfg.obstacles if cfg.obstacles is not None else int(scenario.obstacle_presets["non_dense"]),
        visibility_range_m=(
            cfg.visibility_range_m
            if cfg.visibility_range_m is not None
            else float(scenario.visibility_range_m)
        ),
        start=(scenario.start.x_m, scenario.start.y_m, scenario.start.yaw_rad),
    )
    return resolved, scenario


def setup_from_grid(cfg: MissionConfig, grid: GridMap, *, scenario: Scenario | None = None) -> MissionSetup:
    """The mission setup from a resolved config and the static map (no files read)."""
    if cfg.start is None or cfg.obstacles is None or cfg.visibility_range_m is None:
        raise ConfigError("setup_from_grid needs a resolved config (start, obstacles, visibility range)")
    start = Pose2D(*cfg.start)
    if scenario is None:
        scenario = Scenario(
            name=grid.name,
            grid=grid,
            start=start,
            people_regions=(),
            visibility_range_m=cfg.visibility_range_m,
            obstacle_presets={"non_dense": cfg.obstacles},
        )
    t0 = time.perf_counter()
    plan = build_offline_plan(grid, robot=cfg.robot, cfg=OfflineConfig())
    offline_s = time.perf_counter() - t0
    cell = grid.cells_from_points(start.xy.reshape(1, 2))
    if not (grid.contains_cells(cell)[0] and plan.cspace_free[cell[0, 0], cell[0, 1]]):
        raise ConfigError(f"the start ({start.x_m:.2f}, {start.y_m:.2f}) is not a place where the robot fits")
    return MissionSetup(
        cfg=cfg,
        scenario=scenario,
        start=start,
        n_people=int(cfg.obstacles),
        visibility_range_m=float(cfg.visibility_range_m),
        plan=plan,
        target=monitor_target(grid, start.xy),
        offline_s=offline_s,
    )


def prepare_mission(cfg: MissionConfig) -> MissionSetup:
    resolved, scenario = resolve_config(cfg)
    return setup_from_grid(resolved, scenario.grid, scenario=scenario)
