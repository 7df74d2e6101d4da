"""The paper's baseline strategies Greedy and MADP (Sec. 8.1.3 "Tested strategies", Sec. 8.3).

Both plug into the strategy registry of `common.planning.strategies` (``velocity_map(view)`` and
``goal(view, speed, *, force)``); the low-level path is the same FMM descent for every strategy.

Greedy (Sec. 8.1.3): no high-level planner and no dynamic areas (Sec. 8.3). The velocity map is
eq. (6) with no area: ``D_so + 1`` on C-space, 0 on the visible moving obstacles inflated by the
safety distance (Sec. 8.2.3). The goal is the frontier cell closest to the robot by FMM travel time
("the wavefront is propagated, surrounding the visible dynamic obstacles, ... until it reaches the
closest non-observed cell"):

- frontier = remaining target cells 8-adjacent to a free cell that is not remaining (observed or
  discarded); when nothing has been seen yet, every remaining cell;
- each frontier cell is mapped to its nearest C-space cell (``plan.nearest_cspace_rc``), the
  standpoint the robot can reach; standpoints already visited ("tried") are not candidates;
- D_r = ``skfmm.travel_time`` from the robot's cell over F, in a window with a narrow band that
  double until the nearest candidate is certain (`_nearest_by_travel_time`); goal = argmin D_r;
- hysteresis: the goal is kept while one of the frontier cells it was chosen for is still unseen
  and the goal stays reachable, unless forced;
- arrival (robot within ``goal_tolerance_m``): the goal and the C-space cells within that tolerance
  of it become tried standpoints; remaining cells whose standpoint is tried and that are
  8-connected through such cells to the frontier are discarded (they stay unseen from the closest
  place the robot can stand), so the frontier never repeats.

MADP (Sec. 8.1.3, 8.3): "exactly identical to MADA except for using a different approach to
construct dynamic areas: ... the entire partition is considered dynamic". Each dynamic area is
mapped to whole partitions of Alg. 1 (see `MadpStrategy.partition_areas`); the partition-level
areas go to eq. (6) and the same high-level planner as MADA (Sec. 7.1) plans on that map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from common import state_codec as sc
from common.cells import EIGHT_CONNECTED
from common.errors import ConfigError
from common.offline.plan import partition_of
from common.planning.fmm.band import BandRun, BandSchedule, Widen, grow_band
from common.planning.goal_geometry import source_cell
from common.planning.goals import GoalDecision, empty_decision
from common.planning.standpoints import StandpointConfig, TriedStandpoints
from common.planning.strategies import (
    STATE_VERSION,
    STRATEGIES,
    MadaStrategy,
    StrategyConfig,
    check_strategy_state,
)
from common.planning.velocity_map import StaticSpeeds, VelocityMapConfig, velocity_map

if TYPE_CHECKING:
    from common.offline.plan import OfflinePlan
    from common.planning.strategies import WorldView
    from common.robot import RobotConfig

__all__ = ["GreedyConfig", "GreedyStrategy", "MadpStrategy", "PartitionArea"]


# --------------------------------------------------------------------------- Greedy
@dataclass(frozen=True)
class GreedyConfig:
    goal_tolerance_m: float = 0.3  # robot within this distance of the goal has arrived, metres
    fmm_order: int = 2  # order of the skfmm travel-time scheme (1 or 2), dimensionless

    def __post_init__(self) -> None:
        v = self.goal_tolerance_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"greedy.goal_tolerance_m must be a non-negative number, got {v!r}")
        if isinstance(self.fmm_order, bool) or self.fmm_order not in (1, 2):
            raise ConfigError(f"greedy.fmm_order must be 1 or 2, got {self.fmm_order!r}")


@dataclass
class _FrontierGoal:
    flat: int  # goal cell (flat index), a C-space standpoint
    rc: tuple[int, int]
    xy: tuple[float, float]
    target_flat: np.ndarray  # frontier cells the goal was chosen for (nearest standpoint = the goal)


@STRATEGIES.register("greedy")
class GreedyStrategy:
    """Greedy (Sec. 8.1.3): the closest frontier by FMM travel time, no dynamic areas."""

    name = "greedy"

    def __init__(
        self,
        plan: OfflinePlan,
        *,
        robot: RobotConfig,
        cfg: StrategyConfig,
        greedy: GreedyConfig | None = None,
    ) -> None:
        self._plan = plan
        self._cfg = greedy or GreedyConfig()
        self._vm_cfg = VelocityMapConfig(safety_factor=cfg.safety_factor, robot_radius_m=robot.radius_m)
        self._speeds = StaticSpeeds(plan)  # eq. (6)'s static parts, computed once
        grid = plan.grid
        self._shape = tuple(grid.shape)
        w = self._shape[1]
        self._res = float(grid.resolution_m)
        self._free = np.asarray(grid.free, dtype=bool)
        self._cspace = np.asarray(plan.cspace_free, dtype=bool)
        near = np.asarray(plan.nearest_cspace_rc, dtype=np.int64)
        self._near_flat = (near[..., 0] * w + near[..., 1]).ravel()
        self._labels_flat = np.asarray(plan.partitions.labels, dtype=np.int64).ravel()
        # Alg. 2's "not tried", the one rule every strategy shares (common.planning.standpoints)
        self._tried_discs = TriedStandpoints(
            self._shape, resolution_m=self._res, radius_m=StandpointConfig().tried_radius_m
        )
        self._tried = self._tried_discs.flat
        self._goal: _FrontierGoal | None = None

    @property
    def tried_mask(self) -> np.ndarray:
        """bool [H, W]: standpoints ruled out because a goal within the tried radius was reached (a copy)."""
        return self._tried.reshape(self._shape).copy()

    def reset(self) -> None:
        self._goal = None
        self._tried_discs.reset()

    def state(self) -> dict:
        """The tried discs and the current frontier goal, as plain data."""
        g = self._goal
        goal = None if g is None else {"flat": g.flat, "rc": list(g.rc),
                                       "xy": [float(g.xy[0]), float(g.xy[1])], "target_flat": g.target_flat}
        return {"v": STATE_VERSION, "name": self.name, "tried": self._tried.copy(), "goal": goal}

    def restore(self, state: dict) -> None:
        check_strategy_state(state, self.name)
        tried = sc.array(state, "tried", "strategy", np.bool_, self._tried.shape)
        g = state.get("goal")
        goal = None
        if g is not None:
            w, n = "strategy.goal", self._tried.size
            rc, xy = sc.sequence(g, "rc", w), sc.sequence(g, "xy", w)
            target = sc.array(g, "target_flat", w, np.int64, 1)
            flat = sc.integer(g, "flat", w)
            ok = (len(rc) == 2 and all(type(v) is int for v in rc) and len(xy) == 2
                  and all(type(v) in (int, float) for v in xy) and 0 <= flat < n
                  and (target.size == 0 or (target.min() >= 0 and target.max() < n)))
            if not ok:
                raise sc.StateError(f"{w}: a goal cell or target outside the map")
            goal = _FrontierGoal(flat, (rc[0], rc[1]), (float(xy[0]), float(xy[1])), target)
        self._tried[:] = tried
        self._goal = goal

    def goal_due(self, *, robot_xy, remaining: np.ndarray, now_s: float) -> bool:
        """The goal's frontier cells were seen, or the robot arrived (the two ends `goal` checks)."""
        g = self._goal
        if g is None:
            return False
        if not np.asarray(remaining).ravel()[g.target_flat].any():
            return True
        return math.hypot(robot_xy[0] - g.xy[0], robot_xy[1] - g.xy[1]) <= self._cfg.goal_tolerance_m

    def velocity_map(self, view: WorldView) -> np.ndarray:
        """Eq. (6) with no dynamic area: the static speed, 0 on the inflated visible obstacles."""
        return velocity_map(
            self._plan,
            areas=(),
            obstacles_xy=view.obstacles_xy,
            obstacle_radii_m=view.obstacle_radii_m,
            cfg=self._vm_cfg,
            speeds=self._speeds,
        )

    def goal(self, view: WorldView, speed: np.ndarray, *, force: bool) -> GoalDecision:
        remaining = np.asarray(view.remaining, dtype=bool)
        speed = np.asarray(speed, dtype=np.float64)
        if remaining.shape != self._shape or speed.shape != self._shape:
            raise ValueError(
                f"remaining {remaining.shape} and speed {speed.shape} must match the grid {self._shape}"
            )
        h, w = self._shape
        rem = remaining & self._free
        rem_flat = rem.ravel().copy()
        discard = np.zeros(h * w, dtype=bool)
        robot_xy = np.asarray(view.robot.xy, dtype=np.float64).reshape(2)

        passable = speed > 0
        src = source_cell(self._plan.grid, robot_xy, passable)
        if src is None:
            comp_ok = np.zeros(h * w, dtype=bool)
        else:
            comp, _ = ndimage.label(passable)  # 4-connected, as the FMM stencil
            comp_ok = (comp == comp[src]).ravel()

        g = self._goal
        if g is not None and (force or src is None or not comp_ok[g.flat]):
            g = None
        if g is not None:
            if not rem_flat[g.target_flat].any():
                g = None  # its frontier cells were seen: the frontier moved on
            elif math.hypot(robot_xy[0] - g.xy[0], robot_xy[1] - g.xy[1]) <= self._cfg.goal_tolerance_m:
                self._mark_tried(g.rc)  # arrived and still unseen: discarded below
                g = None
            else:
                return self._decision(g, "kept", rem_flat, comp_ok, discard)
        self._goal = None

        f_flat = self._frontier(rem_flat)
        near = self._near_flat[f_flat]
        bad = self._tried[near]
        if bad.any():
            self._discard_pockets(rem_flat, f_flat[bad], discard)
            rem_flat &= ~discard
            f_flat = self._frontier(rem_flat)
            near = self._near_flat[f_flat]
            keep = ~self._tried[near]
            f_flat, near = f_flat[keep], near[keep]
        if not rem_flat.any():
            return self._empty("complete", 0, discard)
        cand = np.unique(near)
        cand = cand[comp_ok[cand]]
        if src is None or cand.size == 0:
            return self._empty("none_reachable", self._blocked(rem_flat, comp_ok), discard)
        k, _ = _nearest_by_travel_time(speed, src, cand, resolution_m=self._res, order=self._cfg.fmm_order)
        if k < 0:  # cannot happen: comp_ok is the FMM's reach
            return self._empty("none_reachable", self._blocked(rem_flat, comp_ok), discard)
        best = int(cand[k])
        rc = divmod(best, w)
        xy = self._plan.grid.points_from_cells(np.array([rc]))[0]
        goal = _FrontierGoal(
            best, (int(rc[0]), int(rc[1])), (float(xy[0]), float(xy[1])), f_flat[near == best]
        )
        self._goal = goal
        return self._decision(goal, "new", rem_flat, comp_ok, discard)

    # -- internals -------------------------------------------------------------------------
    def _mark_tried(self, rc: tuple[int, int]) -> None:
        """The goal and every cell within the tried radius of it are visited standpoints."""
        self._tried_discs.mark(rc)

    def _frontier(self, rem_flat: np.ndarray) -> np.ndarray:
        """Flat indices of the remaining cells 8-adjacent to a free, non-remaining cell."""
        rem = rem_flat.reshape(self._shape)
        if not rem.any():
            return np.zeros(0, dtype=np.int64)
        seen = np.pad(self._free & ~rem, 1)
        nb = np.zeros(self._shape, dtype=bool)
        h, w = self._shape
        for dr in (0, 1, 2):
            for dc in (0, 1, 2):
                if dr != 1 or dc != 1:
                    nb |= seen[dr : dr + h, dc : dc + w]
        front = np.flatnonzero(rem & nb)
        return front if front.size else np.flatnonzero(rem)  # nothing seen yet: every remaining cell

    def _discard_pockets(self, rem_flat: np.ndarray, seeds_flat: np.ndarray, discard: np.ndarray) -> None:
        """Discard the remaining cells with a tried standpoint 8-connected (through such cells) to a seed."""
        idx = np.flatnonzero(rem_flat)
        pocket_idx = idx[self._tried[self._near_flat[idx]]]
        pocket = np.zeros(rem_flat.shape, dtype=bool)
        pocket[pocket_idx] = True
        lab, _ = ndimage.label(pocket.reshape(self._shape), structure=EIGHT_CONNECTED)
        lab = lab.ravel()
        ids = np.unique(lab[seeds_flat])
        ids = ids[ids > 0]
        discard[pocket_idx[np.isin(lab[pocket_idx], ids)]] = True

    def _blocked(self, rem_flat: np.ndarray, comp_ok: np.ndarray) -> int:
        idx = np.flatnonzero(rem_flat)
        return int(idx.size - np.count_nonzero(comp_ok[self._near_flat[idx]]))

    def _decision(self, g: _FrontierGoal, reason: str, rem_flat, comp_ok, discard) -> GoalDecision:
        lab = int(self._labels_flat[g.flat])
        return GoalDecision(
            goal_xy=g.xy,
            goal_rc=g.rc,
            partition=lab if lab >= 0 else None,
            branch=(),
            branch_costs=None,
            reason=reason,
            discard_mask=self._mask(discard),
            blocked_cells=self._blocked(rem_flat & ~discard, comp_ok),
            goal_kind="frontier",
        )

    def _empty(self, reason: str, blocked_cells: int, discard: np.ndarray) -> GoalDecision:
        return empty_decision(reason, blocked_cells, self._mask(discard))

    def _mask(self, discard: np.ndarray) -> np.ndarray | None:
        return discard.reshape(self._shape).copy() if discard.any() else None


