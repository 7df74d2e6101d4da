"""Where a mission's time went against the robot's top speed, from its trajectory.csv.

    .venv/bin/python tools/speed_budget.py out/mission/trajectory.csv [--v-max 0.5]

Prints the mission time, the path driven, the time the same path takes at v_max, and the deficit
split into standing still (and of that, turning on the spot) and moving below 0.9 v_max, with a
histogram of the time per speed band (issue 16's "where the speed goes").
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="speed_budget", description=__doc__.splitlines()[0])
    p.add_argument("trajectory", help="trajectory.csv of a mission (t_s, x_m, y_m, yaw_rad)")
    p.add_argument("--v-max", type=float, default=0.5, help="the robot's top speed, m/s (default 0.5)")
    args = p.parse_args(argv)
    try:
        a = np.loadtxt(args.trajectory, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"speed_budget: cannot read {args.trajectory}: {exc}\n")
        return 2
    if a.shape[0] < 2 or a.shape[1] < 4:
        sys.stderr.write(f"speed_budget: {args.trajectory}: need rows of t, x, y, yaw\n")
        return 2
    dt = np.diff(a[:, 0])
    v = np.hypot(np.diff(a[:, 1]), np.diff(a[:, 2])) / dt
    w = np.abs(np.angle(np.exp(1j * np.diff(a[:, 3])))) / dt
    vmax = args.v_max
    total = float(a[-1, 0] - a[0, 0])
    path = float(np.sum(v * dt))
    print(f"mission {total:.1f} s, path {path:.1f} m, mean {path / total:.3f} m/s; "
          f"at v_max {path / vmax:.1f} s: deficit {total - path / vmax:.1f} s")
    stand = v < 0.02 * vmax / 0.5
    slow = ~stand & (v < 0.9 * vmax)
    cost = float(np.sum(dt[slow] * (1 - v[slow] / vmax)))
    print(f"standing {dt[stand].sum():.1f} s (turning on the spot {dt[stand & (w > 0.1)].sum():.1f} s); "
          f"moving below 0.9 v_max {dt[slow].sum():.1f} s, costing {cost:.1f} s")
    edges = np.array([0, 0.04, 0.2, 0.4, 0.6, 0.8, 0.9, 0.98, 1.02]) * vmax
    hist, _ = np.histogram(v, bins=edges, weights=dt)
    for lo, hi, t in zip(edges[:-1], edges[1:], hist, strict=True):
        print(f"  {lo:.2f}-{hi:.2f} m/s: {t:6.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
