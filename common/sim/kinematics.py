"""Differential-drive (unicycle) kinematics of the simulated robot and people.

Model (the truth side of the simulation, paper Sec. 8.1; the robot of Sec. 7.2.3):

- state (x, y, yaw) and velocities (v, w); the robot is a disc of radius R;
- a command (v_cmd, w_cmd) is first clipped to the robot's limits,
  ``0 <= v <= v_max`` (no reverse, as the paper's follower never reverses) and
  ``|w| <= w_max``;
- it is then rate-limited over one step dt: ``v`` may rise by at most
  ``accel * dt`` and fall by at most ``brake * dt``; ``w`` may change by at most
  ``alpha * dt``;
- the limited (v, w) is held constant over the step and the pose is integrated
  exactly along the resulting circular arc (a straight segment when w = 0):
  the chord has length ``v dt sinc(w dt / 2)`` and heads along ``yaw + w dt / 2``.

``integrate_arc`` is vectorised and is also used for the people, whose
manoeuvres (Sec. 8.1.2) are arcs of constant (v, w).
"""

from __future__ import annotations

import numpy as np

from common.geometry import wrap_angle_rad
from common.robot import RobotConfig


def limit_command(
    v_cmd_mps: float,
    w_cmd_rps: float,
    *,
    v_now_mps: float,
    w_now_rps: float,
    robot: RobotConfig,
    dt_s: float,
) -> tuple[float, float]:
    """The velocities actually applied over the next step, given a command and the current ones.

    Non-finite commands are treated as 0 (a stop), as a real base would do.
    """
    v_cmd = float(v_cmd_mps) if np.isfinite(v_cmd_mps) else 0.0
    w_cmd = float(w_cmd_rps) if np.isfinite(w_cmd_rps) else 0.0
    v_target = min(max(v_cmd, 0.0), robot.v_max_mps)
    w_target = min(max(w_cmd, -robot.w_max_rps), robot.w_max_rps)
    dv = v_target - v_now_mps
    dv = min(dv, robot.accel_mps2 * dt_s) if dv > 0 else max(dv, -robot.brake_mps2 * dt_s)
    dw_max = robot.alpha_rps2 * dt_s
    dw = min(max(w_target - w_now_rps, -dw_max), dw_max)
    v = min(max(v_now_mps + dv, 0.0), robot.v_max_mps)
    w = min(max(w_now_rps + dw, -robot.w_max_rps), robot.w_max_rps)
    return v, w


def integrate_arc(
    x_m: np.ndarray | float,
    y_m: np.ndarray | float,
    yaw_rad: np.ndarray | float,
    v_mps: np.ndarray | float,
    w_rps: np.ndarray | float,
    dt_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact unicycle motion for constant (v, w) over dt; element-wise over arrays.

    Returns (x, y, yaw) after the step, yaw wrapped to [-pi, pi).
    """
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    v = np.asarray(v_mps, dtype=np.float64)
    w = np.asarray(w_rps, dtype=np.float64)
    half_turn = 0.5 * w * dt_s
    chord = v * dt_s * np.sinc(half_turn / np.pi)  # np.sinc(u) = sin(pi u) / (pi u)
    heading = yaw + half_turn
    return (
        x + chord * np.cos(heading),
        y + chord * np.sin(heading),
        np.asarray(wrap_angle_rad(yaw + 2.0 * half_turn)),
    )
