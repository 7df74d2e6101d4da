"""Monitoring coverage against what can be seen at all (issue 16's check on maps nobody tuned on).

For each map, a mission with no people runs in process; then every target cell the robot did not
observe is tested: can some C-space cell in the robot's static reach see it (the planner's own
visibility model, `common.planning.standpoints.Viewsheds`, range r_v)? The observable share is
observed / (target - unobservable).

    .venv/bin/python tools/coverage_check.py ../shared/maps/depot.yaml ../shared/maps/tb3_sandbox.yaml
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from scipy import ndimage

from common.cells import nonzero_rc
from common.mission.config import MissionConfig
from common.mission.runner import run_mission
from common.planning.standpoints import StandpointConfig, Viewsheds


def unobservable_count(result) -> tuple[int, int]:
    """(unobservable, unseen) target cells at the end of ``result``'s mission."""
    setup = result.setup
    plan = setup.plan
    obs = result.planner.observed
    unseen = obs.target & ~obs.observed
    comp, _ = ndimage.label(plan.cspace_free)
    start_rc = plan.grid.cells_from_points(np.asarray(setup.start.xy).reshape(1, 2))[0]
    near = plan.nearest_cspace_rc[int(start_rc[0]), int(start_rc[1])]
    reach = comp == comp[int(near[0]), int(near[1])]
    views = Viewsheds(plan.grid, visibility_range_m=setup.visibility_range_m, cfg=StandpointConfig())
    rr, cc = nonzero_rc(unseen)
    k = int(np.ceil(setup.visibility_range_m / plan.grid.resolution_m)) + 1
    h, w = reach.shape
    hidden = 0
    for r, c in zip(rr.tolist(), cc.tolist(), strict=True):
        r0, r1, c0, c1 = max(0, r - k), min(h, r + k + 1), max(0, c - k), min(w, c + k + 1)
        wr, wc = nonzero_rc(reach[r0:r1, c0:c1])
        cand = np.stack([wr + r0, wc + c0], axis=1)
        if cand.shape[0] == 0 or not views.region((r, c)).contains_cells(cand).any():
            hidden += 1
    return hidden, int(rr.size)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("maps", nargs="+", help="scenario names, .toml scenarios or .yaml maps")
    ap.add_argument("--max-time", type=float, default=1200.0, help="mission time limit, s")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for name in args.maps:
        res = run_mission(MissionConfig(map=name, obstacles=0, seed=args.seed, max_time_s=args.max_time))
        s = res.summary
        hidden, unseen = unobservable_count(res)
        target = int(s["target_cells"])
        observed = target - unseen
        row = {
            "map": name,
            "end_reason": s["end_reason"],
            "mission_time_s": s["mission_time_s"],
            "monitored_ratio": s["monitored_ratio"],
            "observable_cells": target - hidden,
            "monitored_of_observable": round(observed / max(target - hidden, 1), 4),
            "discarded_cells": s["discarded_cells"],
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
