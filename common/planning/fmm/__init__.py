"""FMM travel time and paths (paper Sec. 7.1 D_r, Sec. 7.2.2 the low-level path), one idea per module:

- `travel_time`: T over a velocity map with scikit-fmm (the one call of ``skfmm.travel_time``);
- `band`: a narrow band that grows (`grow_band`), the banded loop of every planner;
- `descent`: the descent of T from the robot to the goal;
- `window`: the low-level plan in one window (banded front + descent, exactness checks);
- `front_cache`: the front kept for the next plan to the same goal (`FrontCache`, owned by the planner);
- `corridor`: the coarse corridor of fresh fronts on big windows (the one approximation, off by default);
- `plan`: `plan_path`, which puts them together.
"""

from common.planning.fmm.corridor import corridor_mask
from common.planning.fmm.descent import descend_path
from common.planning.fmm.front_cache import FrontCache
from common.planning.fmm.plan import PathPlan, plan_path
from common.planning.fmm.travel_time import travel_time

__all__ = ["FrontCache", "PathPlan", "corridor_mask", "descend_path", "plan_path", "travel_time"]
