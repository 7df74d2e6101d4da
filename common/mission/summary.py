"""The mission summary (metrics of Sec. 8.1.4) written as `summary.json`.

Built the same way by the in-process runner and by `mada up`, from the simulator's truth
metrics, the planner's last status and the planning times reported on its status messages.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common import messages as m
from common.mission.sim_side import SimulationSide

COLLISION_FIELDS = ("collision_robot_speed_mps", "collision_person_speed_mps", "collision_person_share",
                    "collision_mover")  # None unless the mission ended on a person

# Fields that measure this machine, not the mission: excluded when comparing two runs.
TIMING_FIELDS = ("wall_time_s", "planning_ms", "offline_s", "realtime_factor")


def percentiles_ms(samples_ms: Sequence[float]) -> dict[str, float]:
    if len(samples_ms) == 0:
        return {"p50": 0.0, "p95": 0.0, "max": 0.0, "count": 0}
    a = np.asarray(samples_ms, dtype=np.float64)
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p95": round(float(np.percentile(a, 95)), 3),
        "max": round(float(a.max()), 3),
        "count": int(a.size),
    }


def build_summary(
    side: SimulationSide, *, planning_ms: Sequence[float], wall_time_s: float, strategy: str, mission_id: str
) -> dict:
    setup, cfg = side.setup, side.setup.cfg
    status = side.last_status
    met = side.metrics
    clear = np.asarray(met.clearances_m, dtype=np.float64)
    mission_time_s = side.sim.time_s
    summary = {
        "mission_id": mission_id,
        "map": setup.scenario.name,
        "strategy": strategy,
        "follower": cfg.follower,
        "seed": cfg.seed,
        "obstacles": setup.n_people,
        "obstacle_speed": cfg.obstacle_speed,
        "o_th": cfg.o_th,
        "safety_factor": cfg.safety_factor,
        "memory_mode": cfg.memory_mode,
        "projection_s": cfg.projection_s,
        "safety_layer": cfg.safety_layer,
        "crowd": cfg.crowd,
        "attentiveness": cfg.attentiveness,
        "visibility_range_m": setup.visibility_range_m,
        "end_reason": side.end_reason or "stopped",
        "monitored_ratio": round(float(status.monitored_ratio), 6) if status is not None else 0.0,
        # target cells the planner gave up on, by reason (common.messages.DISCARD_REASONS)
        "discarded_cells": dict(
            zip(m.DISCARD_REASONS, (int(v) for v in status.discarded_cells), strict=True)
        ) if status is not None else dict.fromkeys(m.DISCARD_REASONS, 0),
        "collided": side.end_reason == "collision",
        "collision_with": side.collision_with,
        "path_length_m": round(side.metrics.path_length_m, 4),
        "mission_time_s": round(mission_time_s, 3),
        "min_obstacle_distance_m": _finite_or_none(clear.min() if clear.size else math.inf),
        "mean_obstacle_distance_m": _finite_or_none(clear.mean() if clear.size else math.inf),
        # social metrics (common.mission.social_metrics): HuNavSim's spaces, time to collision, and
        # at a collision with a person the speeds at contact and who moved into whom
        "time_personal_space_s": round(met.personal_s, 3),
        "time_intimate_space_s": round(met.intimate_s, 3),
        "personal_space_share": round(met.personal_s / mission_time_s, 4) if mission_time_s > 0 else 0.0,
        "intimate_space_share": round(met.intimate_s / mission_time_s, 4) if mission_time_s > 0 else 0.0,
        "min_ttc_s": _finite_or_none(met.min_ttc_s),
        **(met.collision or dict.fromkeys(COLLISION_FIELDS)),
        "planning_ms": percentiles_ms(planning_ms),
        "steps": side.sim.step_index,
        "target_cells": setup.target_count,
        "partitions": int(setup.plan.partitions.points_xy.shape[0]),
        "offline_s": round(setup.offline_s, 4),
        "wall_time_s": round(wall_time_s, 3),
        "realtime_factor": round(mission_time_s / wall_time_s, 2) if wall_time_s > 0 else None,
    }
    return summary


def comparable(summary: dict) -> dict:
    """The summary without the fields that measure the machine (for same-seed comparisons)."""
    return {k: v for k, v in summary.items() if k not in TIMING_FIELDS and k != "mission_id"}


def _finite_or_none(value: float) -> float | None:
    return round(float(value), 4) if math.isfinite(value) else None
