"""The reactive crowd (``--crowd reactive``): people who steer around each other and, once they see
it, around the robot. A social force model (Helbing & Molnar 1995, the circular specification of
Helbing, Farkas & Vicsek 2000, with the anisotropy of Helbing's later work) on top of the paper's
manoeuvres (Sec. 8.1.2, ``people.py``):

- desired velocity: the current manoeuvre's (standing still: 0; straight or turning: the crowd's
  speed along the person's heading, which turns at the manoeuvre's yaw rate);
- dv/dt = (v_desired - v) / ``tau_s`` + sum_j f_ij + f_robot, with
  f = A exp((r_i + r_j - d_ij) / B) n_ij (lambda + (1 - lambda)(1 + cos phi_ij) / 2), n_ij the unit
  vector from j to i and phi_ij the angle between i's heading and the direction to j (people
  react less to what is behind them); each force capped at ``max_force_mps2``;
- the robot counts only for an *attentive* person (a share ``attentiveness`` of the people, drawn
  once per mission from the simulator's RNG) who *sees* it: within ``view_range_m``, within the
  field of view ``fov_rad`` around their heading, and a line of sight on the static map (people do
  not hide it); the reaction lasts ``memory_s`` after it was last seen;
- speed capped at ``max_speed_factor`` x the crowd's speed; a step whose disc would touch a wall or
  leave the person's region (the paper crowd's rules) is not made: the person stops and draws a
  new moving manoeuvre, so no person is ever inside a wall.

pysocialforce (the extended model in numpy) was not used: it needs numba (and llvmlite), heavy
for a two-core machine, and its scene format (line obstacles, goals) fits neither the grid maps
nor the paper's manoeuvres. All randomness is the simulator's generator: one seed, one crowd.
"""

from __future__ import annotations

import math

import numpy as np

from common.raycast import BlockedField
from common.world_config import SocialForceConfig

__all__ = ["SocialForceConfig", "repulsion", "sees_point", "social_acceleration"]


def repulsion(
    pos_xy: np.ndarray, heading_xy: np.ndarray, other_xy: np.ndarray, *, r_sum_m: float | np.ndarray,
    a_mps2: float, b_m: float, anisotropy: float, max_mps2: float,
) -> np.ndarray:
    """Force [N, M, 2] on each person i from each other body j (circular specification, anisotropic)."""
    d_vec = pos_xy[:, None, :] - other_xy[None, :, :]  # from j to i
    d = np.hypot(d_vec[..., 0], d_vec[..., 1])
    n = d_vec / np.maximum(d, 1e-9)[..., None]
    mag = np.minimum(a_mps2 * np.exp((r_sum_m - d) / b_m), max_mps2)
    cos_phi = -(n * heading_xy[:, None, :]).sum(axis=-1)  # heading vs the direction to j
    weight = anisotropy + (1.0 - anisotropy) * 0.5 * (1.0 + cos_phi)
    return (mag * weight)[..., None] * n


def social_acceleration(
    pos_xy: np.ndarray, vel_xy: np.ndarray, desired_xy: np.ndarray, heading_xy: np.ndarray,
    *, robot_xy: np.ndarray | None, robot_radius_m: float, avoid_robot: np.ndarray, cfg: SocialForceConfig,
) -> np.ndarray:
    """dv/dt [N, 2] of every person (module docstring); ``avoid_robot`` bool [N]."""
    acc = (desired_xy - vel_xy) / cfg.tau_s
    n = pos_xy.shape[0]
    if n > 1:
        f = repulsion(pos_xy, heading_xy, pos_xy, r_sum_m=2.0 * cfg.person_radius_m, a_mps2=cfg.people_a_mps2,
                      b_m=cfg.people_b_m, anisotropy=cfg.anisotropy, max_mps2=cfg.max_force_mps2)
        f[np.arange(n), np.arange(n)] = 0.0
        acc = acc + f.sum(axis=1)
    if robot_xy is not None and avoid_robot.any():
        f = repulsion(pos_xy, heading_xy, np.asarray(robot_xy, dtype=np.float64).reshape(1, 2),
                      r_sum_m=cfg.person_radius_m + robot_radius_m, a_mps2=cfg.robot_a_mps2,
                      b_m=cfg.robot_b_m, anisotropy=cfg.anisotropy, max_mps2=cfg.max_force_mps2)[:, 0, :]
        acc = acc + np.where(avoid_robot[:, None], f, 0.0)
    return acc


def sees_point(
    field: BlockedField, pos_xy: np.ndarray, heading_rad: np.ndarray, target_xy: np.ndarray,
    *, range_m: float, fov_rad: float,
) -> np.ndarray:
    """bool [N]: the target lies within range and field of view of each person, in line of sight
    on the static map (the segment, sampled every half cell, crosses no blocked cell)."""
    target = np.asarray(target_xy, dtype=np.float64).reshape(2)
    d_vec = target[None, :] - pos_xy
    d = np.hypot(d_vec[:, 0], d_vec[:, 1])
    bearing = np.arctan2(d_vec[:, 1], d_vec[:, 0])
    off = np.abs((bearing - heading_rad + math.pi) % (2.0 * math.pi) - math.pi)
    out = (d <= range_m) & (off <= 0.5 * fov_rad)
    idx = np.flatnonzero(out)
    if idx.size == 0:
        return out
    n_s = max(2, math.ceil(float(d[idx].max()) / (0.5 * field.resolution_m)) + 1)
    u = np.linspace(0.0, 1.0, n_s)
    seg = pos_xy[idx, None, :] + u[None, :, None] * d_vec[idx, None, :]  # [K, S, 2]
    gx, gy = field.to_grid(seg.reshape(-1, 2))
    free = field.cell_values(np.floor(gy).astype(np.intp), np.floor(gx).astype(np.intp)) > 0.0
    out[idx] = free.reshape(idx.size, n_s).all(axis=1)
    return out