def _nearest_by_travel_time(
    speed: np.ndarray, src_rc: tuple[int, int], cand_flat: np.ndarray, *, resolution_m: float, order: int = 2
) -> tuple[int, float]:
    """(index into ``cand_flat``, D_r) of the candidate of minimum FMM travel time from the robot.

    D_r is ``skfmm.travel_time`` over F (F <= 0 masked) in a window around the robot with a narrow
    band t. Let T_b = min(t, min D_r over the window's border cells that are not on the map edge):
    a path that leaves the window crosses the border, so it costs at least T_b, and every window value
    <= T_b is the true D_r. The best candidate is therefore certain once its window D_r <= T_b;
    otherwise t and the window double (the last window is the whole map, with no band). t starts at
    1.2 x the straight-line time to the nearest candidate at the mean speed around the robot. Returns
    (-1, inf) when no candidate is reached.
    """
    h, w = speed.shape
    cr, cc = np.divmod(cand_flat, w)
    d0 = float(np.min(np.hypot(cr - src_rc[0], cc - src_rc[1]))) * resolution_m
    k0 = math.ceil(d0 / resolution_m) + 2
    near = speed[max(0, src_rc[0] - k0) : src_rc[0] + k0 + 1, max(0, src_rc[1] - k0) : src_rc[1] + k0 + 1]
    f_ref = float(near[near > 0].mean()) if (near > 0).any() else 1.0  # mean speed around the robot

    def judge(run: BandRun) -> tuple[int, float] | Widen:
        r0, r1, c0, c1 = run.box
        Td = run.t_or_inf()
        inside = np.flatnonzero((cr >= r0) & (cr < r1) & (cc >= c0) & (cc < c1))
        vals = Td[cr[inside] - r0, cc[inside] - c0]
        k = int(np.argmin(vals)) if vals.size else -1
        best = float(vals[k]) if vals.size else math.inf
        if run.whole:
            return (int(inside[k]), best) if math.isfinite(best) else (-1, math.inf)
        t_b = run.t
        for edge, on_map_edge in (
            (Td[0, :], r0 == 0), (Td[-1, :], r1 == h), (Td[:, 0], c0 == 0), (Td[:, -1], c1 == w)
        ):
            if not on_map_edge:
                t_b = min(t_b, float(edge.min()))
        if best <= t_b:
            return int(inside[k]), best
        return Widen(2.0 * run.t, exact_on_whole=True)

    schedule = BandSchedule(reach=1.2, speed_bound=f_ref, pad_cells=4, whole_share=0.5)
    first = Widen(1.2 * (d0 + 2.0 * resolution_m) / f_ref, exact_on_whole=True)
    return grow_band(speed, src_rc, resolution_m=resolution_m, schedule=schedule, first=first, judge=judge,
                     order=order, source_at="centre")


