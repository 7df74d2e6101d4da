"""The perception stage (Sec. 7.2.1, Alg. 3): scan (with its pose) -> obstacles, areas, observed cells.

Wrapped by `services/perception`; called directly by the in-process runner.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common import messages as m
from common import state_codec as sc
from common.mission.convert import scan_of, scan_pose_of
from common.offline.plan import OfflinePlan
from common.perception.area_state import builder_state, restore_builder
from common.perception.detection import DetectionConfig, detect_obstacles
from common.perception.dynamic_areas import DynamicAreaBuilder, DynamicAreaConfig
from common.perception.tracking import Tracker, TrackerConfig
from common.perception.visibility import ObservedMap, cast_region

_STATE_VERSION = 1  # of `PerceptionStage.state`


@dataclass(frozen=True)
class PerceptionConfig:
    visibility_range_m: float  # monitoring range r_v (Sec. 8.1.1)
    detection: DetectionConfig = field(default_factory=DetectionConfig)  # Alg. 3 line 1
    tracking: TrackerConfig = field(default_factory=TrackerConfig)  # trajectories chi_do
    areas: DynamicAreaConfig = field(default_factory=DynamicAreaConfig)  # hulls, O_th, memory


@dataclass(frozen=True, eq=False)
class PerceptionOutput:
    obstacles: m.Obstacles
    areas: m.DynamicAreas
    observed: m.ObservedDelta
    points: m.ObstaclePoints  # obstacles.points_xy, known before the rest (`update`'s ``on_points``)


class PerceptionStage:
    """Keeps the tracks, the dynamic-area history and the observed cells of one mission."""

    def __init__(self, plan: OfflinePlan, target: np.ndarray, cfg: PerceptionConfig) -> None:
        self._plan = plan
        self._cfg = cfg
        self.observed = ObservedMap(plan.grid, target)
        self._tracker = Tracker(cfg.tracking)
        self._areas = DynamicAreaBuilder(plan.grid, cfg.areas)
        self.tracks: tuple = ()  # the latest tracks (Track), for figures and state snapshots
        self.areas: tuple = ()  # the latest dynamic areas (DynamicArea)

    # -- snapshots (services/runtime/checkpoint.py) -------------------------------------------------------
    def state(self) -> dict:
        """The observed cells, the tracks and the dynamic-area memory, as plain data."""
        return {"v": _STATE_VERSION, "observed": self.observed.state(), "tracker": self._tracker.state(),
                "areas": builder_state(self._areas)}

    def restore(self, state: dict) -> None:
        """Back to a `state` of a stage built from the same plan, target and config.

        ``tracks`` comes back from the tracker; ``areas`` (the last cycle's areas, read only by
        figures) is empty until the next `update`.
        """
        where = "perception_stage"
        sc.check_version(state, where, _STATE_VERSION)
        tracker = Tracker(self._cfg.tracking)
        tracker.restore(sc.mapping(state, "tracker", where), f"{where}.tracker")
        areas = DynamicAreaBuilder(self._plan.grid, self._cfg.areas)
        restore_builder(areas, sc.mapping(state, "areas", where), f"{where}.areas")
        self.observed.restore(sc.mapping(state, "observed", where), f"{where}.observed")
        self._tracker, self._areas = tracker, areas
        self.tracks, self.areas = tracker.tracks, ()

    def update(
        self, scan_in: m.Scan, *, on_points: Callable[[m.ObstaclePoints], None] | None = None
    ) -> PerceptionOutput:
        """One step, from the scan and the robot pose it carries. ``on_points`` gets the free-space
        returns first, before visibility and tracking (the service publishes them there: the
        follower needs nothing else from perception)."""
        grid = self._plan.grid
        scan, pose = scan_of(scan_in), scan_pose_of(scan_in)
        stamp, step = scan_in.stamp_s, scan_in.step

        detections = detect_obstacles(
            scan, pose, grid=grid, d_so_m=self._plan.d_so_m, cfg=self._cfg.detection
        )
        points_xy = np.ascontiguousarray(detections.points_xy, dtype=np.float64).reshape(-1, 2)
        points = m.ObstaclePoints(stamp_s=stamp, step=step, points_xy=points_xy)
        if on_points is not None:
            on_points(points)

        region = cast_region(scan, pose, grid=grid, range_m=self._cfg.visibility_range_m)
        new_flat = self.observed.update_cells(region)

        tracks = self._tracker.update(detections, stamp_s=stamp, region=region)
        areas = self._areas.update(tracks, region=region, now_s=stamp)
        if self._areas.forgotten_track_ids:  # memory mode (iii): those trajectories are gone for good
            self._tracker.forget(self._areas.forgotten_track_ids)
        self.tracks, self.areas = tracks, areas

        k = len(tracks)
        obstacles = m.Obstacles(
            stamp_s=stamp,
            step=step,
            track_ids=np.array([t.track_id for t in tracks], dtype=np.int64),
            positions_xy=np.array([t.position_xy for t in tracks], dtype=np.float64).reshape(k, 2),
            velocities_xy=np.array([t.velocity_xy for t in tracks], dtype=np.float64).reshape(k, 2),
            radii_m=np.array([t.radius_m for t in tracks], dtype=np.float64),
            visible=np.array([t.visible for t in tracks], dtype=bool),
            alive=np.array([t.alive for t in tracks], dtype=bool),
            points_xy=points_xy,
        )
        areas_msg = m.DynamicAreas(
            stamp_s=stamp,
            step=step,
            area_ids=np.array([a.area_id for a in areas], dtype=np.int64),
            dense=np.array([a.dense for a in areas], dtype=bool),
            density=np.array([a.density for a in areas], dtype=np.float64),
            n_obstacles=np.array([a.n_obstacles for a in areas], dtype=np.int64),
            area_cells=np.array([a.area_cells for a in areas], dtype=np.int64),
            polygons=[np.asarray(a.polygon.exterior.coords, dtype=np.float64).reshape(-1, 2) for a in areas],
            cells=[np.ascontiguousarray(a.cells_rc, dtype=np.int32).reshape(-1, 2) for a in areas],
        )
        observed = m.ObservedDelta(
            stamp_s=stamp,
            step=step,
            cells_flat=new_flat,
            discarded_flat=np.zeros(0, dtype=np.int64),
            observed_count=int(self.observed.observed_count),  # kept by the map: no grid sum
            target_count=int(self.observed.target_count),
        )
        return PerceptionOutput(obstacles, areas_msg, observed, points)
