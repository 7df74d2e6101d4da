"""Planning strategies behind one interface and one registry (Sec. 8.1.3, 8.3).

A strategy turns what the robot knows (`WorldView`) into a velocity map F (the speed of the
FMM wavefront, 0 = impassable) and a goal. The low-level path is then always the FMM gradient
descent on that F (Sec. 7.2.2), and the follower is chosen separately.

- ``mada``: dynamic areas in the velocity map of eq. (6) + the high-level planner (Sec. 7).
- ``greedy``: the closest frontier by FMM travel time, no dynamic areas (``baselines``).
- ``madp``: MADA with whole partitions as dynamic areas (``baselines``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from common import state_codec as sc
from common.defaults import O_TH, SAFETY_FACTOR
from common.errors import ConfigError
from common.geometry import Pose2D
from common.offline.plan import OfflinePlan
from common.planning.goals import GoalDecision, HighLevelConfig
from common.planning.high_level import HighLevelPlanner
from common.planning.velocity_map import StaticSpeeds, VelocityMapConfig, velocity_map
from common.registry import Registry
from common.robot import RobotConfig


@dataclass(frozen=True, eq=False)
class WorldView:
    """Everything the planner knows at one step: only what a real robot would know."""

    stamp_s: float  # time of the pose / scan, seconds
    step: int  # control step index
    robot: Pose2D  # robot pose (localisation)
    areas: tuple  # AreaView per dynamic area (common.mission.convert)
    obstacles_xy: np.ndarray  # (K, 2) visible dynamic obstacles x_do
    obstacle_radii_m: np.ndarray  # (K,)
    remaining: np.ndarray  # bool [H, W] target cells neither observed nor discarded


@dataclass(frozen=True)
class StrategyConfig:
    visibility_range_m: float = 30.0  # r_v, metres (a mission sets its own)
    safety_factor: float = SAFETY_FACTOR  # safety distance in robot radii (Sec. 8.2.3)
    o_th: float = O_TH  # occupancy threshold O_th as a fraction (MADP partition density), dimensionless
    madp_min_share: float = 0.25  # MADP: a partition with this share of an area's cells is dynamic, fraction
    # Sec. 7.1's parameters; its r_v and v_max are this config's visibility_range_m and the robot's
    high_level: HighLevelConfig = field(default_factory=HighLevelConfig)

    def __post_init__(self) -> None:
        for name in ("o_th", "madp_min_share"):
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= 1
            if not ok:
                raise ConfigError(f"strategy.{name} must be a fraction in [0, 1], got {v!r}")


class Strategy(Protocol):
    name: str

    def velocity_map(self, view: WorldView) -> np.ndarray: ...

    def goal(self, view: WorldView, speed: np.ndarray, *, force: bool) -> GoalDecision: ...

    def goal_due(self, *, robot_xy, remaining: np.ndarray, now_s: float) -> bool:
        """True when `goal` should run now rather than at the next steady replanning period."""
        ...

    def state(self) -> dict:
        """What the strategy remembers between steps, as plain data (``v``, ``name``, its own keys)."""
        ...

    def restore(self, state: dict) -> None:
        """Back to a `state` of a strategy built alike; a `StateError` for one it cannot read."""
        ...


class MadaStrategy:
    """MADA: eq. (6) with the dynamic areas, and the high-level planner of Sec. 7.1."""

    name = "mada"

    def __init__(self, plan: OfflinePlan, *, robot: RobotConfig, cfg: StrategyConfig) -> None:
        self._plan = plan
        self._vm_cfg = VelocityMapConfig(safety_factor=cfg.safety_factor, robot_radius_m=robot.radius_m)
        self._speeds = StaticSpeeds(plan)  # eq. (6)'s static parts, computed once
        self._vm_memo: tuple | None = None  # (inputs key, the last velocity map)
        high = dataclasses.replace(cfg.high_level, visibility_range_m=cfg.visibility_range_m,
                                   v_max_mps=robot.v_max_mps)
        self._high = HighLevelPlanner(plan, high)

    # -- snapshots (services/runtime/checkpoint.py): subclasses add their own keys ---------------------
    def state(self) -> dict:
        """The high-level planner's state (the last velocity map, a pure cache, is not kept)."""
        return {"v": STATE_VERSION, "name": self.name, "high": self._high.state()}

    def restore(self, state: dict) -> None:
        """Back to a `state` of a strategy of the same name built with the same plan and config."""
        check_strategy_state(state, self.name)
        self._high.restore(sc.mapping(state, "high", "strategy"), "strategy.high")
        self._vm_memo = None

    def velocity_map(self, view: WorldView) -> np.ndarray:
        # eq. (6) is a function of the areas and the obstacles only: while they are the same (nobody
        # in sight moved), the last map is returned again (as a fresh copy)
        key = _velocity_inputs_key(view)
        memo = self._vm_memo
        if memo is not None and memo[0] == key:
            return memo[1].copy()
        speed = velocity_map(
            self._plan,
            areas=view.areas,
            obstacles_xy=view.obstacles_xy,
            obstacle_radii_m=view.obstacle_radii_m,
            cfg=self._vm_cfg,
            speeds=self._speeds,
        )
        self._vm_memo = (key, speed.copy())
        return speed

    def goal(self, view: WorldView, speed: np.ndarray, *, force: bool) -> GoalDecision:
        return self._high.plan_goal(
            robot_xy=view.robot.xy,
            remaining=view.remaining,
            speed=speed,
            now_s=view.stamp_s,
            force=force,
            occluders_xy=view.obstacles_xy,
            occluder_radii_m=view.obstacle_radii_m,
            dense_areas=tuple((a.area_id, a.cells_rc) for a in view.areas if a.dense),
        )

    def goal_due(self, *, robot_xy, remaining: np.ndarray, now_s: float) -> bool:
        return self._high.goal_due(robot_xy=robot_xy, remaining=remaining, now_s=now_s)

    @property
    def discarded_cells(self) -> dict[str, int]:
        """Cells the high-level planner discarded so far, by reason (``DISCARD_REASONS``)."""
        return dict(self._high.discarded_cells)


