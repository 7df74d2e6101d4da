"""CBDB: crowd-based dynamic blockages (paper Sec. 8.4.1, Fig. 27; the layer of ref. [21]) as a strategy.

Blockages: the union of discs of radius ``r_block_m`` around every visible person, split into
8-connected clusters; each cluster c holds n_c people. Two FMM paths from the robot to the goal are
computed on the static map + visible obstacles (eq. (6) with no dynamic area):

- around: every blockage at zero speed;
- through: every blockage at ``through_speed_factor`` x the speed (the wavefront may cross them).

Cells within ``r_block_m`` of the robot are never a blockage (the robot can leave its own
neighbourhood; the people there are still eq. (6) obstacle discs). Each path is scored as
length / v_max with every metre inside cluster c multiplied by (1 + ``crowd_cost_per_person`` x n_c)
(the crowd density it crosses); the cheaper path wins (ties: around), and its velocity map is what
``velocity_map`` returns, so that the stage's FMM descent follows it: around whenever it exists and
is not much longer, through when no way around exists.

The goal comes from MADA's high-level planner (Sec. 7.1). ``velocity_map`` runs before ``goal`` in
the planner stage, so the choice uses the goal of the previous cycle (none yet: the through map,
which keeps every goal reachable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from common import state_codec as sc
from common.cells import EIGHT_CONNECTED
from common.errors import ConfigError, PlanningError
from common.planning.fmm import FrontCache, plan_path
from common.planning.goals import GoalDecision
from common.planning.strategies import STRATEGIES, MadaStrategy, StrategyConfig
from common.planning.velocity_map import _disc_cells, velocity_map

if TYPE_CHECKING:
    from common.offline.plan import OfflinePlan
    from common.planning.strategies import WorldView
    from common.robot import RobotConfig

__all__ = ["CbdbChoice", "CbdbConfig", "CbdbStrategy", "blockages"]


@dataclass(frozen=True)
class CbdbConfig:
    r_block_m: float = 1.5  # blockage disc radius around each visible person, metres
    through_speed_factor: float = 0.3  # speed factor inside blockages on the "through" map, fraction
    crowd_cost_per_person: float = 1.0  # extra cost per person of the cluster, per metre crossed
    window_margin_m: float = 5.0  # FMM window margin of the candidate paths (fmm_path), metres

    def __post_init__(self) -> None:
        for name in ("r_block_m", "window_margin_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"cbdb.{name} must be a positive number, got {v!r}")
        v = self.through_speed_factor
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 < v <= 1):
            raise ConfigError(f"cbdb.through_speed_factor must be in (0, 1], got {v!r}")
        v = self.crowd_cost_per_person
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"cbdb.crowd_cost_per_person must be a number >= 0, got {v!r}")


def blockages(grid, people_xy: np.ndarray, r_block_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(labels int32 [H, W] (0 = none, 1..C clusters), n_people int [C + 1] (index 0 unused))."""
    h, w = grid.shape
    people = np.asarray(people_xy, dtype=np.float64).reshape(-1, 2)
    mask = np.zeros((h, w), dtype=bool)
    if people.shape[0] == 0:
        return np.zeros((h, w), dtype=np.int32), np.zeros(1, dtype=np.int64)
    rows, cols = _disc_cells(grid, people, np.full(people.shape[0], float(r_block_m)))
    mask[rows, cols] = True
    labels, n = ndimage.label(mask, structure=EIGHT_CONNECTED)
    rc = grid.cells_from_points(people)
    ok = grid.contains_cells(rc)
    lab = labels[rc[ok, 0], rc[ok, 1]]
    counts = np.bincount(lab[lab > 0], minlength=n + 1).astype(np.int64)
    return labels.astype(np.int32), counts


@dataclass(frozen=True, eq=False)
class CbdbChoice:
    variant: str  # "around" | "through" | "none" (no blockage) | "unknown" (no goal yet)
    speed: np.ndarray  # the chosen velocity map
    cost_around: float  # weighted path cost / v_max, seconds (inf: no path)
    cost_through: float


