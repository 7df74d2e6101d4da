"""What the high-level planner is configured with, what it decides and the goal it holds.

`HighLevelConfig` (Sec. 7.1 parameters), `GoalDecision` (one `HighLevelPlanner.plan_goal` result,
read by the planner stage and the strategies) and `_Goal` (the planner's current goal and its
eq. (5) wait: plain data, part of the planner's snapshot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.errors import ConfigError

PARTITION_ORDERS = ("tour", "branch")  # HighLevelConfig.partition_order: common.planning.tour, or eq. (2)


@dataclass(frozen=True)
class HighLevelConfig:
    # r_v, the monitoring range, metres; a strategy sets it (and v_max_mps) from the mission
    visibility_range_m: float = 30.0
    v_max_mps: float = 0.5  # robot maximum linear speed for eq. (3)-(5), m/s
    goal_tolerance_m: float = 0.3  # robot within this distance of the goal has arrived, metres
    min_group_m2: float = 0.04  # unseen groups smaller than this are wall-corner noise: discarded, m^2
    wait_scale: float = 2.0  # the factor 2 of eq. (5), dimensionless
    settle_s: float = 0.2  # eq. (5) at a goal: after this long, cells no person hides are not waited for, s
    cut_off_groups: int = 8  # groups tested per call for a pose seeing them when the tree reaches none
    relook_s: float = 10.0  # all dense areas watched, nothing open: watch them again after this, s
    partition_order: str = "tour"  # next partition: "tour" (common.planning.tour) or "branch" (eq. 2)

    def __post_init__(self) -> None:
        for name in ("visibility_range_m", "v_max_mps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"high_level.{name} must be a positive number, got {v!r}")
        for name in ("goal_tolerance_m", "wait_scale", "settle_s", "min_group_m2", "relook_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"high_level.{name} must be a non-negative number, got {v!r}")
        if self.partition_order not in PARTITION_ORDERS:
            raise ConfigError(
                f"high_level.partition_order must be one of {', '.join(PARTITION_ORDERS)}, "
                f"got {self.partition_order!r}"
            )
        for name in ("cut_off_groups",):
            g = getattr(self, name)
            if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 1:
                raise ConfigError(f"high_level.{name} must be an integer >= 1, got {g!r}")


@dataclass(frozen=True, eq=False)
class GoalDecision:
    """The result of one `HighLevelPlanner.plan_goal` call."""

    goal_xy: tuple[float, float] | None  # world metres of the goal cell centre; None without a goal
    goal_rc: tuple[int, int] | None  # goal cell (row, col), a reachable C-space cell
    partition: int | None  # p* (the goal's partition)
    branch: tuple[int, ...]  # partition ids of b*, root .. end
    branch_costs: np.ndarray | None  # float [P]: c_t + c_m of the branch ending at each partition (inf: none)
    reason: str  # "new" | "kept" | "waiting" | "none_reachable" | "complete"
    discard_mask: np.ndarray | None  # bool [H, W]: cells discarded by this call (caller applies them)
    blocked_cells: int  # remaining cells that are unreachable now
    t_wait_s: float | None = None  # eq. (5) waiting time, seconds, while waiting
    goal_kind: str | None = None  # "x_p" (Alg. 2 line 2), "group" (lines 4-6) or "lookout" (a dense area)


@dataclass
class _Goal:
    rc: tuple[int, int]
    flat: int
    xy: tuple[float, float]
    partition: int
    kind: str  # "x_p" | "group" | "lookout"
    branch: tuple[int, ...]
    branch_costs: np.ndarray
    box: tuple[slice, slice]  # bbox of the target cells (absolute slices with start and stop)
    target: np.ndarray | None  # bool mask in box for a group goal; None = live partition cells
    wait_start_s: float | None = None
    t_wait_s: float | None = None
    wait_cells: np.ndarray | None = None  # flat indices waited for (eq. 5)
    area_id: int = -1  # the dense area a lookout watches
    xp_flat: int = -1  # an x_p goal's partition point (the goal may be a nearer pose standing in for it)
    settled: bool = False  # the settle_s discard of a wait has run


def empty_decision(reason: str, blocked_cells: int, discard_mask: np.ndarray | None) -> GoalDecision:
    """A decision without a goal ("complete" or "none_reachable")."""
    return GoalDecision(
        goal_xy=None,
        goal_rc=None,
        partition=None,
        branch=(),
        branch_costs=None,
        reason=reason,
        discard_mask=discard_mask,
        blocked_cells=int(blocked_cells),
    )


