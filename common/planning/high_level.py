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
- 7.1.4 goal computation, Alg. 2: x_p when r_v >= d_max(p*) (and x_p is reachable and not tried);
  otherwise p*'s remaining cells are grouped by 8-adjacency, groups below ``min_group_cells`` are
  discarded as noise, the smallest group x* is taken and the goal is the C-space cell nearest to
  the cell of x* with minimum D_r. D_r is computed only here, with a narrow band (see `_travel_time`).
- eq. (5): at the goal, while its target cells remain, wait t_wait = wait_scale * d_max / v_max,
  then discard the occluded target cells and pick a new goal.

Goals are sticky ("kept") while their target cells remain and they stay reachable, unless forced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import skfmm
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from common.cells import nonzero_rc
from common.errors import ConfigError

if TYPE_CHECKING:
    from common.offline.plan import OfflinePlan

_EIGHT = np.ones((3, 3), dtype=bool)
_SOURCE_SEARCH_M = 2.0  # radius searched for a passable source cell when the robot's cell has F = 0
_LOS_BATCH = 4_000_000  # max samples per vectorised line-of-sight batch (memory bound)


@dataclass(frozen=True)
class HighLevelConfig:
    visibility_range_m: float  # r_v, sensor visibility range, metres (required)
    v_max_mps: float = 0.5  # robot maximum linear speed for eq. (3)-(5), m/s
    goal_tolerance_m: float = 0.3  # robot within this distance of the goal has arrived, metres
    min_group_cells: int = 4  # unseen groups smaller than this (cells) are wall-corner noise: discarded
    wait_scale: float = 2.0  # the factor 2 of eq. (5), dimensionless
    static_los_discard: bool = True  # do not wait for cells hidden from the goal in the static map

    def __post_init__(self) -> None:
        for name in ("visibility_range_m", "v_max_mps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"high_level.{name} must be a positive number, got {v!r}")
        for name in ("goal_tolerance_m", "wait_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"high_level.{name} must be a non-negative number, got {v!r}")
        g = self.min_group_cells
        if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 1:
            raise ConfigError(f"high_level.min_group_cells must be an integer >= 1, got {g!r}")
        if not isinstance(self.static_los_discard, bool):
            raise ConfigError(
                f"high_level.static_los_discard must be true or false, got {self.static_los_discard!r}"
            )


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
    goal_kind: str | None = None  # "x_p" (Alg. 2 line 2) or "group" (Alg. 2 lines 4-6)


@dataclass
class _Goal:
    rc: tuple[int, int]
    flat: int
    xy: tuple[float, float]
    partition: int
    kind: str  # "x_p" | "group"
    branch: tuple[int, ...]
    branch_costs: np.ndarray
    box: tuple[slice, slice]  # bbox of the target cells
    target: np.ndarray | None  # bool mask in box for a group goal; None = live partition cells
    wait_start_s: float | None = None
    t_wait_s: float | None = None
    wait_cells: np.ndarray | None = None  # flat indices waited for (eq. 5)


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


def visible_from(
    blocked: np.ndarray, source_rc: tuple[int, int], cells_rc: np.ndarray, *, max_range_cells: float
) -> np.ndarray:
    """Static line of sight from ``source_rc``: bool [M], cell centres within ``max_range_cells``.

    Rays are sampled every half cell on ``blocked`` (vectorised, in batches). With few cells, one ray
    per cell; with many, one ray per cell of the perimeter of the cells' bounding box, marking every
    cell a ray crosses before its first blocked sample (cost ~ perimeter x length, not cells x length).
    """
    cells = np.asarray(cells_rc, dtype=np.int64).reshape(-1, 2)
    out = np.zeros(cells.shape[0], dtype=bool)
    if cells.shape[0] == 0:
        return out
    src = np.asarray(source_rc, dtype=np.int64).reshape(2)
    d = (cells - src).astype(np.float64)
    near = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) <= max_range_cells + 1e-9)
    if near.size == 0:
        return out
    lo, hi = cells[near].min(axis=0), cells[near].max(axis=0)
    n_perim = 2 * int((hi - lo).sum()) + 4
    if near.size <= n_perim:
        _cast(blocked, src, cells[near], max_range_cells, per_cell=out, index=near)
        return out
    r = np.arange(lo[0], hi[0] + 1)
    c = np.arange(lo[1], hi[1] + 1)
    ends = np.unique(
        np.concatenate(
            [
                np.stack([r, np.full_like(r, lo[1])], 1),
                np.stack([r, np.full_like(r, hi[1])], 1),
                np.stack([np.full_like(c, lo[0]), c], 1),
                np.stack([np.full_like(c, hi[0]), c], 1),
            ]
        ),
        axis=0,
    )
    seen = np.zeros((int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)), dtype=bool)
    _cast(blocked, src, ends, max_range_cells, mark=seen, origin=lo)
    out[near] = seen[cells[near, 0] - lo[0], cells[near, 1] - lo[1]]
    return out


