"""Where a MADA mission's goals and stops are, and how long the robot is near people (README.md).

    PYTHONPATH=. .venv/bin/python docs/results/session14/exposure.py OUT.jsonl fast 10 0,1,2,3,4,5,6,7,8,9

Per mission on `small` (people's speed, count, seeds as given; 600 s): the goals' clearance to the
static map (d_so, median), the time standing (|v| < 0.02 m/s) and standing where d_so > 0.6 m (the
open floor), and the time in a person's personal space (the summary's).
"""

from __future__ import annotations

import json
import sys
from multiprocessing import Pool

import numpy as np


class _Goals:
    def __init__(self) -> None:
        self.goals: list[tuple[float, float]] = []
        self.v: list[float] = []
        self._last = None

    def on_setup(self, setup, mission_id) -> None:
        pass

    def on_step(self, rec) -> None:
        g = rec.planner.goal
        key = (g.x_m, g.y_m, g.has_goal)
        if g.has_goal and key != self._last:
            self.goals.append((g.x_m, g.y_m))
        self._last = key
        self.v.append(abs(rec.cmd.v_mps))

    def on_end(self, summary, side) -> None:
        pass


def run(args: tuple[int, str, int]) -> dict:
    from common.mission.config import MissionConfig
    from common.mission.runner import run_mission

    seed, speed, people = args
    obs = _Goals()
    cfg = MissionConfig(map="small", obstacles=people, obstacle_speed=speed, seed=seed, max_time_s=600.0)
    r = run_mission(cfg, observers=(obs,))
    plan = r.setup.plan
    goals = np.asarray(obs.goals).reshape(-1, 2)
    goal_dso = plan.d_so_m[tuple(plan.grid.cells_from_points(goals).T)] if goals.size else np.zeros(0)
    robot_dso = plan.d_so_m[tuple(plan.grid.cells_from_points(r.trajectory[1:, 1:3]).T)]
    v = np.asarray(obs.v)
    n = min(v.size, robot_dso.size)
    stand = v[:n] < 0.02
    s = r.summary
    return {
        "seed": seed, "end": s["end_reason"], "t": s["mission_time_s"], "goals": int(goal_dso.size),
        "goal_dso_median": round(float(np.median(goal_dso)), 3) if goal_dso.size else None,
        "stand_s": round(float(stand.sum()) * cfg.dt_s, 1),
        "stand_open_s": round(float((stand & (robot_dso[:n] > 0.6)).sum()) * cfg.dt_s, 1),
        "personal_s": s["time_personal_space_s"], "robot_dso_median": round(float(np.median(robot_dso)), 3),
    }


def main(argv: list[str]) -> int:
    out, speed, people, seeds = argv[0], argv[1], int(argv[2]), [int(x) for x in argv[3].split(",")]
    with Pool(2) as pool, open(out, "w") as f:
        for row in pool.imap(run, [(s, speed, people) for s in seeds]):
            f.write(json.dumps(row) + "\n")
            f.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
