"""Social-navigation metrics from the simulator's truth (issue 19), accumulated per step by the
simulator side (`sim_side`) and written to summary.json.

- personal / intimate space (HuNavSim's evaluator, `hunav_evaluator/hunav_metrics.py`): the
  distance from the robot's centre to the nearest person's centre minus the robot radius; the step
  counts as *intimate* when it is < 0.45 m and as *personal* when it is in [0.45, 1.2) m (HuNavSim's
  bands, which it reports as a share of the time; here in seconds and as that share);
- time to collision: robot disc (R) and person disc (``PERSON_RADIUS_M``, the half diagonal of the
  0.5 x 0.35 m person) moving at their velocities of the last step; the first t >= 0 with
  |p + u t| = R + r (0 when they already overlap and close in; none when they do not close in);
  the minimum over the mission;
- at a collision with a person: the robot's and that person's speeds over the last step, the share
  of the closing speed along the line of centres that is the person's, and who moved into whom
  ("person" when that share is > 1/2, "robot" when < 1/2, "both" at exactly 1/2).
"""

from __future__ import annotations

import math

import numpy as np

INTIMATE_M = 0.45  # HuNavSim: intimate space, metres from the robot's edge to the person's centre
PERSONAL_M = 1.2  # HuNavSim: personal space (from 0.45 m on)
PERSON_RADIUS_M = 0.5 * math.hypot(0.5, 0.35)  # the simulated person's half diagonal, metres


def edge_distances_m(robot_xy: np.ndarray, radius_m: float, people_xy: np.ndarray) -> np.ndarray:
    """HuNavSim's distance (N,): robot centre to each person's centre, minus the robot radius."""
    p = np.asarray(people_xy, dtype=np.float64).reshape(-1, 2)
    return np.hypot(p[:, 0] - robot_xy[0], p[:, 1] - robot_xy[1]) - radius_m


def space_of(distance_m: float) -> str | None:
    """"intimate", "personal" or None for HuNavSim's distance to the nearest person."""
    if distance_m < INTIMATE_M:
        return "intimate"
    if distance_m < PERSONAL_M:
        return "personal"
    return None


def time_to_collision_s(
    robot_xy: np.ndarray, robot_v_xy: np.ndarray, radius_m: float, people_xy: np.ndarray,
    people_v_xy: np.ndarray, person_radius_m: float = PERSON_RADIUS_M,
) -> np.ndarray:
    """TTC (N,) of constant-velocity discs: 0 when overlapping and closing in, inf when never."""
    p = np.asarray(people_xy, dtype=np.float64).reshape(-1, 2) - robot_xy
    u = np.asarray(people_v_xy, dtype=np.float64).reshape(-1, 2) - robot_v_xy
    rr = radius_m + person_radius_m
    a = (u * u).sum(axis=1)
    b = 2.0 * (p * u).sum(axis=1)
    c = (p * p).sum(axis=1) - rr * rr
    out = np.full(p.shape[0], np.inf)
    closing = b < 0.0
    out[closing & (c <= 0.0)] = 0.0
    disc = b * b - 4.0 * a * c
    hit = closing & (c > 0.0) & (disc >= 0.0) & (a > 0.0)
    out[hit] = (-b[hit] - np.sqrt(disc[hit])) / (2.0 * a[hit])
    return out


def collision_report(
    robot_xy: np.ndarray, robot_v_xy: np.ndarray, person_xy: np.ndarray, person_v_xy: np.ndarray
) -> dict:
    """Speeds at contact and who moved into whom (module docstring)."""
    n = np.asarray(person_xy, dtype=np.float64) - robot_xy
    dist = float(np.hypot(*n))
    n = n / dist if dist > 0 else np.zeros(2)
    robot_in = max(float(np.dot(robot_v_xy, n)), 0.0)  # robot towards the person
    person_in = max(float(-np.dot(person_v_xy, n)), 0.0)  # person towards the robot
    total = robot_in + person_in
    share = person_in / total if total > 0 else None
    mover = None if share is None else "person" if share > 0.5 else "robot" if share < 0.5 else "both"
    return {
        "collision_robot_speed_mps": round(float(np.hypot(*robot_v_xy)), 4),
        "collision_person_speed_mps": round(float(np.hypot(*person_v_xy)), 4),
        "collision_person_share": None if share is None else round(share, 4),
        "collision_mover": mover,
    }
