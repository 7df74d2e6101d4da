"""The planner stage: high- and low-level planning of one mission (Sec. 7.1, 7.2.2).

Inputs per control step: the pose, the tracked obstacles, the dynamic areas and the newly
observed cells (all messages). Outputs: the goal, the path and the mission status. The stage
holds the mission state on the planner side: what has been observed and what was discarded.

Replanning (Sec. 7.2: "recomputes the initial trajectory ... when a new risky dynamic area is
detected"): when a new dense area appears, when the goal changes, when there is no path, and at
a steady period (`replan_period_s`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from common import messages as m
from common import state_codec as sc
from common.errors import PlanningError
from common.message_rules import check_observed
from common.mission.config import MissionConfig
from common.mission.convert import area_views, pose_of, visible_obstacles
from common.offline.plan import OfflinePlan
from common.perception.visibility import ObservedMap
from common.planning import snapshots
from common.planning.fmm import FrontCache, plan_path
from common.planning.goals import GoalDecision
from common.planning.strategies import WorldView, make_strategy

_APPROACH_M = 0.5  # the path to the goal this much shorter than before counts as progress, metres
_STATE_VERSION = 1  # of `PlannerStage.state`


@dataclass(frozen=True, eq=False)
class PlannerOutput:
    goal: m.Goal
    path: m.Path
    status: m.MissionStatus
    discarded_flat: np.ndarray  # int64: cells discarded at this step (eq. 5 waits, tiny groups)


class PlannerStage:
    def __init__(
        self, plan: OfflinePlan, target: np.ndarray, cfg: MissionConfig, *, visibility_range_m: float
    ):
        self._plan = plan
        self._cfg = cfg
        self.observed = ObservedMap(plan.grid, target)
        self._strategy = make_strategy(
            cfg.strategy,
            plan,
            robot=cfg.robot,
            cfg=dataclasses.replace(cfg.planning, visibility_range_m=visibility_range_m),
        )
        self._path_xy = np.zeros((0, 2))
        self._goal: GoalDecision | None = None
        self._last_plan_s = -np.inf
        self._dense_ids: set[int] = set()
        self._blocked_since_s: float | None = None
        self._progress_s = 0.0  # last time of progress: a newly observed cell, a new goal or a wait
        self._progress_count = -1  # observed cells at that time
        self._goals_chosen: set[tuple[int, int]] = set()  # goal cells chosen so far (a new one is progress)
        self._closest_m = np.inf  # shortest path to the current goal so far, metres
        self._state = "running"
        self._fronts = FrontCache()  # the FMM front of the last path, reused by the next (same goal)

    # -- snapshots (services/runtime/checkpoint.py) -------------------------------------------------------
    def state(self) -> dict:
        """The observed cells, the strategy, the path, the last decision, the timers and the front."""
        return {
            "v": _STATE_VERSION, "observed": self.observed.state(), "strategy": self._strategy.state(),
            "path_xy": self._path_xy, "goal": snapshots.decision_state(self._goal),
            "last_plan_s": self._last_plan_s,
            "dense_ids": sorted(self._dense_ids), "blocked_since_s": self._blocked_since_s,
            "progress_s": self._progress_s, "progress_count": self._progress_count,
            "goals_chosen": sorted(self._goals_chosen), "closest_m": self._closest_m, "state": self._state,
            "fronts": self._fronts.state(),
        }

    def restore(self, state: dict) -> None:
        """Back to a `state` of a stage built from the same plan, target and mission config."""
        w = "planner_stage"
        sc.check_version(state, w, _STATE_VERSION)
        shape = tuple(self._plan.grid.shape)
        path = sc.array(state, "path_xy", w, np.float64, (None, 2))
        goal = snapshots.restore_decision(state.get("goal"), f"{w}.goal", shape)
        dense = sc.sequence(state, "dense_ids", w)
        chosen = sc.sequence(state, "goals_chosen", w)
        if not all(type(i) is int for i in dense) or not all(
                isinstance(c, list) and len(c) == 2 and all(type(v) is int for v in c) for c in chosen):
            raise sc.StateError(f"{w}: dense_ids or goals_chosen are not integers")
        timers = {k: sc.number(state, k, w) for k in ("last_plan_s", "progress_s", "closest_m")}
        blocked = sc.opt_number(state, "blocked_since_s", w)
        count = sc.integer(state, "progress_count", w)
        end = sc.text(state, "state", w, choices=("running", "complete", "stuck"))
        self._strategy.restore(sc.mapping(state, "strategy", w))
        self._fronts.restore(sc.mapping(state, "fronts", w), f"{w}.fronts")
        self.observed.restore(sc.mapping(state, "observed", w), f"{w}.observed")
        self._path_xy, self._goal = path, goal
        self._dense_ids, self._goals_chosen = set(dense), {(c[0], c[1]) for c in chosen}
        self._last_plan_s, self._progress_s = timers["last_plan_s"], timers["progress_s"]
        self._closest_m = timers["closest_m"]
        self._blocked_since_s, self._progress_count, self._state = blocked, count, end

    @property
    def strategy_name(self) -> str:
        return self._strategy.name

    def update(
        self, pose_in: m.Pose, obstacles: m.Obstacles, areas_in: m.DynamicAreas, observed: m.ObservedDelta
    ) -> PlannerOutput:
        t0 = time.perf_counter()
        now, step = pose_in.stamp_s, pose_in.step
        self._apply_observed(observed)

        areas = area_views(areas_in)
        dense_ids = {a.area_id for a in areas if a.dense}
        new_dense = bool(dense_ids - self._dense_ids)
        self._dense_ids = dense_ids
        robot = pose_of(pose_in)

        discarded = np.zeros(0, dtype=np.int64)
        replanned = False
        due = now - self._last_plan_s >= self._cfg.replan_period_s - 1e-9
        if not due and self._state == "running" and len(self._path_xy):
            # the goal's job done (arrived, its cells seen, a wait over): decide now, not at the period
            due = self._strategy.goal_due(
                robot_xy=robot.xy, remaining=self.observed.remaining_view, now_s=now
            )
        if self._state == "running" and (due or new_dense or len(self._path_xy) == 0):
            # the world view only when planning: `remaining` is a copy of the whole grid
            obs_xy, obs_r = visible_obstacles(obstacles)
            view = WorldView(
                stamp_s=now,
                step=step,
                robot=robot,
                areas=areas,
                obstacles_xy=obs_xy,
                obstacle_radii_m=obs_r,
                remaining=self.observed.remaining,
            )
            speed = self._strategy.velocity_map(view)
            # a new dense area forces a new goal only when it cuts the current way (Sec. 7.2):
            # re-selecting on every new area makes the robot dither between equal branches
            force = new_dense and self._path_blocked(speed)
            decision = self._strategy.goal(view, speed, force=force)
            if decision.discard_mask is not None and decision.discard_mask.any():
                discarded = np.flatnonzero(decision.discard_mask & self.observed.remaining).astype(np.int64)
                self.observed.discard(decision.discard_mask)
            self._goal = decision
            self._path_xy = self._low_level(speed, decision, view)
            self._last_plan_s = now
            replanned = True
            self._update_end_state(decision, now)
        self._track_progress(now, replanned)

        planning_ms = (time.perf_counter() - t0) * 1e3 if replanned else 0.0
        goal = self._goal
        has_goal = goal is not None and goal.goal_xy is not None
        goal_msg = m.Goal(
            stamp_s=now,
            step=step,
            has_goal=bool(has_goal),
            x_m=float(goal.goal_xy[0]) if has_goal else 0.0,
            y_m=float(goal.goal_xy[1]) if has_goal else 0.0,
            partition=int(goal.partition) if has_goal and goal.partition is not None else -1,
            branch=np.asarray(goal.branch if goal is not None else (), dtype=np.int64),
            reason=goal.reason if goal is not None else "none",
            t_wait_s=float(goal.t_wait_s or 0.0) if goal is not None else 0.0,
        )
        path_msg = m.Path(
            stamp_s=now,
            step=step,
            points_xy=np.ascontiguousarray(self._path_xy, dtype=np.float64).reshape(-1, 2),
            replanned=replanned,
            planning_ms=float(planning_ms),
        )
        status = m.MissionStatus(
            stamp_s=now,
            step=step,
            state=self._state,
            monitored_ratio=float(self.observed.monitored_ratio),
            detail=f"goal={goal.reason if goal else 'none'} blocked={goal.blocked_cells if goal else 0}",
            replanned=replanned,
            planning_ms=float(planning_ms),
            discarded_cells=self._discard_counts(),
        )
        return PlannerOutput(goal_msg, path_msg, status, discarded)

    @staticmethod
    def merge_observed(deltas: list[m.ObservedDelta]) -> m.ObservedDelta:
        """Several observed deltas as one (real-time mode: none may be dropped)."""
        last = deltas[-1]
        if len(deltas) == 1:
            return last
        return m.ObservedDelta(
            stamp_s=last.stamp_s,
            step=last.step,
            cells_flat=np.concatenate([d.cells_flat for d in deltas]),
            discarded_flat=np.concatenate([d.discarded_flat for d in deltas]),
            observed_count=last.observed_count,
            target_count=last.target_count,
        )

    # -- internals -----------------------------------------------------------------------
    def _apply_observed(self, delta: m.ObservedDelta) -> None:
        check_observed(delta, self.observed.target.shape)  # MessageError before any state changes
        self.observed.mark_observed(delta.cells_flat)

    def _path_blocked(self, speed: np.ndarray) -> bool:
        """Whether the current path (beyond its first half metre) crosses a zero-speed cell."""
        if len(self._path_xy) == 0:
            return True
        grid = self._plan.grid
        rc = grid.cells_from_points(self._path_xy[10:] if len(self._path_xy) > 10 else self._path_xy[-1:])
        inside = grid.contains_cells(rc)
        rc = rc[inside]
        return bool(np.any(speed[rc[:, 0], rc[:, 1]] <= 0.0)) or not inside.all()

    def _low_level(self, speed: np.ndarray, decision: GoalDecision, view: WorldView) -> np.ndarray:
        if decision.goal_xy is None:
            return np.zeros((0, 2))
        try:
            path = plan_path(
                speed,
                grid=self._plan.grid,
                goal_xy=np.asarray(decision.goal_xy),
                start_xy=view.robot.xy,
                window_margin_m=self._cfg.fmm_window_m or None,
                corridor=self._cfg.fmm_corridor,
                fronts=self._fronts,
            )
        except PlanningError:
            return np.zeros((0, 2))
        return np.asarray(path.points_xy, dtype=np.float64).reshape(-1, 2)

    def _update_end_state(self, decision: GoalDecision, now: float) -> None:
        if decision.reason == "complete":
            self._state = "complete"
        elif decision.reason == "none_reachable":
            if self._blocked_since_s is None:
                self._blocked_since_s = now
            elif now - self._blocked_since_s >= self._cfg.blocked_wait_s:
                self._state = "complete"
        else:
            self._blocked_since_s = None

    def _discard_counts(self) -> np.ndarray:
        counts = getattr(self._strategy, "discarded_cells", None) or {}
        return np.array([int(counts.get(r, 0)) for r in m.DISCARD_REASONS], dtype=np.int64)

    def _track_progress(self, now: float, replanned: bool) -> None:
        """Stuck: no progress for `stuck_window_s` -- no newly observed cell, no new goal, no wait, and
        the path to the goal not `_APPROACH_M` shorter than it has been.

        Displacement is not progress: a robot driving a loop it cannot leave is stuck too.
        """
        count = int(self.observed.observed_count)
        goal = self._goal
        fresh_goal = closer = False
        if replanned and goal is not None and goal.reason == "new" and goal.goal_rc not in self._goals_chosen:
            self._goals_chosen.add(goal.goal_rc)
            self._closest_m = np.inf
            fresh_goal = True
        if replanned and len(self._path_xy) > 0:
            # the way left to the goal: a robot on a long drive through seen space is progressing
            left_m = float(np.hypot(*np.diff(self._path_xy, axis=0).T).sum())
            if left_m < self._closest_m - _APPROACH_M:
                self._closest_m = left_m
                closer = True
        waiting = replanned and goal is not None and goal.reason in ("waiting", "none_reachable")
        progressed = count != self._progress_count or fresh_goal or closer or waiting
        if progressed:
            self._progress_s, self._progress_count = now, count
        elif self._state == "running" and now - self._progress_s >= self._cfg.stuck_window_s:
            self._state = "stuck"