STATE_VERSION = 1  # of a strategy's `state`


def check_strategy_state(state: dict, name: str) -> None:
    """The version and the strategy's name of a stored strategy state (a `StateError` otherwise)."""
    sc.check_version(state, "strategy", STATE_VERSION)
    if sc.text(state, "name", "strategy") != name:
        raise sc.StateError(f"strategy: a state of {state['name']!r}, this planner runs {name!r}")


def _array_key(a) -> tuple:
    a = np.asarray(a)
    return (a.dtype.str, a.shape, a.tobytes())


def _velocity_inputs_key(view: WorldView) -> tuple:
    """Everything of ``view`` that `velocity_map` reads, exactly (bytes, dtypes and shapes)."""
    areas = tuple(
        (_array_key(a.cells_rc), int(a.n_obstacles), bool(a.dense)) for a in view.areas
    )
    return (_array_key(view.obstacles_xy), _array_key(view.obstacle_radii_m), areas)


StrategyFactory = Callable[..., Strategy]  # factory(plan, *, robot, cfg) -> Strategy
# filled by the strategy modules (``@STRATEGIES.register(name)``); importing `common.planning` imports
# them all (its __init__), so the registry is complete wherever it is read
STRATEGIES: Registry[StrategyFactory] = Registry("strategy")
STRATEGIES.register("mada")(MadaStrategy)


def make_strategy(name: str, plan: OfflinePlan, *, robot: RobotConfig, cfg: StrategyConfig) -> Strategy:
    """Build the strategy registered under ``name``; an unknown name is a ConfigError."""
    return STRATEGIES.get_factory(name)(plan, robot=robot, cfg=cfg)