# --------------------------------------------------------------------------- MADP
@dataclass(frozen=True, eq=False)
class PartitionArea:
    """A whole partition handed to eq. (6) as one dynamic area (MADP)."""

    area_id: int  # = partition id
    cells_rc: np.ndarray  # int [K, 2]: every cell of the partition (read-only)
    n_obstacles: int  # visible moving obstacles whose cell is in the partition
    density: float  # footprint cells of those obstacles / |x_t| (capped at 1)
    dense: bool  # density > O_th (never for the partition the robot stands in)
    partition: int  # partition id
    source_area_ids: tuple[int, ...]  # the dynamic areas that made this partition dynamic


@STRATEGIES.register("madp")
class MadpStrategy(MadaStrategy):
    """MADP: MADA with every dynamic area replaced by the whole partitions it lies in (Sec. 8.1.3)."""

    name = "madp"

    def __init__(self, plan: OfflinePlan, *, robot: RobotConfig, cfg: StrategyConfig) -> None:
        super().__init__(plan, robot=robot, cfg=cfg)
        self._o_th = float(cfg.o_th)
        self._min_share = float(cfg.madp_min_share)
        grid = plan.grid
        self._grid = grid
        self._shape = tuple(grid.shape)
        self._res = float(grid.resolution_m)
        labels = np.asarray(plan.partitions.labels, dtype=np.int64)
        self._labels_flat = labels.ravel()
        self._n = int(np.asarray(plan.partitions.points_rc).reshape(-1, 2).shape[0])
        self._cell_counts = np.maximum(np.asarray(plan.partitions.cell_counts, dtype=np.float64), 1.0)
        # partition cell lists, once: labelled cells sorted by label, sliced per partition
        lab_cells = np.flatnonzero(self._labels_flat >= 0)
        order = np.argsort(self._labels_flat[lab_cells], kind="stable")
        self._sorted_flat = lab_cells[order]
        counts = np.bincount(self._labels_flat[lab_cells], minlength=self._n)
        self._offsets = np.concatenate([[0], np.cumsum(counts)])
        self._cells_cache: dict[int, np.ndarray] = {}

    def partition_cells_rc(self, p: int) -> np.ndarray:
        """int [K, 2] (row, col) of every cell of partition ``p`` (cached, read-only)."""
        cells = self._cells_cache.get(p)
        if cells is None:
            flat = self._sorted_flat[self._offsets[p] : self._offsets[p + 1]]
            cells = np.stack(np.divmod(flat, self._shape[1]), axis=1).astype(np.int32)
            cells.setflags(write=False)
            self._cells_cache[p] = cells
        return cells

    def partition_areas(self, view: WorldView) -> tuple[PartitionArea, ...]:
        """The partition-level dynamic areas of MADP, sorted by partition id.

        A partition is dynamic when it holds at least ``madp_min_share`` of a dynamic area's cells,
        the largest share of one, or a visible obstacle inside one. Its n_obstacles are the visible
        obstacles whose cell lies in it, its density their footprint (pi r^2 / cell area each) over
        |x_t|; dense when density > O_th, except the partition the robot stands in (it must get out).
        """
        h, w = self._shape
        n = self._n
        obs = np.asarray(view.obstacles_xy, dtype=np.float64).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(view.obstacle_radii_m, dtype=np.float64), (obs.shape[0],))
        if obs.shape[0]:
            orc = self._grid.cells_from_points(obs)
            ok = (orc[:, 0] >= 0) & (orc[:, 0] < h) & (orc[:, 1] >= 0) & (orc[:, 1] < w)
            obs_flat = np.where(ok, orc[:, 0] * w + orc[:, 1], -1)
            obs_lab = np.where(ok, self._labels_flat[np.where(ok, obs_flat, 0)], -1)
        else:
            obs_flat = np.zeros(0, dtype=np.int64)
            obs_lab = np.zeros(0, dtype=np.int64)
        flagged = np.zeros(n, dtype=bool)
        sources: dict[int, list[int]] = {}
        for a in view.areas:  # loop over areas (few); cells handled vectorised
            rc = np.asarray(a.cells_rc, dtype=np.int64).reshape(-1, 2)
            rc = rc[(rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)]
            flat = rc[:, 0] * w + rc[:, 1]
            lab = self._labels_flat[flat]
            lab = lab[lab >= 0]
            if lab.size == 0:
                continue
            cnt = np.bincount(lab, minlength=n)
            sel = cnt >= self._min_share * lab.size
            sel[int(np.argmax(cnt))] = True
            if obs_flat.size:
                inside = np.isin(obs_flat, flat) & (obs_lab >= 0)
                sel[obs_lab[inside]] = True
            flagged |= sel
            for p in np.flatnonzero(sel).tolist():
                sources.setdefault(p, []).append(int(a.area_id))
        if not flagged.any():
            return ()
        valid = obs_lab >= 0
        n_obs = np.bincount(obs_lab[valid], minlength=n)
        cells_per_obstacle = math.pi * radii[valid] ** 2 / self._res**2
        footprint = np.bincount(obs_lab[valid], weights=cells_per_obstacle, minlength=n)
        density = np.minimum(footprint / self._cell_counts, 1.0)
        dense = density > self._o_th
        robot_p = partition_of(self._plan, np.asarray(view.robot.xy, dtype=np.float64))
        if robot_p >= 0:
            dense[robot_p] = False
        return tuple(
            PartitionArea(
                area_id=p,
                cells_rc=self.partition_cells_rc(p),
                n_obstacles=int(n_obs[p]),
                density=float(density[p]),
                dense=bool(dense[p]),
                partition=p,
                source_area_ids=tuple(sorted(set(sources[p]))),
            )
            for p in np.flatnonzero(flagged).tolist()
        )

    def velocity_map(self, view: WorldView) -> np.ndarray:
        """Eq. (6) over the partition-level areas of `partition_areas`."""
        return velocity_map(
            self._plan,
            areas=self.partition_areas(view),
            obstacles_xy=view.obstacles_xy,
            obstacle_radii_m=view.obstacle_radii_m,
            cfg=self._vm_cfg,
            speeds=self._speeds,
        )
