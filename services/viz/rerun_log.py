"""Rerun logging adapter: turns mission messages into Rerun entities (never called by algorithms).

Entity tree (one per mission, shared by every process under one recording id):
    world/map, world/partitions, world/graph/{edges,nodes}     static, logged once
    world/observed                                             unseen target cells (overlay)
    world/robot, world/scan                                    the robot and its scan
    world/people/seen, world/people/truth                      tracks (robot's view) / simulator truth
    world/dynamic_areas/{dense,non_dense}                      hulls of Sec. 7.2.1
    world/planner/{goal,path}                                  goal x_g and path pi
    metrics/*                                                  scalars over simulated time
Timelines: ``step`` (control step k) and ``sim_time`` (simulated seconds from the message stamps).
2-D entities are in image pixels of the map (u right, v down) so everything overlays the map image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from common import messages as m
from common.grid import GridMap
from common.offline.plan import OfflinePlan

APP_ID = "mada"
DENSE_RGB = (220, 30, 30)
NON_DENSE_RGB = (255, 160, 0)


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="map", origin="world"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="monitored", origin="metrics/monitored_ratio"),
                rrb.TimeSeriesView(name="planning time (ms)", origin="metrics/planning_ms"),
                rrb.TimeSeriesView(name="speed (m/s)", origin="metrics/v_mps"),
                rrb.TimeSeriesView(name="clearance to people (m)", origin="metrics/clearance_m"),
            ),
            column_shares=[3, 1],
        ),
        collapse_panels=True,
    )


def open_recording(
    mission_id: str, *, service: str, out_dir: Path | None = None, connect: str | None = None
) -> rr.RecordingStream:
    """A recording stream for one process: saved to ``out_dir/<service>.rrd`` or streamed to a viewer."""
    rec = rr.RecordingStream(APP_ID, recording_id=mission_id)
    if connect is not None:
        rec.connect_grpc(connect)
    elif out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        rec.save(str(out_dir / f"{service}.rrd"))
    rec.send_blueprint(blueprint())
    return rec


class MissionLogger:
    """Logs the messages of one mission into a recording stream."""

    def __init__(self, rec: rr.RecordingStream, grid: GridMap) -> None:
        self.rec = rec
        self.grid = grid
        self._h = grid.shape[0]

    # -- coordinates ------------------------------------------------------------------
    def px(self, points_xy: np.ndarray) -> np.ndarray:
        g = self.grid.grid_from_world(np.asarray(points_xy, dtype=np.float64).reshape(-1, 2))
        return np.stack([g[:, 0], self._h - g[:, 1]], axis=1)

    def px_cells(self, cells_rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(cells_rc, dtype=np.float64).reshape(-1, 2)
        return np.stack([rc[:, 1] + 0.5, self._h - rc[:, 0] - 0.5], axis=1)

    def radius_px(self, radius_m: float) -> float:
        return radius_m / self.grid.resolution_m

    def set_time(self, step: int, stamp_s: float) -> None:
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("sim_time", duration=float(stamp_s))

    # -- static -----------------------------------------------------------------------------
    def log_map(self, plan: OfflinePlan | None = None) -> None:
        g = self.grid
        img = np.full(g.shape, 128, dtype=np.uint8)
        img[g.free] = 255
        img[g.occupied] = 40
        self.rec.log("world/map", rr.Image(img[::-1]), static=True)
        if plan is None:
            return
        labels = plan.partitions.labels
        seg = np.where(labels >= 0, (labels % 60000) + 1, 0).astype(np.uint16)
        self.rec.log("world/partitions", rr.SegmentationImage(seg[::-1], opacity=0.25), static=True)
        pts = self.px(plan.partitions.points_xy)
        self.rec.log("world/graph/nodes", rr.Points2D(pts, radii=2.5, colors=(40, 90, 220)), static=True)
        edges = plan.graph.edges
        if len(edges):
            strips = np.stack([pts[edges[:, 0]], pts[edges[:, 1]]], axis=1)
            self.rec.log(
                "world/graph/edges", rr.LineStrips2D(strips, radii=0.6, colors=(40, 90, 220)), static=True
            )

    # -- per message ---------------------------------------------------------------------
    def log_pose(self, pose: m.Pose, robot_radius_m: float) -> None:
        c = self.px(np.array([[pose.x_m, pose.y_m]]))
        tip = self.px(
            np.array(
                [
                    [
                        pose.x_m + 2 * robot_radius_m * np.cos(pose.yaw_rad),
                        pose.y_m + 2 * robot_radius_m * np.sin(pose.yaw_rad),
                    ]
                ]
            )
        )
        self.rec.log(
            "world/robot", rr.Points2D(c, radii=self.radius_px(robot_radius_m), colors=(30, 60, 230))
        )
        self.rec.log("world/robot/heading", rr.LineStrips2D([np.vstack([c, tip])], colors=(30, 60, 230)))
        self.rec.log("metrics/v_mps", rr.Scalars(pose.v_mps))

    def log_scan(self, scan: m.Scan, pose: m.Pose) -> None:
        a = scan.angle_min_rad + scan.angle_increment_rad * np.arange(scan.ranges_m.size) + pose.yaw_rad
        r = scan.ranges_m.astype(np.float64)
        ok = np.isfinite(r) & (r >= scan.range_min_m) & (r <= scan.range_max_m)
        lx = pose.x_m + np.cos(pose.yaw_rad) * scan.mount_x_m - np.sin(pose.yaw_rad) * scan.mount_y_m
        ly = pose.y_m + np.sin(pose.yaw_rad) * scan.mount_x_m + np.cos(pose.yaw_rad) * scan.mount_y_m
        a = a[ok] + scan.mount_yaw_rad
        pts = np.stack([lx + r[ok] * np.cos(a), ly + r[ok] * np.sin(a)], axis=1)
        self.rec.log("world/scan", rr.Points2D(self.px(pts), radii=0.8, colors=(0, 170, 0)))

    def log_obstacles(self, obs: m.Obstacles) -> None:
        colors = np.where(obs.visible[:, None], np.array([[230, 0, 0]]), np.array([[150, 150, 150]]))
        self.rec.log(
            "world/people/seen",
            rr.Points2D(
                self.px(obs.positions_xy),
                radii=[self.radius_px(r) for r in obs.radii_m],
                colors=colors.astype(np.uint8),
                labels=[str(i) for i in obs.track_ids],
            ),
        )

    def log_areas(self, areas: m.DynamicAreas) -> None:
        for dense, name, rgb in ((True, "dense", DENSE_RGB), (False, "non_dense", NON_DENSE_RGB)):
            strips = [
                self.px(p) for p, d in zip(areas.polygons, areas.dense, strict=True) if bool(d) == dense
            ]
            self.rec.log(f"world/dynamic_areas/{name}", rr.LineStrips2D(strips, radii=1.0, colors=rgb))

    def log_observed(self, remaining: np.ndarray) -> None:
        rgba = np.zeros((*remaining.shape, 4), dtype=np.uint8)
        rgba[remaining] = (40, 200, 80, 110)
        self.rec.log("world/observed", rr.Image(rgba[::-1]))

    def log_planner(self, goal: m.Goal, path: m.Path, status: m.MissionStatus) -> None:
        if goal.has_goal:
            self.rec.log(
                "world/planner/goal",
                rr.Points2D(
                    self.px(np.array([[goal.x_m, goal.y_m]])),
                    radii=4.0,
                    colors=(255, 0, 200),
                    labels=[goal.reason],
                ),
            )
        else:
            self.rec.log("world/planner/goal", rr.Clear(recursive=False))
        if path.replanned:
            self.rec.log(
                "world/planner/path", rr.LineStrips2D([self.px(path.points_xy)], colors=(30, 60, 230))
            )
            self.rec.log("metrics/planning_ms", rr.Scalars(path.planning_ms))
        self.rec.log("metrics/monitored_ratio", rr.Scalars(status.monitored_ratio))

    def log_people_truth(self, people: np.ndarray) -> None:
        strips = [self.px(_rectangle(p)) for p in people]
        self.rec.log("world/people/truth", rr.LineStrips2D(strips, colors=(120, 0, 0), radii=0.5))

    def log_clearance(self, clearance_m: float) -> None:
        if np.isfinite(clearance_m):
            self.rec.log("metrics/clearance_m", rr.Scalars(clearance_m))


def _rectangle(person: np.ndarray) -> np.ndarray:
    x, y, yaw, length, width = person[:5]
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]], dtype=np.float64) * [
        length / 2,
        width / 2,
    ]
    return np.stack(
        [x + c * corners[:, 0] - s * corners[:, 1], y + s * corners[:, 0] + c * corners[:, 1]], axis=1
    )