@STRATEGIES.register("cbdb")  # Sec. 8.4.1
class CbdbStrategy(MadaStrategy):
    """CBDB (Sec. 8.4.1): blockages around people, the path through or around them by cost."""

    name = "cbdb"

    def __init__(
        self, plan: OfflinePlan, *, robot: RobotConfig, cfg: StrategyConfig, cbdb: CbdbConfig | None = None
    ) -> None:
        super().__init__(plan, robot=robot, cfg=cfg)
        self._cb = cbdb or CbdbConfig()
        self._v_max = float(robot.v_max_mps)
        self._last_goal_xy: tuple[float, float] | None = None
        self.last_choice: CbdbChoice | None = None
        self._fronts = FrontCache()  # the FMM front of the last candidate path (the stage keeps its own)

    def state(self) -> dict:
        """The high-level state, the last goal and the candidate paths' front (``last_choice``, the
        last map chosen, is for figures and is not kept)."""
        goal = self._last_goal_xy
        return super().state() | {"last_goal_xy": None if goal is None else [float(goal[0]), float(goal[1])],
                                  "fronts": self._fronts.state()}

    def restore(self, state: dict) -> None:
        super().restore(state)
        goal = sc.sequence(state, "last_goal_xy", "strategy", opt=True)
        if goal is not None and not (len(goal) == 2 and all(type(v) in (int, float) for v in goal)):
            raise sc.StateError("strategy.last_goal_xy: expected [x, y] or nil")
        self._fronts.restore(sc.mapping(state, "fronts", "strategy"), "strategy.fronts")
        self._last_goal_xy = None if goal is None else (float(goal[0]), float(goal[1]))
        self.last_choice = None

    def _cost(self, path: np.ndarray, labels: np.ndarray, counts: np.ndarray) -> float:
        if path.shape[0] < 2:
            return 0.0
        seg = np.hypot(*np.diff(path, axis=0).T)
        mid = 0.5 * (path[1:] + path[:-1])
        rc = self._plan.grid.cells_from_points(mid)
        ok = self._plan.grid.contains_cells(rc)
        lab = np.zeros(seg.shape[0], dtype=np.int64)
        lab[ok] = labels[rc[ok, 0], rc[ok, 1]]
        weight = 1.0 + self._cb.crowd_cost_per_person * counts[lab] * (lab > 0)
        return float(np.sum(seg * weight)) / self._v_max

    def _path(self, F, goal_xy, start_xy) -> np.ndarray | None:
        try:
            pp = plan_path(F, grid=self._plan.grid, goal_xy=np.asarray(goal_xy), start_xy=start_xy,
                           window_margin_m=self._cb.window_margin_m, fronts=self._fronts)
        except PlanningError:
            return None
        return np.asarray(pp.points_xy)

    def _crosses(self, path: np.ndarray, inside: np.ndarray) -> bool:
        rc = self._plan.grid.cells_from_points(path)
        ok = self._plan.grid.contains_cells(rc)
        return bool(inside[rc[ok, 0], rc[ok, 1]].any())

    def choose(self, view: WorldView, goal_xy: tuple[float, float] | None) -> CbdbChoice:
        """The around / through decision for ``goal_xy`` (None: the through map, undecided)."""
        base = velocity_map(self._plan, areas=(), obstacles_xy=view.obstacles_xy,
                            obstacle_radii_m=view.obstacle_radii_m, cfg=self._vm_cfg,
                            speeds=self._speeds)
        labels, counts = blockages(self._plan.grid, view.obstacles_xy, self._cb.r_block_m)
        start = np.asarray(view.robot.xy, dtype=np.float64)
        r, c = _disc_cells(self._plan.grid, start.reshape(1, 2), np.array([self._cb.r_block_m]))
        labels[r, c] = 0  # the robot can always leave its own neighbourhood (people there stay eq. (6) discs)
        inside = labels > 0
        if not inside.any():
            return CbdbChoice("none", base, math.nan, math.nan)
        through = np.where(inside, base * self._cb.through_speed_factor, base)
        if goal_xy is None:
            return CbdbChoice("unknown", through, math.nan, math.nan)
        around = np.where(inside, 0.0, base)
        p_through = self._path(through, goal_xy, start)
        c_through = math.inf if p_through is None else self._cost(p_through, labels, counts)
        if p_through is not None and not self._crosses(p_through, inside):
            return CbdbChoice("around", around, c_through, c_through)  # the best path avoids them anyway
        p_around = self._path(around, goal_xy, start)
        c_around = math.inf if p_around is None else self._cost(p_around, labels, counts)
        if math.isfinite(c_around) and c_around <= c_through:
            return CbdbChoice("around", around, c_around, c_through)
        return CbdbChoice("through", through, c_around, c_through)

    def velocity_map(self, view: WorldView) -> np.ndarray:
        choice = self.choose(view, self._last_goal_xy)
        self.last_choice = choice
        return choice.speed

    def goal(self, view: WorldView, speed: np.ndarray, *, force: bool) -> GoalDecision:
        decision = super().goal(view, speed, force=force)
        self._last_goal_xy = decision.goal_xy
        return decision
