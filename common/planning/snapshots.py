"""The planning side's state as plain data (services/runtime/checkpoint.py): high-level planner, goals,
fronts.

`HighLevelPlanner.state` and the goals' layouts are written here, beside each other (the strategies'
``state`` sits with each strategy, `FrontCache.state` with the front). Everything the
offline plan gives (partitions, tree, viewsheds, static speeds) is rebuilt from the set-up, not
stored; pure caches (the component labelling, the last velocity map, partition cell lists) are left
out and rebuilt by the next call from the same inputs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from common import state_codec as sc
from common.messages import DISCARD_REASONS
from common.planning.goals import GoalDecision, _Goal

GOAL_KINDS = ("x_p", "group", "lookout")
REASONS = ("new", "kept", "waiting", "none_reachable", "complete")


def _ints(v: Any, where: str, n: int | None = None) -> tuple[int, ...]:
    if not (isinstance(v, list) and all(type(x) is int for x in v) and (n is None or len(v) == n)):
        raise sc.StateError(f"{where}: expected {n or 'a list of'} integers")
    return tuple(v)


def _floats(v: Any, where: str, n: int) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) == n and all(type(x) in (int, float) for x in v)):
        raise sc.StateError(f"{where}: expected {n} numbers")
    return tuple(float(x) for x in v)


# -- Alg. 2's tried discs -----------------------------------------------------------------------
def restore_mask(tried: Any, state: dict, key: str, where: str) -> None:
    tried.flat[:] = sc.array(state, key, where, np.bool_, tried.flat.shape)


# -- the high-level planner's goal (`_Goal`) ------------------------------------------------------
def goal_state(g: _Goal | None) -> dict | None:
    if g is None:
        return None
    return {"rc": g.rc, "flat": g.flat, "xy": g.xy, "partition": g.partition, "kind": g.kind,
            "branch": g.branch, "branch_costs": g.branch_costs,
            "box": [[g.box[0].start, g.box[0].stop], [g.box[1].start, g.box[1].stop]],
            "target": g.target, "wait_start_s": g.wait_start_s, "t_wait_s": g.t_wait_s,
            "wait_cells": g.wait_cells, "area_id": g.area_id, "xp_flat": g.xp_flat, "settled": g.settled}


def restore_goal(state: Any, where: str, shape: tuple[int, int]) -> _Goal | None:
    if state is None:
        return None
    h, w = shape
    box = sc.sequence(state, "box", where)
    if not (len(box) == 2 and all(isinstance(b, list) and len(b) == 2 for b in box)):
        raise sc.StateError(f"{where}.box: expected [[row0, row1], [col0, col1]]")
    (r0, r1), (c0, c1) = _ints(box[0], f"{where}.box", 2), _ints(box[1], f"{where}.box", 2)
    if not (0 <= r0 <= r1 <= h and 0 <= c0 <= c1 <= w):
        raise sc.StateError(f"{where}.box: outside the map")
    target = sc.opt_array(state, "target", where, np.bool_, 2)
    flat = sc.integer(state, "flat", where)
    wait = sc.opt_array(state, "wait_cells", where, np.int64, 1)
    if not 0 <= flat < h * w or (wait is not None and wait.size and (wait.min() < 0 or wait.max() >= h * w)):
        raise sc.StateError(f"{where}: a cell outside the map")
    return _Goal(
        rc=_ints(state.get("rc"), f"{where}.rc", 2), flat=flat,
        xy=_floats(state.get("xy"), f"{where}.xy", 2), partition=sc.integer(state, "partition", where),
        kind=sc.text(state, "kind", where, choices=GOAL_KINDS),
        branch=_ints(sc.sequence(state, "branch", where), f"{where}.branch"),
        branch_costs=sc.opt_array(state, "branch_costs", where, np.float64, 1),
        box=(slice(r0, r1), slice(c0, c1)), target=target,
        wait_start_s=sc.opt_number(state, "wait_start_s", where),
        t_wait_s=sc.opt_number(state, "t_wait_s", where), wait_cells=wait,
        area_id=sc.integer(state, "area_id", where), xp_flat=sc.integer(state, "xp_flat", where),
        settled=sc.boolean(state, "settled", where),
    )


# -- the high-level planner ---------------------------------------------------------------------
def high_level_state(hl: Any) -> dict:
    return {
        "tried": hl._tried.flat.copy(), "lookouts": hl._lookouts.flat.copy(), "looked": sorted(hl._looked),
        "look_ended_s": hl._look_ended_s, "static_reach": hl._static_reach, "goal": goal_state(hl._goal),
        "last_tour": list(hl._last_tour), "discarded_cells": dict(hl.discarded_cells),
    }


def restore_high_level(hl: Any, state: dict, where: str = "high_level") -> None:
    shape = hl._shape
    n = shape[0] * shape[1]
    looked = _ints(sc.sequence(state, "looked", where), f"{where}.looked")
    tour = _ints(sc.sequence(state, "last_tour", where), f"{where}.last_tour")
    counts = sc.mapping(state, "discarded_cells", where)
    if set(counts) != set(DISCARD_REASONS) or not all(type(v) is int for v in counts.values()):
        raise sc.StateError(f"{where}.discarded_cells: expected a count for each of {list(DISCARD_REASONS)}")
    reach = sc.opt_array(state, "static_reach", where, np.bool_, (n,))
    goal = restore_goal(state.get("goal"), f"{where}.goal", shape)
    look_ended = sc.opt_number(state, "look_ended_s", where)
    restore_mask(hl._tried, state, "tried", where)
    restore_mask(hl._lookouts, state, "lookouts", where)
    if reach is not None:
        reach.setflags(write=False)
    hl._looked, hl._last_tour, hl._look_ended_s = set(looked), tour, look_ended
    hl._static_reach, hl._goal, hl._comp_cache = reach, goal, None
    hl.discarded_cells = {r: counts[r] for r in DISCARD_REASONS}


# -- the planner stage's last decision (`GoalDecision`) -------------------------------------------
def decision_state(d: GoalDecision | None) -> dict | None:
    if d is None:
        return None
    return {"goal_xy": d.goal_xy, "goal_rc": d.goal_rc, "partition": d.partition, "branch": d.branch,
            "branch_costs": d.branch_costs, "reason": d.reason, "discard_mask": d.discard_mask,
            "blocked_cells": d.blocked_cells, "t_wait_s": d.t_wait_s, "goal_kind": d.goal_kind}


def restore_decision(state: Any, where: str, shape: tuple[int, int]) -> GoalDecision | None:
    if state is None:
        return None
    xy, rc = state.get("goal_xy") if isinstance(state, dict) else None, None
    if xy is not None:
        xy = _floats(xy, f"{where}.goal_xy", 2)
    if sc.sequence(state, "goal_rc", where, opt=True) is not None:
        rc = _ints(state["goal_rc"], f"{where}.goal_rc", 2)
    return GoalDecision(
        goal_xy=xy, goal_rc=rc, partition=sc.integer(state, "partition", where, opt=True),
        branch=_ints(sc.sequence(state, "branch", where), f"{where}.branch"),
        branch_costs=sc.opt_array(state, "branch_costs", where, np.float64, 1),
        reason=sc.text(state, "reason", where, choices=REASONS),
        discard_mask=sc.opt_array(state, "discard_mask", where, np.bool_, shape),
        blocked_cells=sc.integer(state, "blocked_cells", where),
        t_wait_s=sc.opt_number(state, "t_wait_s", where),
        goal_kind=sc.text(state, "goal_kind", where, opt=True, choices=(*GOAL_KINDS, "frontier")),
    )