def _cast(blocked, src, ends, max_range_cells, *, per_cell=None, index=None, mark=None, origin=None) -> None:
    """Rays src -> ends (cell centres). per_cell[index] = end visible; or mark the cells seen in ``mark``."""
    h, w = blocked.shape
    d = (ends - src).astype(np.float64)
    length = np.hypot(d[:, 0], d[:, 1])
    n_s = math.ceil(float(length.max()) * 2.0) + 2
    t = np.linspace(0.0, 1.0, n_s)
    step = max(1, _LOS_BATCH // n_s)
    r0, c0 = src[0] + 0.5, src[1] + 0.5
    for s in range(0, ends.shape[0], step):
        sl = slice(s, s + step)
        rr = np.clip(np.floor(r0 + d[sl, 0, None] * t), 0, h - 1).astype(np.intp)
        cc = np.clip(np.floor(c0 + d[sl, 1, None] * t), 0, w - 1).astype(np.intp)
        clear = ~blocked[rr, cc]
        if per_cell is not None:
            per_cell[index[sl]] = clear.all(axis=1)
            continue
        ok = np.logical_and.accumulate(clear, axis=1) & (length[sl, None] * t <= max_range_cells + 1e-9)
        mr, mc = rr[ok] - origin[0], cc[ok] - origin[1]
        inside = (mr >= 0) & (mr < mark.shape[0]) & (mc >= 0) & (mc < mark.shape[1])
        mark[mr[inside], mc[inside]] = True


class HighLevelPlanner:
    """Sec. 7.1: tree, branch (eq. 2-4), partition, goal (Alg. 2) and wait (eq. 5), with state."""

    def __init__(self, plan: OfflinePlan, cfg: HighLevelConfig) -> None:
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
        self._cspace_flat = np.asarray(plan.cspace_free, dtype=bool).ravel()
        self._blocked = np.asarray(grid.blocked, dtype=bool)
        self._res = float(grid.resolution_m)
        self._grid = grid
        self._boxes = ndimage.find_objects(self._labels + 1, max_label=self._n)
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
        self._tried = np.zeros(h * w, dtype=bool)  # goal cells already visited (Alg. 2 "not tried")
        self._goal: _Goal | None = None
        self._comp_cache: list | None = None  # [passable, labels, label of the last src, its 2 masks]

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
        """bool [H, W]: goal cells the robot has already reached (read-only copy)."""
        return self._tried.reshape(self._shape).copy()

    def reset(self) -> None:
        self._goal = None
        self._tried[:] = False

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
    ) -> GoalDecision:
        """Run Sec. 7.1 for the robot at ``robot_xy`` (world metres); see the module docstring.

        ``occluders_xy`` (the visible moving obstacles, with ``occluder_radii_m``) decide what the
        eq. (5) wait is for: on arrival, only cells whose line of sight from the goal passes through
        an obstacle are waited for; cells in plain static line of sight with nobody in between
        cannot be revealed by waiting and are discarded at once. None keeps the paper's rule.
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

        passable = speed > 0
        src = self._source_cell(np.asarray(robot_xy, dtype=np.float64).reshape(2), passable)
        if src is None:
            comp_ok = comp_near = np.zeros(h * w, dtype=bool)
        else:
            comp_ok, comp_near = self._component(passable, src)

        # current goal: stickiness, arrival and the eq. (5) wait
        g = self._goal
        if g is not None and (force or src is None or not comp_ok[g.flat]):
            g = None
        if g is not None:
            tgt = self._target_flat(g, rem)
            if tgt.size == 0:
                g = None
            elif g.wait_start_s is not None:
                waited = g.wait_cells[rem_flat[g.wait_cells]]
                if waited.size == 0:
                    g = None
                elif now_s - g.wait_start_s >= g.t_wait_s:
                    discard[waited] = True  # eq. (5): discard the occluded points
                    g = None
                else:
                    self._goal = g
                    return self._decision(g, "waiting", rem_flat, comp_near, discard)
            elif math.hypot(robot_xy[0] - g.xy[0], robot_xy[1] - g.xy[1]) <= self._cfg.goal_tolerance_m:
                self._tried[g.flat] = True
                if self._cfg.static_los_discard:
                    rc = np.stack(np.divmod(tgt, w), axis=1)
                    vis = tgt[
                        visible_from(
                            self._blocked, g.rc, rc, max_range_cells=self._cfg.visibility_range_m / self._res
                        )
                    ]
                else:
                    vis = tgt
                if vis.size and occluders_xy is not None:
                    occl = _occluded(
                        self._cells_xy(vis), g.xy, np.asarray(occluders_xy, dtype=np.float64).reshape(-1, 2),
                        np.asarray(occluder_radii_m, dtype=np.float64).reshape(-1),
                    )
                    discard[vis[~occl]] = True
                    vis = vis[occl]
                if vis.size:
                    g.wait_start_s = float(now_s)
                    g.t_wait_s = self._cfg.wait_scale * float(self._d_max[g.partition]) / self._cfg.v_max_mps
                    g.wait_cells = vis
                    self._goal = g
                    return self._decision(g, "waiting", rem_flat, comp_near, discard)
                g = None  # nothing left here that waiting can reveal: re-select (goal now tried)
            else:
                self._goal = g
                return self._decision(g, "kept", rem_flat, comp_near, discard)
        self._goal = None
        rem_flat &= ~discard

        if not rem_flat.any():
            return self._empty("complete", 0, discard)
        idx = np.flatnonzero(rem_flat)
        reach = comp_near[idx]
        blocked_cells = int(idx.size - np.count_nonzero(reach))
        if src is None or not reach.any():
            return self._empty("none_reachable", blocked_cells, discard)
        lab = self._labels_flat[idx]
        rem_count = np.bincount(lab, minlength=self._n).astype(np.int64)
        reach_count = np.bincount(lab[reach], minlength=self._n).astype(np.int64)

        root = self._root_partition(src)
        parent, in_tree = self._tree(root, comp_ok)
        src_rc = (int(src[0]), int(src[1]))
        for _ in range(self._n + 1):
            if not reach_count.any():
                break
            branch, costs, p_star = self._select_partition(root, parent, in_tree, rem_count, reach_count)
            goal = self._goal_in_partition(
                p_star, rem_flat, comp_ok, discard, rem_count, reach_count, src_rc, speed, branch, costs
            )
            if goal is not None:
                self._goal = goal
                return self._decision(goal, "new", rem_flat, comp_near, discard)
        if not rem_flat.any():
            return self._empty("complete", 0, discard)
        idx = np.flatnonzero(rem_flat)
        return self._empty(
            "none_reachable", int(idx.size - np.count_nonzero(comp_near[idx])), discard
        )

    # -- Sec. 7.1.1 ------------------------------------------------------------------------
    def _component(self, passable: np.ndarray, src: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """bool [H*W] (read-only) x 2: the 4-connected component of ``passable`` holding ``src``, and
        for every cell whether its nearest C-space cell (``nearest_cspace_rc``) is in it.

        The labelling is kept with the ``passable`` it was made for and reused while the passable set
        is the same (no dynamic obstacle moved): the same component, without a full-map label.
        """
        c = getattr(self, "_comp_cache", None)  # absent in planners pickled before it existed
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
        ct_b, cm_b = _sum_to_root(parent, step), _sum_to_root(parent, cm)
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
        _h, w = self._shape
        box = self._boxes[p]
        sub_lab = self._labels[box]
        sub = rem_flat.reshape(self._shape)[box] & (sub_lab == p)
        xp_goal = int(self._xp_goal_flat[p])
        if cfg.visibility_range_m >= self._d_max[p] and comp_ok[xp_goal] and not self._tried[xp_goal]:
            ok = True
            if cfg.static_los_discard:
                rr, cc = nonzero_rc(sub)
                cells = np.stack([rr + box[0].start, cc + box[1].start], axis=1)
                ok = bool(
                    visible_from(
                        self._blocked,
                        divmod(xp_goal, w),
                        cells,
                        max_range_cells=cfg.visibility_range_m / self._res,
                    ).any()
                )
                if not ok:
                    self._tried[xp_goal] = True  # x_p cannot see any of them: use the groups
            if ok:
                return self._make_goal(xp_goal, p, "x_p", branch, costs, box, None)
        glab, n_groups = ndimage.label(sub, structure=_EIGHT)
        rr, cc = nonzero_rc(sub)
        flat = (rr + box[0].start) * w + (cc + box[1].start)
        gid = glab[rr, cc]
        sizes = np.bincount(gid, minlength=n_groups + 1)
        near = self._near_flat[flat]
        reach = comp_ok[near]
        elig = reach & ~self._tried[near]
        n_reach = np.bincount(gid[reach], minlength=n_groups + 1)
        n_elig = np.bincount(gid[elig], minlength=n_groups + 1)
        # small groups: noise (all cells); groups whose every reachable standpoint was already tried:
        # their reachable cells cannot be seen from where the robot can stand (unreachable ones stay)
        small = sizes < cfg.min_group_cells
        exhausted = (n_reach > 0) & (n_elig == 0)
        drop_group = small | exhausted
        drop_group[0] = False
        drop = small[gid] | (exhausted[gid] & reach)
        if drop.any():
            dropped = flat[drop]
            discard[dropped] = True
            rem_flat[dropped] = False
            lab = self._labels_flat[dropped]
            rem_count -= np.bincount(lab, minlength=self._n)
            reach_count -= np.bincount(lab[reach[drop]], minlength=self._n)
        good = np.flatnonzero((n_elig > 0) & ~drop_group)
        if good.size == 0:
            reach_count[p] = 0  # every reachable cell of p is dropped; unreachable ones stay blocked
            return None
        g_star = int(good[np.argmin(sizes[good])])
        cand = near[(gid == g_star) & elig]
        cand = np.unique(cand)
        best = self._nearest_by_travel_time(src_rc, cand, speed)
        target = glab == g_star
        return self._make_goal(best, p, "group", branch, costs, box, target)

    def _nearest_by_travel_time(
        self, src_rc: tuple[int, int], cand_flat: np.ndarray, speed: np.ndarray
    ) -> int:
        """Alg. 2 line 6: the candidate cell of minimum D_r (FMM from the robot over ``speed``)."""
        if cand_flat.size == 1:
            return int(cand_flat[0])
        t = _travel_time(speed, src_rc, cand_flat, resolution_m=self._res)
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


def source_cell(grid: Any, robot_xy: np.ndarray, passable: np.ndarray) -> tuple[int, int] | None:
    """The robot's cell, or the nearest passable cell within 2 m when the robot's cell has F = 0."""
    h, w = passable.shape
    rc = grid.cells_from_points(np.asarray(robot_xy, dtype=np.float64).reshape(1, 2))[0]
    r, c = int(np.clip(rc[0], 0, h - 1)), int(np.clip(rc[1], 0, w - 1))
    if passable[r, c]:
        return (r, c)
    k = max(1, math.ceil(_SOURCE_SEARCH_M / float(grid.resolution_m)))
    r0, r1, c0, c1 = max(0, r - k), min(h, r + k + 1), max(0, c - k), min(w, c + k + 1)
    rr, cc = nonzero_rc(passable[r0:r1, c0:c1])
    if rr.size == 0:
        return None
    i = int(np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2))
    return (int(rr[i] + r0), int(cc[i] + c0))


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


def _occluded(cells_xy: np.ndarray, eye_xy, occ_xy: np.ndarray, occ_r: np.ndarray) -> np.ndarray:
    """For each cell, whether the segment eye -> cell passes within an occluder's radius."""
    if occ_xy.shape[0] == 0 or cells_xy.shape[0] == 0:
        return np.zeros(cells_xy.shape[0], dtype=bool)
    eye = np.asarray(eye_xy, dtype=np.float64).reshape(1, 1, 2)
    d = cells_xy[:, None, :] - eye  # [K, 1, 2]
    q = occ_xy[None, :, :] - eye  # [1, M, 2]
    t = np.clip((q * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)  # [K, M]
    closest = eye + t[..., None] * d
    dist = np.hypot(*(closest - occ_xy[None, :, :]).transpose(2, 0, 1))
    return (dist <= occ_r[None, :]).any(axis=1)


def _sum_to_root(parent: np.ndarray, value: np.ndarray) -> np.ndarray:
    """Per node, the sum of ``value`` over the node and all its tree ancestors (pointer jumping)."""
    acc = np.asarray(value, dtype=np.float64).copy()
    p = parent.copy()
    while True:
        has = p >= 0
        if not has.any():
            return acc
        new_acc = acc.copy()
        new_acc[has] += acc[p[has]]
        new_p = p.copy()
        new_p[has] = p[p[has]]
        acc, p = new_acc, new_p


def _travel_time(
    speed: np.ndarray, src_rc: tuple[int, int], cand_flat: np.ndarray, *, resolution_m: float
) -> np.ndarray:
    """D_r (``skfmm.travel_time``, dx = resolution, F <= 0 masked) at ``cand_flat``; inf where not reached.

    Narrow band that grows: a cell with D_r < t is at most t * max(F) metres from the robot, so the FMM
    runs on the window of that radius with ``narrow = t`` and is exact for every cell it reaches. t
    starts at 2x the straight-line time to the nearest candidate at the mean speed and doubles until a
    candidate is reached (on the whole map, still banded, once the window would cover half of it;
    without band if that band reaches none). Candidates beyond the band come back inf: only the
    nearest one is exact, which is all `plan_goal` reads (an argmin).
    """
    h, w = speed.shape
    cr, cc = np.divmod(cand_flat, w)
    pos = speed > 0
    f_max = float(speed.max())
    f_mean = float(speed[pos].mean())
    d0 = float(np.min(np.hypot(cr - src_rc[0], cc - src_rc[1]))) * resolution_m
    t = 2.0 * (d0 + 2.0 * resolution_m) / f_mean
    while True:
        rad = math.ceil(t * f_max / resolution_m) + 2
        r0, r1 = max(0, src_rc[0] - rad), min(h, src_rc[0] + rad + 1)
        c0, c1 = max(0, src_rc[1] - rad), min(w, src_rc[1] + rad + 1)
        full = (r1 - r0) * (c1 - c0) >= 0.5 * h * w
        if full:
            r0, r1, c0, c1 = 0, h, 0, w
        sp = np.ascontiguousarray(speed[r0:r1, c0:c1])  # skfmm misreads non-contiguous views
        phi = np.ones(sp.shape)
        phi[src_rc[0] - r0, src_rc[1] - c0] = 0.0
        phi = np.ma.MaskedArray(phi, sp <= 0)
        box = (r0, r1, c0, c1)
        # banded on the whole map too: the nearest candidate within the band has its exact D_r and
        # every other is farther (a whole-map run cost 200 ms on `large`); none within: no band
        out = _at_cells(skfmm.travel_time(phi, sp, dx=resolution_m, narrow=t), box, cr, cc)
        if np.isfinite(out).any():
            return out
        if full:
            return _at_cells(skfmm.travel_time(phi, sp, dx=resolution_m, narrow=0.0), box, cr, cc)
        t *= 2.0


def _at_cells(
    T: np.ma.MaskedArray, box: tuple[int, int, int, int], cr: np.ndarray, cc: np.ndarray
) -> np.ndarray:
    """T (computed on map rows r0:r1, cols c0:c1) at the map cells (cr, cc); inf outside or masked."""
    r0, r1, c0, c1 = box
    out = np.full(cr.shape, np.inf)
    inside = (cr >= r0) & (cr < r1) & (cc >= c0) & (cc < c1)
    if inside.any():
        vals = T[cr[inside] - r0, cc[inside] - c0]
        data = np.ma.getdata(vals).astype(np.float64)
        data[np.ma.getmaskarray(vals)] = np.inf
        out[inside] = data
    return out
