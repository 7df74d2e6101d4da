"""The dynamic-area memory as plain data (services/runtime/checkpoint.py): what `DynamicAreaBuilder` keeps.

The builder's memory between cycles is its per-track hulls, the forgetting cuts of memory mode
(iii) and the hidden marks of mode (ii); the rest of what it holds are pure caches.
"""

from __future__ import annotations

import numpy as np

from common import state_codec as sc
from common.perception.dynamic_areas import DynamicAreaBuilder, ObstacleSet, _TrackGeom


def builder_state(b: DynamicAreaBuilder) -> dict:
    """The per-track hulls, the forgetting cuts (mode iii) and hidden marks (mode ii), the cycle.

    Not kept: the rasters, the merge memo and each hull's buffered polygon, pure caches that the
    next `update` rebuilds from the same inputs (the same values), and the last cycle's outputs.
    """
    return {
        "cycle": b._cycle,
        "geom": [[tid, g.first_stamp, g.cut_stamp, g.n, g.hull_xy] for tid, g in b._geom.items()],
        "cut": [[tid, cut] for tid, cut in b._cut.items()],
        "hidden": [[tid, rev, cut] for tid, (rev, cut) in b._hidden.items()],
    }


def restore_builder(b: DynamicAreaBuilder, state: dict, where: str = "dynamic_areas") -> None:
    """Back to a `state` of a builder of the same grid and config."""
    cycle = sc.integer(state, "cycle", where)
    geom: dict[int, _TrackGeom] = {}
    for row in sc.sequence(state, "geom", where):
        ok = (isinstance(row, list) and len(row) == 5 and type(row[0]) is int and type(row[3]) is int
              and all(type(v) in (int, float) for v in row[1:3]))
        if not ok:
            raise sc.StateError(f"{where}.geom: expected [[track, first, cut, n, hull], ...]")
        hull = sc.array({"hull": row[4]}, "hull", f"{where}.geom[{row[0]}]", np.float64, (None, 2))
        geom[row[0]] = _TrackGeom(float(row[1]), float(row[2]), row[3], hull)
    cut = {}
    for row in sc.sequence(state, "cut", where):
        if not (isinstance(row, list) and len(row) == 2 and type(row[0]) is int
                and type(row[1]) in (int, float)):
            raise sc.StateError(f"{where}.cut: expected [[track, stamp], ...]")
        cut[row[0]] = float(row[1])
    hidden = {}
    for row in sc.sequence(state, "hidden", where):
        ok = (isinstance(row, list) and len(row) == 3 and type(row[0]) is int and type(row[1]) is int
              and type(row[2]) in (int, float))
        if not ok:
            raise sc.StateError(f"{where}.hidden: expected [[track, revision, cut], ...]")
        hidden[row[0]] = (row[1], float(row[2]))
    b._geom, b._cut, b._hidden, b._cycle = geom, cut, hidden, cycle
    b._raster, b._raster_obj, b._merge_memo = {}, {}, None
    b.hidden_areas, b.obstacles, b.forgotten_track_ids = (), ObstacleSet.empty(), ()
