"""Online high-level planner (paper Sec. 7.1; pruning of Sec. 8.1.3).

One call of `HighLevelPlanner.plan_goal` runs the four procedures of Sec. 7.1 in sequence:

- 7.1.1 tree computation: the robot's reach is the 4-connected component of ``speed > 0`` (the
  velocity map F of eq. (6)) holding the robot's cell; it is exactly the set of cells where the FMM
  travel time D_r from the robot is finite, so it is found with one ``ndimage.label`` instead of a
  full FMM. A remaining cell is reachable if its nearest C-space cell (``nearest_cspace_rc``) is.
  T_G over the edges of G_P that region crosses (`common.planning.partition_tree`).
- 7.1.2-7.1.3 branch and partition: by default the next partition is the first stop of a short
  open tour over the partitions with reachable remaining cells (`PartitionTree.tour`,
  ``partition_order = "tour"``); ``"branch"`` is eq. (2)-(4) as written (`PartitionTree.select`:
  p* = the first partition of b* with reachable remaining cells). See docs/paper-notes.md.
- 7.1.4 goal computation, Alg. 2: p*'s remaining cells are grouped by 8-adjacency and groups below
  ``min_group_m2`` are discarded as noise. x_p when r_v >= d_max(p*), x_p sees some of the cells and
  is reachable and not tried -- or a reachable pose nearer by D_r that sees every sample of what x_p
  sees (`_xp_standpoint`); otherwise the smallest group first, its goal a *standpoint*: a reachable,
  untried C-space cell that sees the group (`common.planning.standpoints`), of minimum D_r among those
  seeing at least half as many of its samples as the best one (`_standpoint`). D_r is computed only
  here, with a narrow band (`goal_geometry.travel_time_at`).
- eq. (5): at an x_p goal the cells x_p cannot see are discarded; the cells in view are waited for up
  to t_wait = wait_scale * d_max / v_max (those no person hides only for ``settle_s``), then
  discarded. A standpoint waits the same way for the cells it sees.
- everything left cut off from the tree: groups that a reachable pose sees (through gaps), then a
  lookout on a dense area not yet watched (`_cut_off_goal`, `_lookout`); else "none_reachable".

Why cells were discarded is counted in ``discarded_cells`` (``common.messages.DISCARD_REASONS``).
Goals are sticky ("kept") while their target cells remain and they stay reachable, unless forced;
`goal_due` tells the caller, every step and cheaply, when a goal's job is done so that it plans then.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from common.cells import EIGHT_CONNECTED, nonzero_rc
from common.messages import DISCARD_REASONS
from common.planning import snapshots
from common.planning.goal_geometry import Occluders, source_cell, travel_time_at
from common.planning.goals import GoalDecision, HighLevelConfig, _Goal, empty_decision
from common.planning.partition_tree import PartitionTree
from common.planning.standpoints import StandpointConfig, TriedStandpoints, Viewsheds

if TYPE_CHECKING:
    from common.offline.plan import OfflinePlan

_EPS_S = 1e-9  # timers compare with this slack: stamps are sums of 0.1 s steps
_LATTICE_M = 0.1  # spacing of the candidate standpoints tested for a group, metres


class HighLevelPlanner:
    """Sec. 7.1: tree, branch (eq. 2-4), partition, goal (Alg. 2) and wait (eq. 5), with state."""

    def __init__(
        self, plan: OfflinePlan, cfg: HighLevelConfig, standpoints: StandpointConfig | None = None
    ) -> None:
        self._plan = plan
        self._cfg = cfg
        grid = plan.grid
        self._shape = tuple(grid.shape)
        h, w = self._shape
        parts = plan.partitions
        self._labels = np.asarray(parts.labels, dtype=np.int64)
        self._labels_flat = self._labels.ravel()
        self._in_partition = self._labels >= 0  # static: cells of some partition
        self._n = int(np.asarray(parts.points_rc).reshape(-1, 2).shape[0])
        self._points_rc = np.asarray(parts.points_rc, dtype=np.int64).reshape(-1, 2)
        self._d_max = np.asarray(parts.d_max_m, dtype=np.float64)
        near = np.asarray(plan.nearest_cspace_rc, dtype=np.int64)
        self._near_flat = (near[..., 0] * w + near[..., 1]).ravel()
        self._cspace = np.asarray(plan.cspace_free, dtype=bool)
        self._res = float(grid.resolution_m)
        self._grid = grid
        self._boxes = ndimage.find_objects(self._labels + 1, max_label=self._n)
        self._full_box = (slice(0, h), slice(0, w))
        self._min_group_cells = max(1, math.ceil(cfg.min_group_m2 / self._res**2 - 1e-9))
        self._partition_tree = PartitionTree(
            plan, visibility_range_m=cfg.visibility_range_m, v_max_mps=cfg.v_max_mps
        )
        xp_flat = self._points_rc[:, 0] * w + self._points_rc[:, 1]
        self._xp_goal_flat = self._near_flat[xp_flat] if self._n else np.zeros(0, np.int64)
        sp = StandpointConfig() if standpoints is None else standpoints
        self._views = Viewsheds(grid, visibility_range_m=cfg.visibility_range_m, cfg=sp, cspace=self._cspace)
        self._tried = TriedStandpoints(self._shape, resolution_m=self._res, radius_m=sp.tried_radius_m)
        self._lookouts = TriedStandpoints(self._shape, resolution_m=self._res, radius_m=sp.tried_radius_m)
        self._looked: set[int] = set()  # dense areas watched from a lookout since the last progress
        self._look_ended_s: float | None = None  # when the last lookout's watch ended
        self._static_reach: np.ndarray | None = None  # bool [H*W]: C-space cells reachable without people
        self._goal: _Goal | None = None
        self._last_tour: tuple[int, ...] = ()  # partition order of the last tour (the warm start)
        self._comp_cache: list | None = None  # [passable, labels, label of the last src, its 2 masks]
        self.discarded_cells = dict.fromkeys(DISCARD_REASONS, 0)  # cells discarded so far, by reason

    def state(self) -> dict:
        """Tried discs, lookouts, the goal, the tour, the counts, as plain data (`planning.snapshots`)."""
        return snapshots.high_level_state(self)

    def restore(self, state: dict, where: str = "high_level") -> None:
        """Back to a `state` of a planner built with the same plan and config."""
        snapshots.restore_high_level(self, state, where)

    def _cells_xy(self, flat: np.ndarray) -> np.ndarray:
        rc = np.stack(np.divmod(np.asarray(flat, dtype=np.int64), self._shape[1]), axis=1)
        return self._grid.points_from_cells(rc)

    # -- public state ----------------------------------------------------------------------
    @property
    def config(self) -> HighLevelConfig:
        return self._cfg

    @property
    def tried_mask(self) -> np.ndarray:
        """bool [H, W]: standpoints ruled out because a goal within the tried radius was visited."""
        return self._tried.flat.reshape(self._shape).copy()

    def reset(self) -> None:
        self._goal = None
        self._tried.reset()
        self._lookouts.reset()
        self._looked.clear()
        self._look_ended_s = None

    # -- main entry ------------------------------------------------------------------------
    def plan_goal(
        self,
        *,
        robot_xy,
        remaining: np.ndarray,
        speed: np.ndarray,
        now_s: float,
        force: bool = False,
        occluders_xy: np.ndarray | None = None,
        occluder_radii_m: np.ndarray | None = None,
        dense_areas: tuple[tuple[int, np.ndarray], ...] = (),
    ) -> GoalDecision:
        """Run Sec. 7.1 for the robot at ``robot_xy`` (world metres); see the module docstring.

        ``occluders_xy`` (the visible moving obstacles, with ``occluder_radii_m``) decide what the
        eq. (5) wait is for: cells whose line of sight from the goal passes through an obstacle.
        ``dense_areas`` ((area id, cells (row, col)) of each dense dynamic area) are watched from a
        lookout when everything left is cut off by them.
        """
        remaining = np.asarray(remaining, dtype=bool)
        speed = np.asarray(speed, dtype=np.float64)
        if remaining.shape != self._shape or speed.shape != self._shape:
            raise ValueError(
                f"remaining {remaining.shape} and speed {speed.shape} must match the grid {self._shape}"
            )
        h, w = self._shape
        rem = remaining & self._in_partition
        rem_flat = rem.ravel()
        discard = np.zeros(h * w, dtype=bool)
        occ = Occluders.of(occluders_xy, occluder_radii_m)

        passable = speed > 0
        src = self._source_cell(np.asarray(robot_xy, dtype=np.float64).reshape(2), passable)
        if src is None:
            comp_ok = comp_near = np.zeros(h * w, dtype=bool)
        else:
            comp_ok, comp_near = self._component(passable, src)
            if self._static_reach is None:
                self._static_reach = self._static_component(src)

        kept = self._current_goal(
            robot_xy, rem, rem_flat, comp_ok, comp_near, discard, force, src, now_s, occ
        )
        if kept is not None:
            return kept
        self._goal = None
        rem_flat &= ~discard

        if not rem_flat.any():
            return self._empty("complete", 0, discard)
        idx = np.flatnonzero(rem_flat)
        reach = comp_near[idx]
        if src is None:
            return self._empty("none_reachable", int(idx.size - np.count_nonzero(reach)), discard)
        src_rc = (int(src[0]), int(src[1]))
        if reach.any():
            goal = self._select(src_rc, idx, reach, rem_flat, comp_ok, discard, speed)
            if goal is not None:
                self._looked.clear()
                self._goal = goal
                return self._decision(goal, "new", rem_flat, comp_near, discard)
        # nothing reachable by the tree: groups seen through a gap, then a lookout on the dense areas
        goal = self._cut_off_goal(src_rc, rem_flat, comp_ok, discard, speed, dense_areas, now_s)
        if goal is not None:
            self._goal = goal
            return self._decision(goal, "new", rem_flat, comp_near, discard)
        if not rem_flat.any():
            return self._empty("complete", 0, discard)
        idx = np.flatnonzero(rem_flat)
        return self._empty("none_reachable", int(idx.size - np.count_nonzero(comp_near[idx])), discard)

    def goal_due(self, *, robot_xy, remaining: np.ndarray, now_s: float) -> bool:
        """True when the current goal has done its job or its wait is over, so that `plan_goal` now
        changes something: arrived, every target cell seen, every waited cell seen, or a wait timer
        (``settle_s``, t_wait) run out. Cheap (the goal's box only): the planner asks every step
        instead of waiting for the next steady replanning period."""
        g = self._goal
        if g is None:
            return False
        if g.wait_start_s is not None:
            elapsed = now_s - g.wait_start_s
            if elapsed >= g.t_wait_s - _EPS_S:
                return True
            if g.kind == "lookout":
                return False
            if not g.settled and elapsed >= self._cfg.settle_s - _EPS_S:
                return True
            return not remaining.ravel()[g.wait_cells].any()
        if self._arrived(robot_xy, g):
            return True
        return g.kind != "lookout" and self._target_flat(g, remaining).size == 0

    # -- the current goal: stickiness, arrival and eq. (5) ------------------------------------
    def _current_goal(self, robot_xy, rem, rem_flat, comp_ok, comp_near, discard, force, src, now_s, occ):
        g = self._goal
        if g is None or force or src is None or not comp_ok[g.flat]:
            return None
        if g.kind == "lookout":
            if g.wait_start_s is not None:
                if now_s - g.wait_start_s >= g.t_wait_s - _EPS_S:
                    self._look_ended_s = float(now_s)
                    return None  # watched long enough: re-plan (the memory mode may have released it)
                return self._decision(g, "waiting", rem_flat, comp_near, discard)
            if self._arrived(robot_xy, g):
                self._lookouts.mark(g.rc)
                self._looked.add(int(g.area_id))
                g.wait_start_s = float(now_s)
                g.t_wait_s = self._t_wait(g.partition)
                return self._decision(g, "waiting", rem_flat, comp_near, discard)
            return self._decision(g, "kept", rem_flat, comp_near, discard)
        tgt = self._target_flat(g, rem)
        if tgt.size == 0:
            return None
        if g.wait_start_s is not None:
            waited = g.wait_cells[rem_flat[g.wait_cells]]
            if waited.size == 0:
                return None
            elapsed = now_s - g.wait_start_s
            if elapsed >= g.t_wait_s - _EPS_S:
                self._discard(discard, waited, "waited")  # eq. (5): discard the occluded points
                return None
            if elapsed >= self._cfg.settle_s - _EPS_S:
                # settled at the goal: what no person hides cannot be revealed by waiting
                free_view = waited[~occ.hide(self._cells_xy(waited), g.xy)]
                self._discard(discard, free_view, "unrevealed")
                g.settled = True
                g.wait_cells = waited[~np.isin(waited, free_view)]
                if g.wait_cells.size == 0:
                    return None
            return self._decision(g, "waiting", rem_flat, comp_near, discard)
        if not self._arrived(robot_xy, g):
            return self._decision(g, "kept", rem_flat, comp_near, discard)
        self._tried.mark(g.rc)
        rc = np.stack(np.divmod(tgt, self._shape[1]), axis=1)
        seen = self._views.seen_from(g.rc, rc)
        if g.kind == "x_p":
            # eq. (5): what x_p cannot see is given up; at a nearer pose standing in for x_p, only
            # what neither sees (x_p, not tried, is chosen next for the rest)
            hidden = ~seen
            if g.xp_flat != g.flat:
                hidden &= ~self._views.seen_from(divmod(g.xp_flat, self._shape[1]), rc)
            self._discard(discard, tgt[hidden], "hidden_from_xp")
        vis = tgt[seen]
        if vis.size == 0:
            return None
        g.wait_start_s = float(now_s)
        g.t_wait_s = self._t_wait(g.partition)
        g.wait_cells = vis
        return self._decision(g, "waiting", rem_flat, comp_near, discard)

    def _arrived(self, robot_xy, g: _Goal) -> bool:
        return math.hypot(robot_xy[0] - g.xy[0], robot_xy[1] - g.xy[1]) <= self._cfg.goal_tolerance_m

    def _t_wait(self, partition: int) -> float:
        """Eq. (5): t_wait = 2 d_max / v_max (the factor is ``wait_scale``)."""
        return self._cfg.wait_scale * float(self._d_max[partition]) / self._cfg.v_max_mps

    def _discard(self, discard: np.ndarray, flat: np.ndarray, reason: str) -> None:
        flat = np.asarray(flat, dtype=np.int64)
        if flat.size:
            self.discarded_cells[reason] += int(np.count_nonzero(~discard[flat]))
            discard[flat] = True

    # -- Sec. 7.1.1 ------------------------------------------------------------------------
    def _component(self, passable: np.ndarray, src: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """bool [H*W] (read-only) x 2: the 4-connected component of ``passable`` holding ``src``, and
        for every cell whether its nearest C-space cell (``nearest_cspace_rc``) is in it.

        The labelling is kept with the ``passable`` it was made for and reused while the passable set
        is the same (no dynamic obstacle moved): the same component, without a full-map label.
        """
        c = self._comp_cache
        if c is None or not np.array_equal(c[0], passable):
            comp, _ = ndimage.label(passable)
            c = self._comp_cache = [passable.copy(), comp, -1, None]
        lab = int(c[1][src])
        if c[2] != lab:
            ok = (c[1] == lab).ravel()
            near_ok = ok[self._near_flat]
            ok.setflags(write=False)
            near_ok.setflags(write=False)
            c[2], c[3] = lab, (ok, near_ok)
        return c[3]

    def _static_component(self, src: tuple[int, int]) -> np.ndarray:
        """bool [H*W]: the C-space cells 4-connected to the robot's first cell (no people)."""
        comp, _ = ndimage.label(self._cspace)
        lab = int(comp.ravel()[self._near_flat[src[0] * self._shape[1] + src[1]]])
        out = (comp == lab).ravel() if lab > 0 else self._cspace.ravel().copy()
        out.setflags(write=False)
        return out

    def _source_cell(self, robot_xy: np.ndarray, passable: np.ndarray) -> tuple[int, int] | None:
        return source_cell(self._plan.grid, robot_xy, passable)

    # -- Sec. 7.1.2 / 7.1.3 ------------------------------------------------------------------
    def _select(self, src_rc, idx, reach, rem_flat, comp_ok, discard, speed) -> _Goal | None:
        """Branch, partition and goal (eq. 2-4, Alg. 2) over the partitions with reachable cells."""
        lab = self._labels_flat[idx]
        rem_count = np.bincount(lab, minlength=self._n).astype(np.int64)
        reach_count = np.bincount(lab[reach], minlength=self._n).astype(np.int64)
        pt = self._partition_tree
        tree = pt.tree(pt.root(src_rc), comp_ok)
        order = None
        if self._cfg.partition_order == "tour":
            robot_xy = self._grid.points_from_cells(np.array([src_rc]))[0]
            order = pt.tour(tree, robot_xy, reach_count, warm=self._last_tour)
            self._last_tour = tuple(int(p) for p in order if p != tree.root)
        for _ in range(self._n + 1):
            if not reach_count.any():
                return None
            branch, costs, p_star = pt.select(tree, rem_count, reach_count)
            if order is not None:  # the tour's first stop with cells left, instead of eq. (2)'s p*
                p_star = next(int(p) for p in order if reach_count[p] > 0)
                branch = tree.branch_to(p_star)
            goal = self._goal_in_partition(
                p_star, rem_flat, comp_ok, discard, rem_count, reach_count, src_rc, speed, branch, costs
            )
            if goal is not None:
                return goal
        return None

    # -- Sec. 7.1.4, Alg. 2 ------------------------------------------------------------------
    def _goal_in_partition(
        self, p, rem_flat, comp_ok, discard, rem_count, reach_count, src_rc, speed, branch, costs
    ) -> _Goal | None:
        cfg = self._cfg
        w = self._shape[1]
        box = self._boxes[p]
        sub = rem_flat.reshape(self._shape)[box] & (self._labels[box] == p)
        glab, n_groups = ndimage.label(sub, structure=EIGHT_CONNECTED)
        rr, cc = nonzero_rc(sub)
        flat = (rr + box[0].start) * w + (cc + box[1].start)
        gid = glab[rr, cc]
        sizes = np.bincount(gid, minlength=n_groups + 1)
        # groups below min_group_cells are wall-corner noise, for x_p and group goals alike
        noise = sizes[gid] < self._min_group_cells
        if noise.any():
            self._drop(flat[noise], "noise", rem_flat, discard, rem_count, reach_count, comp_ok)
            flat, gid = flat[~noise], gid[~noise]
        if flat.size == 0:
            reach_count[p] = 0
            return None
        xp_goal = int(self._xp_goal_flat[p])
        if cfg.visibility_range_m >= self._d_max[p] and comp_ok[xp_goal] and not self._tried.flat[xp_goal]:
            cells = np.stack(np.divmod(flat, w), axis=1)
            seen = self._views.seen_from(divmod(xp_goal, w), cells)
            if seen.any():
                best = self._xp_standpoint(xp_goal, flat[seen], src_rc, comp_ok, speed)
                goal = self._make_goal(best, p, "x_p", branch, costs, box, None)
                goal.xp_flat = xp_goal
                return goal
            self._tried.mark(divmod(xp_goal, w))  # x_p sees none of them: the groups' own standpoints
        order = np.argsort(sizes[1:], kind="stable") + 1  # Alg. 2 line 5: the smallest group first
        for g_id in order:
            if sizes[g_id] < self._min_group_cells:
                continue
            cells_flat = flat[gid == g_id]
            goal_flat = self._standpoint(cells_flat, src_rc, comp_ok, discard, rem_flat, speed)
            if goal_flat is None:
                dropped = cells_flat[discard[cells_flat]]
                if dropped.size:
                    self._drop(dropped, None, rem_flat, discard, rem_count, reach_count, comp_ok)
                continue
            return self._make_goal(goal_flat, p, "group", branch, costs, box, glab == g_id)
        reach_count[p] = 0  # no group of p has a standpoint the robot can reach now
        return None

    def _xp_standpoint(self, xp_goal: int, seen_flat: np.ndarray, src_rc, comp_ok, speed) -> int:
        """Alg. 2 line 2 for a partition already partly seen: x_p, or a pose nearer by D_r that sees
        every sample of the remaining cells x_p sees (the same view of what is left, sooner)."""
        w = self._shape[1]
        cand_flat, cand = self._candidates(seen_flat)
        ok = comp_ok[cand_flat] & ~self._tried.flat[cand_flat]
        cand_flat, cand = cand_flat[ok], cand[ok]
        if cand_flat.size == 0:
            return xp_goal
        cells = np.stack(np.divmod(seen_flat, w), axis=1)
        n = min(self._views.samples, cells.shape[0])
        full = cand_flat[self._views.seers(cells, cand, near_rc=src_rc) >= n]
        return self._nearest_by_travel_time(src_rc, np.append(full, xp_goal), speed)

    def _candidates(self, cells_flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Standpoint candidates for ``cells_flat``: statically reachable C-space cells on a lattice of
        ~0.1 m (no finer placement is needed) within the search range of the cells' bounding box;
        flat indices and (row, col)."""
        w = self._shape[1]
        cells = np.stack(np.divmod(cells_flat, w), axis=1)
        k = math.ceil(self._views.search_range_m / self._res) + 1
        r0, c0 = np.maximum(cells.min(axis=0) - k, 0)
        r1, c1 = np.minimum(cells.max(axis=0) + k + 1, self._shape)
        step = max(1, round(_LATTICE_M / self._res))
        win = self._static_reach.reshape(self._shape)[r0:r1:step, c0:c1:step]
        wr, wc = nonzero_rc(win)
        rr, cc = wr * step + r0, wc * step + c0
        return rr * w + cc, np.stack([rr, cc], axis=1)

    def _drop(self, flat, reason, rem_flat, discard, rem_count, reach_count, comp_ok) -> None:
        """Discard ``flat`` (already counted when ``reason`` is None) and update the counts."""
        if reason is not None:
            self._discard(discard, flat, reason)
        rem_flat[flat] = False
        lab = self._labels_flat[flat]
        rem_count -= np.bincount(lab, minlength=self._n)
        reach_count -= np.bincount(lab[comp_ok[self._near_flat[flat]]], minlength=self._n)
        np.maximum(reach_count, 0, out=reach_count)

    def _standpoint(self, cells_flat, src_rc, comp_ok, discard, rem_flat, speed) -> int | None:
        """Alg. 2 line 6 with visibility: the reachable, untried C-space cell of minimum D_r that sees
        some of ``cells_flat``. None when there is none: the cells are discarded when no pose the
        robot could ever reach sees them ("unobservable") or every such pose was tried ("exhausted"),
        and left alone when only the people cut the robot off from those poses."""
        w = self._shape[1]
        cells = np.stack(np.divmod(cells_flat, w), axis=1)
        cand_flat, cand = self._candidates(cells_flat)
        sees = self._views.seers(cells, cand, near_rc=src_rc)
        seers, count = cand_flat[sees > 0], sees[sees > 0]
        if seers.size == 0:
            self._discard(discard, cells_flat, "unobservable")
            return None
        now = comp_ok[seers]
        if not now.any():
            return None
        fresh = now & ~self._tried.flat[seers]
        if not fresh.any():
            self._discard(discard, cells_flat, "exhausted")
            return None
        # among the fresh standpoints that see at least half as many of the group's samples as the
        # best one, the nearest (the group seen in few visits, not hunted a cell at a time)
        good = fresh & (2 * count >= count[fresh].max())
        fresh = seers[good]
        return self._nearest_by_travel_time(src_rc, fresh, speed)

    def _cut_off_goal(self, src_rc, rem_flat, comp_ok, discard, speed, dense_areas, now_s) -> _Goal | None:
        """Everything left is cut off from the tree: first the groups some reachable pose sees (through
        a gap narrower than the robot), then a lookout on a dense area that blocks the rest."""
        w = self._shape[1]
        glab, n_groups = ndimage.label(rem_flat.reshape(self._shape), structure=EIGHT_CONNECTED)
        if n_groups:
            rr, cc = nonzero_rc(glab > 0)
            gid = glab[rr, cc]
            flat = rr * w + cc
            d2 = (rr - src_rc[0]) ** 2 + (cc - src_rc[1]) ** 2
            nearest = np.full(n_groups + 1, np.inf)
            np.minimum.at(nearest, gid, d2)
            sizes = np.bincount(gid, minlength=n_groups + 1)
            for g_id in np.argsort(nearest[1:], kind="stable")[: self._cfg.cut_off_groups] + 1:
                cells_flat = flat[gid == g_id]
                if sizes[g_id] < self._min_group_cells:
                    self._discard(discard, cells_flat, "noise")
                    continue
                goal_flat = self._standpoint(cells_flat, src_rc, comp_ok, discard, rem_flat, speed)
                if goal_flat is not None:
                    p = int(self._labels_flat[cells_flat[0]])
                    return self._make_goal(goal_flat, p, "group", (p,), None, self._full_box, glab == g_id)
            rem_flat &= ~discard
        goal = self._lookout(src_rc, comp_ok, speed, dense_areas)
        ended = self._look_ended_s
        if goal is None and ended is not None and now_s - ended >= self._cfg.relook_s - _EPS_S:
            # every dense area was watched and nothing opened: watch them again (people move on;
            # the mission does not end on a crowd that may leave)
            self._looked.clear()
            self._lookouts.reset()
            self._look_ended_s = None
            goal = self._lookout(src_rc, comp_ok, speed, dense_areas)
        return goal

    def _lookout(self, src_rc, comp_ok, speed, dense_areas) -> _Goal | None:
        """A reachable pose that sees a dense area not yet watched, nearest by D_r (see module doc)."""
        w = self._shape[1]
        reach = np.flatnonzero(comp_ok & self._cspace.ravel() & ~self._lookouts.flat)
        if reach.size == 0:
            return None
        cand = np.stack(np.divmod(reach, w), axis=1)
        for area_id, cells_rc in dense_areas:
            if int(area_id) in self._looked:
                continue
            cells = np.asarray(cells_rc, dtype=np.int64).reshape(-1, 2)
            sees = self._views.seers(cells, cand, near_rc=src_rc) > 0
            if not sees.any():
                self._looked.add(int(area_id))
                continue
            best = self._nearest_by_travel_time(src_rc, reach[sees], speed)
            p = int(self._labels_flat[best])
            p = p if p >= 0 else self._partition_tree.root(src_rc)
            goal = self._make_goal(best, p, "lookout", (p,), None, self._full_box, None)
            goal.area_id = int(area_id)
            return goal
        return None

    def _nearest_by_travel_time(
        self, src_rc: tuple[int, int], cand_flat: np.ndarray, speed: np.ndarray
    ) -> int:
        """Alg. 2 line 6: the candidate cell of minimum D_r (FMM from the robot over ``speed``)."""
        cand_flat = np.unique(cand_flat)
        if cand_flat.size == 1:
            return int(cand_flat[0])
        t = travel_time_at(speed, src_rc, cand_flat, resolution_m=self._res)
        return int(cand_flat[int(np.argmin(t))])

    def _make_goal(self, flat, p, kind, branch, costs, box, target) -> _Goal:
        w = self._shape[1]
        rc = (int(flat // w), int(flat % w))
        xy = self._plan.grid.points_from_cells(np.array([rc]))[0]
        return _Goal(
            rc=rc,
            flat=int(flat),
            xy=(float(xy[0]), float(xy[1])),
            partition=int(p),
            kind=kind,
            branch=tuple(int(b) for b in branch),
            branch_costs=costs,
            box=box,
            target=target,
        )

    def _target_flat(self, g: _Goal, rem: np.ndarray) -> np.ndarray:
        """Flat indices of the goal's target cells that still remain."""
        box = g.box
        sub = rem[box] & ((self._labels[box] == g.partition) if g.target is None else g.target)
        rr, cc = nonzero_rc(sub)
        return (rr + box[0].start) * self._shape[1] + (cc + box[1].start)

    # -- results -----------------------------------------------------------------------------
    def _decision(self, g: _Goal, reason: str, rem_flat, comp_near, discard) -> GoalDecision:
        live = rem_flat & ~discard if discard.any() else rem_flat
        blocked = int(np.count_nonzero(live) - np.count_nonzero(live & comp_near))
        return GoalDecision(
            goal_xy=g.xy,
            goal_rc=g.rc,
            partition=g.partition,
            branch=g.branch,
            branch_costs=g.branch_costs,
            reason=reason,
            discard_mask=self._mask(discard),
            blocked_cells=blocked,
            t_wait_s=g.t_wait_s if reason == "waiting" else None,
            goal_kind=g.kind,
        )

    def _empty(self, reason: str, blocked_cells: int, discard: np.ndarray) -> GoalDecision:
        return empty_decision(reason, blocked_cells, self._mask(discard))

    def _mask(self, discard: np.ndarray) -> np.ndarray | None:
        return discard.reshape(self._shape).copy() if discard.any() else None
