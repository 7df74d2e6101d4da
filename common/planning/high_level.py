"""Online high-level planner (paper Sec. 7.1; pruning of Sec. 8.1.3).

One call of `HighLevelPlanner.plan_goal` runs the four procedures of Sec. 7.1 in sequence:

- 7.1.1 tree computation: the robot's reach is the 4-connected component of ``speed > 0`` (the
  velocity map F of eq. (6)) holding the robot's cell; it is exactly the set of cells where the FMM
  travel time D_r from the robot (``skfmm.travel_time``, zero speed masked, 4-neighbour stencil) is
  finite, so it is found with one ``ndimage.label`` instead of a full FMM. A remaining cell is
  reachable if its nearest C-space cell (``nearest_cspace_rc``) is. An edge (i, j) of G_P is kept
  if some 4-adjacent pair of cells of i and j lies in that component, so a partition whose only way
  in crosses a dense dynamic area (F = 0) drops out of the tree (Sec. 8.1.3). T_G = Dijkstra
  (``scipy.sparse.csgraph.dijkstra``) from the robot's partition, edge cost d_ij / v_max.
- 7.1.2 branch selection, eq. (2)-(4): a branch b_i is the tree path root..i for each partition i
  with reachable remaining cells; c_t(b_i) (eq. 3) = Euclidean length of the x_p chain / v_max;
  c_m(b_i) = sum of eq. (4) over the branch's partitions with remaining cells (repaired, see
  `monitoring_cost`); both sums run up the tree with vectorised pointer jumping.
- 7.1.3 partition selection: p* = the first partition of b* (from the root) with reachable
  remaining cells.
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
Goals are sticky ("kept") while their target cells remain and they stay reachable, unless forced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from common.cells import nonzero_rc
from common.errors import ConfigError
from common.messages import DISCARD_REASONS
from common.planning.goal_geometry import Occluders, source_cell, sum_to_root, travel_time_at
from common.planning.standpoints import StandpointConfig, TriedStandpoints, Viewsheds

if TYPE_CHECKING:
    from common.offline.plan import OfflinePlan

_EIGHT = np.ones((3, 3), dtype=bool)
_LATTICE_M = 0.1  # spacing of the candidate standpoints tested for a group, metres


@dataclass(frozen=True)
class HighLevelConfig:
    visibility_range_m: float  # r_v, sensor visibility range, metres (required)
    v_max_mps: float = 0.5  # robot maximum linear speed for eq. (3)-(5), m/s
    goal_tolerance_m: float = 0.3  # robot within this distance of the goal has arrived, metres
    min_group_m2: float = 0.04  # unseen groups smaller than this are wall-corner noise: discarded, m^2
    wait_scale: float = 2.0  # the factor 2 of eq. (5), dimensionless
    settle_s: float = 1.0  # eq. (5) at a goal: after this long, cells no person hides are not waited for, s
    cut_off_groups: int = 8  # groups tested per call for a pose seeing them when the tree reaches none

    def __post_init__(self) -> None:
        for name in ("visibility_range_m", "v_max_mps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"high_level.{name} must be a positive number, got {v!r}")
        for name in ("goal_tolerance_m", "wait_scale", "settle_s", "min_group_m2"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"high_level.{name} must be a non-negative number, got {v!r}")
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


def monitoring_cost(
    *,
    visibility_range_m: float,
    v_max_mps: float,
    unseen_cells: np.ndarray,
    total_cells: np.ndarray,
    d_min_m: np.ndarray,
    d_max_m: np.ndarray,
) -> np.ndarray:
    """Eq. (4), repaired, per partition (vectorised); 0 where nothing is unseen.

    c_m = 1 if r_v >= d_max, else max(1, (r_v / v_max) |x_ns|/|x_t| (d_min d_max / r_v^2 - 1)).
    The printed formula is in metres (r_v times a ratio) while eq. (3) is in seconds: we divide by
    v_max so the sum of eq. (2) is in seconds, and clamp at 1 (the cost of a partition seen from x_p),
    because d_min d_max < r_v^2 makes the printed value negative.
    """
    r_v = float(visibility_range_m)
    unseen = np.asarray(unseen_cells, dtype=np.float64)
    frac = unseen / np.maximum(np.asarray(total_cells, dtype=np.float64), 1.0)
    d_min = np.asarray(d_min_m, dtype=np.float64)
    d_max = np.asarray(d_max_m, dtype=np.float64)
    traverse = (r_v / float(v_max_mps)) * frac * (d_min / r_v * d_max / r_v - 1.0)
    cost = np.where(r_v >= d_max, 1.0, np.maximum(1.0, traverse))
    return np.where(unseen > 0, cost, 0.0)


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
        self._points_xy = np.asarray(parts.points_xy, dtype=np.float64).reshape(-1, 2)
        self._cell_counts = np.asarray(parts.cell_counts, dtype=np.int64)
        self._d_min = np.asarray(parts.d_min_m, dtype=np.float64)
        self._d_max = np.asarray(parts.d_max_m, dtype=np.float64)
        near = np.asarray(plan.nearest_cspace_rc, dtype=np.int64)
        self._near_flat = (near[..., 0] * w + near[..., 1]).ravel()
        self._cspace = np.asarray(plan.cspace_free, dtype=bool)
        self._res = float(grid.resolution_m)
        self._grid = grid
        self._boxes = ndimage.find_objects(self._labels + 1, max_label=self._n)
        self._full_box = (slice(0, h), slice(0, w))
        self._min_group_cells = max(1, math.ceil(cfg.min_group_m2 / self._res**2 - 1e-9))
        edges = np.asarray(plan.graph.edges, dtype=np.int64).reshape(-1, 2)
        self._edges = edges
        self._edge_codes = np.minimum(edges[:, 0], edges[:, 1]) * max(self._n, 1) + np.maximum(
            edges[:, 0], edges[:, 1]
        )
        self._edge_cost_s = np.maximum(np.asarray(plan.graph.d_ij_m, dtype=np.float64) / cfg.v_max_mps, 1e-12)
        # 4-adjacent cell pairs on partition borders (static): the edge (i, j) they realise
        fa = np.arange(h * w, dtype=np.int64).reshape(h, w)
        pa = np.concatenate([fa[:, :-1].ravel(), fa[:-1, :].ravel()])
        pb = np.concatenate([fa[:, 1:].ravel(), fa[1:, :].ravel()])
        la, lb = self._labels_flat[pa], self._labels_flat[pb]
        keep = (la != lb) & (la >= 0) & (lb >= 0)
        self._border_a, self._border_b = pa[keep], pb[keep]
        self._border_code = np.minimum(la[keep], lb[keep]) * max(self._n, 1) + np.maximum(la[keep], lb[keep])
        xp_flat = self._points_rc[:, 0] * w + self._points_rc[:, 1]
        self._xp_goal_flat = self._near_flat[xp_flat] if self._n else np.zeros(0, np.int64)
        sp = StandpointConfig() if standpoints is None else standpoints
        self._views = Viewsheds(grid, visibility_range_m=cfg.visibility_range_m, cfg=sp)
        self._tried = TriedStandpoints(self._shape, resolution_m=self._res, radius_m=sp.tried_radius_m)
        self._lookouts = TriedStandpoints(self._shape, resolution_m=self._res, radius_m=sp.tried_radius_m)
        self._looked: set[int] = set()  # dense areas watched from a lookout since the last progress
        self._static_reach: np.ndarray | None = None  # bool [H*W]: C-space cells reachable without people
        self._goal: _Goal | None = None
        self._comp_cache: list | None = None  # [passable, labels, label of the last src, its 2 masks]
        self.discarded_cells = dict.fromkeys(DISCARD_REASONS, 0)  # cells discarded so far, by reason

    def __getstate__(self) -> dict:
        """Pickled without the component cache (a pure cache, rebuilt on the next call)."""
        state = self.__dict__.copy()
        state["_comp_cache"] = None
        return state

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
        goal = self._cut_off_goal(src_rc, rem_flat, comp_ok, discard, speed, dense_areas)
        if goal is not None:
            self._goal = goal
            return self._decision(goal, "new", rem_flat, comp_near, discard)
        if not rem_flat.any():
            return self._empty("complete", 0, discard)
        idx = np.flatnonzero(rem_flat)
        return self._empty("none_reachable", int(idx.size - np.count_nonzero(comp_near[idx])), discard)

    # -- the current goal: stickiness, arrival and eq. (5) ------------------------------------
    def _current_goal(self, robot_xy, rem, rem_flat, comp_ok, comp_near, discard, force, src, now_s, occ):
        g = self._goal
        if g is None or force or src is None or not comp_ok[g.flat]:
            return None
        if g.kind == "lookout":
            if g.wait_start_s is not None:
                if now_s - g.wait_start_s >= g.t_wait_s:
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
            if elapsed >= g.t_wait_s:
                self._discard(discard, waited, "waited")  # eq. (5): discard the occluded points
                return None
            if elapsed >= self._cfg.settle_s:
                # settled at the goal: what no person hides cannot be revealed by waiting
                free_view = waited[~occ.hide(self._cells_xy(waited), g.xy)]
                self._discard(discard, free_view, "unrevealed")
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

    def _root_partition(self, src: tuple[int, int]) -> int:
        lab = int(self._labels[src])
        if lab >= 0:
            return lab
        rr, cc = nonzero_rc(self._labels >= 0)
        i = int(np.argmin((rr - src[0]) ** 2 + (cc - src[1]) ** 2))
        return int(self._labels[rr[i], cc[i]])

    def _tree(self, root: int, comp_ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T_G: Dijkstra over the edges of G_P that the robot's component crosses; parent [P] (-1: none)."""
        n = self._n
        crossed = comp_ok[self._border_a] & comp_ok[self._border_b]
        codes = np.unique(self._border_code[crossed])
        ok = np.isin(self._edge_codes, codes)
        i, j, cst = self._edges[ok, 0], self._edges[ok, 1], self._edge_cost_s[ok]
        m = sparse.coo_matrix(
            (np.concatenate([cst, cst]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
        ).tocsr()
        dist, pred = dijkstra(m, directed=True, indices=root, return_predecessors=True)
        parent = np.where(pred >= 0, pred, -1).astype(np.int64)
        return parent, np.isfinite(dist)

    # -- Sec. 7.1.2 / 7.1.3 ------------------------------------------------------------------
    def _select(self, src_rc, idx, reach, rem_flat, comp_ok, discard, speed) -> _Goal | None:
        """Branch, partition and goal (eq. 2-4, Alg. 2) over the partitions with reachable cells."""
        lab = self._labels_flat[idx]
        rem_count = np.bincount(lab, minlength=self._n).astype(np.int64)
        reach_count = np.bincount(lab[reach], minlength=self._n).astype(np.int64)
        root = self._root_partition(src_rc)
        parent, in_tree = self._tree(root, comp_ok)
        for _ in range(self._n + 1):
            if not reach_count.any():
                return None
            branch, costs, p_star = self._select_partition(root, parent, in_tree, rem_count, reach_count)
            goal = self._goal_in_partition(
                p_star, rem_flat, comp_ok, discard, rem_count, reach_count, src_rc, speed, branch, costs
            )
            if goal is not None:
                return goal
        return None

    def _select_partition(self, root, parent, in_tree, rem_count, reach_count):
        cfg = self._cfg
        cm = monitoring_cost(
            visibility_range_m=cfg.visibility_range_m,
            v_max_mps=cfg.v_max_mps,
            unseen_cells=rem_count,
            total_cells=self._cell_counts,
            d_min_m=self._d_min,
            d_max_m=self._d_max,
        )
        has_par = parent >= 0
        step = np.zeros(self._n)
        step[has_par] = (
            np.hypot(*(self._points_xy[has_par] - self._points_xy[parent[has_par]]).T) / cfg.v_max_mps
        )
        ct_b, cm_b = sum_to_root(parent, step), sum_to_root(parent, cm)
        costs = np.where(in_tree & (reach_count > 0), ct_b + cm_b, np.inf)
        direct = (~in_tree) & (reach_count > 0)  # reachable by FMM but not via G_P (should not happen)
        if direct.any():
            d = np.hypot(*(self._points_xy[direct] - self._points_xy[root]).T) / cfg.v_max_mps
            costs[direct] = d + cm[direct] + cm[root]
        end = int(np.argmin(costs))
        if in_tree[end]:
            path = [end]
            while parent[path[-1]] >= 0:
                path.append(int(parent[path[-1]]))
            branch = tuple(reversed(path))
        else:
            branch = (root, end)
        p_star = next(p for p in branch if reach_count[p] > 0)
        return branch, costs, p_star

    # -- Sec. 7.1.4, Alg. 2 ------------------------------------------------------------------
    def _goal_in_partition(
        self, p, rem_flat, comp_ok, discard, rem_count, reach_count, src_rc, speed, branch, costs
    ) -> _Goal | None:
        cfg = self._cfg
        w = self._shape[1]
        box = self._boxes[p]
        sub = rem_flat.reshape(self._shape)[box] & (self._labels[box] == p)
        glab, n_groups = ndimage.label(sub, structure=_EIGHT)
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

    def _cut_off_goal(self, src_rc, rem_flat, comp_ok, discard, speed, dense_areas) -> _Goal | None:
        """Everything left is cut off from the tree: first the groups some reachable pose sees (through
        a gap narrower than the robot), then a lookout on a dense area that blocks the rest."""
        w = self._shape[1]
        glab, n_groups = ndimage.label(rem_flat.reshape(self._shape), structure=_EIGHT)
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
        return self._lookout(src_rc, comp_ok, speed, dense_areas)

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
            p = int(self._labels_flat[best]) if self._labels_flat[best] >= 0 else self._root_partition(src_rc)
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


